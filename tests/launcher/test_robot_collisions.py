"""Robots hitting robots, through the real processes: ``turnpath-hil run`` of two robots that
drive head-on into each other (tests/fixtures/scenarios/head_on.yaml) ends both as ``collision``,
each naming the other, with the closest approach in the summary; ``simulate()`` judges the same
ground truth to the same verdict (one referee)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO
from turnpath_hil.inprocess import simulate

pytestmark = pytest.mark.slow

HEAD_ON = REPO / "tests" / "fixtures" / "scenarios" / "head_on.yaml"


def test_two_robots_colliding_head_on_both_end_as_collision_naming_each_other(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "run", str(HEAD_ON), "--json", "--quiet",
         "--wall-timeout", "120", "--log-dir", str(tmp_path)],
        cwd=REPO, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=180, check=False,
    )  # fmt: skip
    assert done.returncode == 1, done.stderr  # a check failed: the expected outcome is reached
    summary = json.loads(done.stdout)
    robots = {r["robot"]: r for r in summary["robots"]}
    assert {n: (r["outcome"], r["reason"]) for n, r in robots.items()} == {
        "r1": ("collision", "robot:r2"),
        "r2": ("collision", "robot:r1"),
    }
    assert robots["r1"]["ticks"] == robots["r2"]["ticks"]  # one tick: the one they met at
    failed = {(c["robot"], c["check"]): c["value"] for c in summary["checks"] if not c["passed"]}
    assert failed[("r1", "robot_contact")] == "r2" and failed[("r2", "robot_contact")] == "r1"
    assert summary["outcome"] == "collision" and summary["min_robot_separation_m"] <= 0.001
    assert summary["min_robot_separation_m"] == min(r["min_robot_separation_m"] for r in robots.values())
    local = simulate(HEAD_ON)  # lockstep in one process: the same ground truth, the same verdicts
    assert local.truth_sha256 == summary["truth_sha256"]
    assert [(r.robot, r.outcome, r.reason, r.ticks) for r in local.robots] == [
        (n, r["outcome"], r["reason"], r["ticks"]) for n, r in robots.items()
    ]
