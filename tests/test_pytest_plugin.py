"""The ``turnpath`` fixture as a user's repository would use it (pytester: a separate pytest run)."""

from __future__ import annotations

import pytest

from tests.conftest import REPO

pytest_plugins = ["pytester"]


@pytest.mark.slow
def test_a_user_test_of_an_outside_controller_in_ten_lines(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_mine=f"""
import sys

def test_outside_controller_reaches_the_goal(turnpath):
    run = turnpath.launch({str(REPO / "scenarios/paper/fig9a.yaml")!r}, controller="external")
    turnpath.spawn([sys.executable, {str(REPO / "examples/external_controller.py")!r},
                    "--connect", run.endpoint, "--prefix", run.prefix])
    summary = run.wait(timeout=120)
    turnpath.check(summary)

def test_a_controller_that_stops_short_fails_with_the_checks(turnpath):
    run = turnpath.launch({str(REPO / "scenarios/paper/fig9a.yaml")!r}, controller="external")
    turnpath.spawn([sys.executable, {str(REPO / "examples/external_controller.py")!r},
                    "--connect", run.endpoint, "--prefix", run.prefix, "--stop-after", "100"])
    turnpath.check(run.wait(timeout=120))
"""
    )
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-q")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*stopped_short*", "*goal_error_m = *(limit 0.05)*"])


def test_the_fixture_simulates_in_process(turnpath) -> None:
    summary = turnpath.simulate(REPO / "scenarios" / "paper" / "fig9a.yaml")
    turnpath.check(summary)
    assert summary.outcome == "reached"
