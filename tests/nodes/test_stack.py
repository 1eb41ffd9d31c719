"""The run as two steps (turnpath_hil.nodes.stack): start a stack, drive one scenario over it.

Real processes on loopback Zenoh: the stack's children outlive a drive (what a sweep that keeps
its processes needs) and stop when the stack closes; the drive's summary is the one ``run`` gives.
"""

from __future__ import annotations

import pytest

from tests.conftest import SCENARIOS
from turnpath_hil.errors import TurnpathError
from turnpath_hil.nodes.launcher import run_closed_loop
from turnpath_hil.nodes.stack import Stack, drive_scenario, start_stack
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import load_scenario

pytestmark = pytest.mark.slow


def test_a_drive_over_a_started_stack_leaves_its_children_running_and_matches_run() -> None:
    sc = load_scenario(SCENARIOS / "paper" / "fig9a.yaml")
    with start_stack(sc, RunConfig()) as stack:
        assert stack.endpoint.startswith("tcp/127.0.0.1:") and stack.prefix.startswith("turnpath-")
        summary = drive_scenario(stack, sc)
        assert stack.children is not None
        assert stack.children.dead() == [], "a drive must not stop the stack's children"
        procs = list(stack.children.procs.values())
    assert all(p.poll() is not None for p in procs), "closing the stack stops every child"
    assert summary.outcome == "reached" and summary.passed, summary.reason
    assert summary.prefix == stack.prefix and summary.endpoint == stack.endpoint
    whole, _ = run_closed_loop(sc, RunConfig())
    assert whole.truth_sha256 == summary.truth_sha256  # lockstep: the same drive, bit for bit


def test_a_scenario_with_other_robots_than_the_stack_is_refused_before_any_goal() -> None:
    one = load_scenario(SCENARIOS / "paper" / "fig9a.yaml")
    two = load_scenario(SCENARIOS / "families" / "two_robots.yaml")
    for started_with, driven in ((two, one), (one, two)):
        stack = Stack(started_with, RunConfig())  # not started: the check needs no process
        with pytest.raises(TurnpathError, match="not the stack's"):
            drive_scenario(stack, driven)
