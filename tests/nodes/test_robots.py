"""Every controller under `run` drives the scenario's own robot: its wheel radius, track and speed
limit reach the controller through the simulator's robot service (P/N/srv/robot), not our
bundled robot's constants. Real processes, real PyBullet, real loopback Zenoh."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS

pytestmark = pytest.mark.slow

DIFFBOT = (REPO / "urdf" / "diffbot.urdf").read_text()


def big_wheels(text: str) -> str:  # r = 0.05 m instead of 0.033 m
    text = text.replace('<cylinder radius="0.033"', '<cylinder radius="0.05"')
    text = text.replace('<sphere radius="0.033"/>', '<sphere radius="0.05"/>')
    return text.replace('xyz="0 0.08 0.033"', 'xyz="0 0.08 0.05"').replace(
        'xyz="0 -0.08 0.033"', 'xyz="0 -0.08 0.05"'
    )


def wide_track(text: str) -> str:  # 2a = 0.24 m instead of 0.16 m
    return text.replace('xyz="0 0.08 0.033"', 'xyz="0 0.12 0.033"').replace(
        'xyz="0 -0.08 0.033"', 'xyz="0 -0.12 0.033"'
    )


def slow_motors(text: str) -> str:  # wheels limited to 3 rad/s (0.1 m/s) instead of 10 rad/s
    return text.replace('velocity="10.0"', 'velocity="3.0"')


@pytest.mark.parametrize("variant", [big_wheels, wide_track, slow_motors], ids=lambda f: f.__name__)
def test_run_drives_each_robot_with_its_own_kinematics(variant, tmp_path: Path) -> None:
    urdf = variant(DIFFBOT)
    assert urdf != DIFFBOT
    (tmp_path / "robot.urdf").write_text(urdf)
    text = (SCENARIOS / "paper" / "fig9a.yaml").read_text()
    assert "urdf:" not in text
    text = text.replace("robot:\n", "robot:\n  urdf: robot.urdf\n", 1)
    scenario = tmp_path / "fig9a_variant.yaml"
    scenario.write_text(text)
    done = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "run", str(scenario), "--json", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert done.stdout.strip(), done.stderr
    s = json.loads(done.stdout)
    assert done.returncode == 0, s
    assert s["outcome"] == "reached"
    assert s["max_cross_track_m"] <= 0.03, s  # the usual tracking limits of the bundled robot
    assert s["goal_error_m"] <= 0.03, s
    assert s["min_clearance_m"] >= s["safety_radius_m"] - 0.02, s
    assert s["driven_length_m"] <= s["planned_length_m"] * 1.03, s
