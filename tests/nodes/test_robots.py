"""Every controller drives the scenario's own robot: its wheel radius, track and speed limit, not our
bundled robot's constants. Each change alone through ``simulate()`` (the same engine, planner,
controller and verdict as ``run``, in this process); all three at once through ``run``, where they
reach the controller through the simulator's robot service (P/N/srv/robot): real processes, real
PyBullet, real loopback Zenoh, one start-up instead of three."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS
from turnpath_hil.inprocess import simulate
from turnpath_hil.scenario import load_scenario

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


def scenario_with(urdf: str, tmp_path: Path) -> Path:
    """fig9a with the robot of ``urdf`` (written next to it)."""
    assert urdf != DIFFBOT
    (tmp_path / "robot.urdf").write_text(urdf)
    text = (SCENARIOS / "paper" / "fig9a.yaml").read_text()
    assert "urdf:" not in text
    text = text.replace("robot:\n", "robot:\n  urdf: robot.urdf\n", 1)
    scenario = tmp_path / "fig9a_variant.yaml"
    scenario.write_text(text)
    return scenario


def check_drive(s: dict, top_speed_m_s: float) -> None:
    assert s["outcome"] == "reached", s
    assert s["max_cross_track_m"] <= 0.03, s  # the usual tracking limits of the bundled robot
    assert s["goal_error_m"] <= 0.03, s
    assert s["min_clearance_m"] >= s["safety_radius_m"] - 0.02, s
    assert s["driven_length_m"] <= s["planned_length_m"] * 1.03, s
    assert s["drive_sim_s"] >= s["planned_length_m"] / top_speed_m_s, s  # the motors' limit held


@pytest.mark.parametrize(
    ("variant", "top"),
    [(big_wheels, 10.0 * 0.05), (wide_track, 10.0 * 0.033), (slow_motors, 3.0 * 0.033)],
    ids=lambda v: getattr(v, "__name__", ""),
)
def test_each_robots_kinematics_drive_it(variant, top: float, tmp_path: Path) -> None:
    s = asdict(simulate(load_scenario(scenario_with(variant(DIFFBOT), tmp_path))))
    check_drive(s, top)


@pytest.mark.slow
def test_run_hands_the_robot_to_the_controller_through_the_robot_service(tmp_path: Path) -> None:
    """Bigger wheels, a wider track and slower motors at once, through the robot service. A
    controller using our bundled robot's speed limit fails here (stopped_short, tried by editing
    params_from); one using the bundled wheel radius or track still passes, as it did in the three
    separate runs this replaces: the closed loop's feedback covers them (docs/testing.md)."""
    scenario = scenario_with(slow_motors(wide_track(big_wheels(DIFFBOT))), tmp_path)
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
    check_drive(s, 3.0 * 0.05)
