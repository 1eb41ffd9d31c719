"""Robots as ROS publishes them (xacro-expanded URDFs, tests/fixtures/urdf/) load and drive with no
edits: other joint names, base_footprint roots, absent package:// meshes, no <limit>, cylinder
tyres, box/cylinder/sphere casters. The physics checks use the real PyBullet engine; the closed
loop runs ``turnpath-hil run --json`` as real processes over loopback Zenoh where the test is
about what reaches them (package paths, mesh warnings, a scenario's wheel joints and speed limit),
and ``simulate()`` (the same engine, planner, controller and verdict, in this process) where it
is about the robot alone (the kobuki fixture)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from tests.conftest import SCENARIOS
from tests.sim.test_engine import spin_one_turn
from turnpath_hil.inprocess import simulate
from turnpath_hil.kinematics import PlanarPose, wrap_to_pi
from turnpath_hil.robot_model import load_robot_model
from turnpath_hil.scenario import load_scenario
from turnpath_hil.sim.engine import SimEngine
from turnpath_hil.world import Bounds, World

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures" / "urdf"
OPEN = World(Bounds(-3.0, -3.0, 3.0, 3.0))
#: (fixture, robot.wheel_joints, robot.max_wheel_speed) of each robot.
ROBOTS = {
    "burger": ("burger_style.urdf", None, None),
    "kobuki": ("kobuki_style.urdf", None, None),
    "compact": ("compact_jackal_style.urdf", ("left_drive_joint", "right_drive_joint"), 3.0),
}


def model_of(name: str):
    urdf, wheels, speed = ROBOTS[name]
    return load_robot_model(FIXTURES / urdf, wheel_joints=wheels, max_wheel_speed_rad_s=speed)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_spin_in_place_stays_on_p(name: str) -> None:
    """A spin turns about P (the axle midpoint, wherever it sits in the root frame) and odometry
    agrees with ground truth: the wheels were found, P is where the model says, the tyres roll."""
    model = model_of(name)
    speed = 0.4 * model.max_wheel_speed_rad_s
    with SimEngine(OPEN, [PlanarPose(0.5, -0.5, 0.3)], [model]) as sim:
        spin_one_turn(sim, -speed, speed, 1500)
        odo, truth = sim.robots[0].odometry(), sim.robots[0].ground_truth()
        # Sphere tyres and casters: 0.01 deg and 0.01 mm measured; kept as cylinders, the kobuki
        # fixture's yaw is 26 deg off after two turns (docs/robot.md).
        assert abs(wrap_to_pi(truth.pose.yaw - odo.pose.yaw)) < 0.002
        assert math.hypot(truth.pose.x - 0.5, truth.pose.y + 0.5) < 0.001


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_straight_drive_odometry_matches_ground_truth(name: str) -> None:
    model = model_of(name)
    speed = 0.25 / model.wheel_radius_m
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.5)], [model]) as sim:
        sim.robots[0].apply_wheel_command(speed, speed)
        while math.hypot(sim.robots[0].odometry().pose.x, sim.robots[0].odometry().pose.y) < 1.0:
            sim.step_tick()
            assert sim.tick < 600
        sim.robots[0].apply_wheel_command(0.0, 0.0)
        for _ in range(25):
            sim.step_tick()
        odo, truth = sim.robots[0].odometry(), sim.robots[0].ground_truth()
        # 0.5 rad off the world's axes, where a slipping tyre shows (docs/robot.md, "Direction of travel"):
        # 0.02 mm measured; the burger's hovering box caster made it 7 mm.
        assert math.hypot(truth.pose.x - odo.pose.x, truth.pose.y - odo.pose.y) < 0.001
        assert abs(wrap_to_pi(truth.pose.yaw - 0.5)) < 0.01  # drove straight
        assert abs(truth.twist.v) < 1e-3


STL_CUBE = (
    "solid cube\n"
    + "".join(
        f"facet normal 0 0 0\nouter loop\nvertex {a}\nvertex {b}\nvertex {c}\nendloop\nendfacet\n"
        for a, b, c in [
            ("0 0 0", "0.01 0 0", "0 0.01 0"),
            ("0 0 0", "0 0 0.01", "0.01 0 0"),
            ("0 0 0", "0 0.01 0", "0 0 0.01"),
            ("0.01 0 0", "0 0 0.01", "0 0.01 0"),
        ]
    )
    + "endsolid cube\n"
)


def _package(tmp_path: Path) -> Path:
    """A ``robot_description`` package holding the burger fixture's four meshes (tiny tetrahedra)."""
    share = tmp_path / "share"
    pkg = share / "robot_description"
    for rel in ("bases/burger_base.stl", "wheels/left_tire.stl", "wheels/right_tire.stl", "sensors/lds.stl"):
        (pkg / "meshes" / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / "meshes" / rel).write_text(STL_CUBE)
    (pkg / "package.xml").write_text("<package format='3'><name>robot_description</name></package>\n")
    return share


