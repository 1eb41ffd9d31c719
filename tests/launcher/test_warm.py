"""Warm workers: one stack of real processes (simulator, planner, controller on loopback Zenoh)
moved from scenario to scenario with the simulator's ``load``, against fresh ``run``s of the same
files: the same ground truth (``truth_sha256``) and the same summary, wall times, endpoint and
prefix apart. tests/sim/test_loop.py checks the same of ``load`` on the loop alone, to the bit of
every message, noisy encoders included."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from tests.conftest import SCENARIOS
from turnpath_hil.launcher.drive import run_closed_loop
from turnpath_hil.launcher.warm import WarmStack
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import load_scenario
from turnpath_hil.verdict import RunSummary, summary_json

pytestmark = pytest.mark.slow

#: What may differ between a warm and a fresh run of the same scenario.
APART = ("wall_time_s", "drive_wall_s", "endpoint", "prefix")


def comparable(summary: RunSummary) -> dict:
    body = json.loads(summary_json(summary))
    for key in APART:
        body.pop(key)
    return body


def test_a_warm_stack_repeats_fresh_runs_bit_for_bit(tmp_path: Path) -> None:
    """A run cut off at full speed (fig9a within 1 s of sim time: timeout), then fig9a, an expected
    no-path scene (the clock never starts), fig9b and fig9a again: each as a fresh run gives it,
    on one set of processes, one endpoint and one prefix."""
    too_slow = tmp_path / "too_slow.yaml"
    too_slow.write_text((SCENARIOS / "paper" / "fig9a.yaml").read_text() + "expect: {max_time: 1}\n")
    files = [
        too_slow,
        SCENARIOS / "paper" / "fig9a.yaml",
        SCENARIOS / "families" / "enclosed_goal.yaml",
        SCENARIOS / "paper" / "fig9b.yaml",
        SCENARIOS / "paper" / "fig9a.yaml",
    ]
    scenarios = [load_scenario(f) for f in files]
    fresh = {
        f.name: run_closed_loop(sc, RunConfig())[0] for f, sc in zip(files[1:4], scenarios[1:4], strict=True)
    }
    stop = threading.Event()
    stack = WarmStack(RunConfig(), stop)
    try:
        warm = [stack.run(sc, 0) for sc in scenarios]
        assert stack.healthy
        pids = stack.pids()
    finally:
        stack.close()
    assert [s.outcome for s in warm] == ["timeout", "reached", "no_path", "reached", "reached"]
    assert warm[0].driven_length_m > 0.1  # cut off while driving: the controller was at speed
    for f, summary in zip(files[1:], warm[1:], strict=True):
        assert summary.truth_sha256 == fresh[f.name].truth_sha256, f.name
        assert comparable(summary) == comparable(fresh[f.name]), f.name
    assert len({(s.endpoint, s.prefix) for s in warm}) == 1  # one stack: one endpoint, one prefix
    assert {"sim", "planner", "controller"} <= set(pids)
    assert all(pid is not None for pid in pids.values())


def test_a_stack_takes_only_scenarios_with_its_robots() -> None:
    one = load_scenario(SCENARIOS / "paper" / "fig9a.yaml")
    two = load_scenario(SCENARIOS / "families" / "two_robots.yaml")
    stack = WarmStack(RunConfig(), threading.Event())
    try:
        assert stack.fits(one) and stack.fits(two)  # nothing started yet: anything
        assert stack.run(one, 0).outcome == "reached"
        assert stack.fits(load_scenario(SCENARIOS / "paper" / "fig10a.yaml"))
        assert not stack.fits(two)
    finally:
        stack.close()
    assert stack.pids() == {}
