"""A disturbed scenario under `turnpath-hil run`: three real processes on real Zenoh (loopback),
the simulator process applying the scenario's delays, losses and noise. Its ground truth is the
in-process `simulate`'s bit for bit, and its recording gives the same counts back."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import turnpath_hil as th
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.slow

MODERATE = SCENARIOS / "disturbed" / "fig9a_moderate.yaml"


def test_run_applies_the_scenarios_disturbances_like_simulate(tmp_path: Path) -> None:
    pytest.importorskip("mcap")
    record = tmp_path / "run.mcap"
    cmd = [sys.executable, "-m", "turnpath_hil.cli", "run", str(MODERATE), "--json", "--seed", "3"]
    done = subprocess.run(
        [*cmd, "--record", str(record)], capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout)
    local = th.simulate(MODERATE, seed=3)
    assert summary["truth_sha256"] == local.truth_sha256
    assert summary["disturbances"] == local.disturbances
    counts = summary["disturbances"]
    assert counts["commands_delayed"] > 0 and counts["commands_lost"] > 0 and counts["odometry_lost"] > 0
    assert summary["missed_deadlines"] == 0  # a dropped odometry is not waited for
    report = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "report", str(record), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert report.returncode == 0, report.stderr[-3000:]
    again = json.loads(report.stdout)
    assert again["disturbances"] == counts and again["truth_sha256"] == summary["truth_sha256"]