def test_resolved_meshes_load_into_pybullet(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(_package(tmp_path)))
    model = load_robot_model(FIXTURES / "burger_style.urdf")
    assert (model.pybullet_urdf_text or "").count(str(tmp_path)) == 4
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)], [model]) as sim:
        sim.step_tick()
        assert abs(sim.robots[0].ground_truth().pose.x) < 1e-3


CASES = [
    pytest.param("burger", "", id="burger-meshes-absent"),
    pytest.param("burger", "env", id="burger-meshes-on-ros-package-path"),
    pytest.param("burger", "flag", id="burger-meshes-on-package-path-flag"),
    pytest.param("compact", "", id="compact-named-wheels-slow-motors"),
]


def fig9a_with(name: str, tmp_path: Path) -> Path:
    """fig9a driven by the ``name`` fixture (its wheel joints and speed limit in the scenario)."""
    urdf, wheels, speed = ROBOTS[name]
    text = (SCENARIOS / "paper" / "fig9a.yaml").read_text()
    assert "urdf:" not in text
    lines = [f"  urdf: {FIXTURES / urdf}"]
    if wheels:
        lines.append(f"  wheel_joints: [{wheels[0]}, {wheels[1]}]")
    if speed:
        lines.append(f"  max_wheel_speed: {speed}")
    text = text.replace("robot:\n", "robot:\n" + "\n".join(lines) + "\n", 1)
    scenario = tmp_path / f"fig9a_{name}.yaml"
    scenario.write_text(text)
    return scenario


def check_drive(s: dict) -> None:
    assert s["outcome"] == "reached", s
    assert s["max_cross_track_m"] <= 0.03, s
    assert s["goal_error_m"] <= 0.03, s
    assert s["contacts"] == 0, s
    assert s["min_clearance_m"] >= s["safety_radius_m"] - 0.02, s
    assert s["driven_length_m"] <= s["planned_length_m"] * 1.03, s


def test_simulate_drives_fig9a_with_the_kobuki_urdf(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("TURNPATH_HIL_URDF", raising=False)
    check_drive(asdict(simulate(load_scenario(fig9a_with("kobuki", tmp_path)))))


@pytest.mark.slow
@pytest.mark.parametrize(("name", "meshes"), CASES)
def test_run_drives_fig9a_with_a_ros_urdf(name: str, meshes: str, tmp_path: Path) -> None:
    speed = ROBOTS[name][2]
    scenario = fig9a_with(name, tmp_path)
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_PACKAGE_PATH", "TURNPATH_HIL_URDF")}
    flags: list[str] = []
    if meshes == "env":
        env["ROS_PACKAGE_PATH"] = str(_package(tmp_path))
    elif meshes == "flag":  # turnpath-hil --package-path DIR: the children of run look there too
        flags = ["--package-path", str(_package(tmp_path))]
    done = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", *flags, "run", str(scenario), "--json", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
        env=env,
    )
    assert done.stdout.strip(), done.stderr
    s = json.loads(done.stdout)
    assert done.returncode == 0, s
    check_drive(s)
    warned = "package:// mesh(es) not found" in done.stderr
    assert warned is not bool(meshes), done.stderr  # one warning when they are absent, none when found
    if speed:  # the scenario's wheel speed limit reached the simulator and the controller
        top = speed * model_of(name).wheel_radius_m
        assert s["drive_sim_s"] >= s["planned_length_m"] / top, s
