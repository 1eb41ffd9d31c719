"""The control law on an ideal unicycle (unit test: the closed loop with PyBullet is in tests/nodes)."""

from __future__ import annotations

import math

import pytest

from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step, project
from turnpath_hil.kinematics import PlanarPose, integrate_wheel_deltas
from turnpath_hil.planner.path import ArcSegment, LineSegment
from turnpath_hil.robot_model import load_robot_model

PARAMS = ControlParams.for_robot(load_robot_model())
R = 0.22


def l_turn() -> PathTrack:
    """1 m east, a quarter circle left of radius R, 1 m north: G1 at both joints."""
    return PathTrack.of(
        [
            LineSegment((0.0, 0.0), (1.0, 0.0)),
            ArcSegment((1.0, R), R, -math.pi / 2, math.pi / 2),
            LineSegment((1.0 + R, R), (1.0 + R, R + 1.0)),
        ]
    )


def drive(track: PathTrack, pose: PlanarPose, ticks: int = 3000, lag: float = 0.0):
    """Integrate the exact unicycle with optional first-order wheel lag; returns poses and outputs."""
    state = ControllerState()
    wl = wr = 0.0
    poses, outs = [pose], []
    for _ in range(ticks):
        out, state = control_step(state, pose, track, PARAMS)
        alpha = 1.0 if lag == 0 else min(1.0, PARAMS.dt_s / lag)
        wl += alpha * (out.left_rad_s - wl)
        wr += alpha * (out.right_rad_s - wr)
        pose = integrate_wheel_deltas(
            pose, wl * PARAMS.dt_s, wr * PARAMS.dt_s, PARAMS.wheel_radius_m, PARAMS.wheel_separation_m
        )
        poses.append(pose)
        outs.append(out)
        if out.mode == "done":
            break
    return poses, outs


def test_projection_signs_on_a_left_arc() -> None:
    track = l_turn()
    inside = project(
        track, 1.0 + 0.1 * math.sqrt(0.5), R - 0.1 * math.sqrt(0.5), hint=1
    )  # towards the centre
    assert inside.index == 1 and inside.cross_track_m > 0 and inside.curvature == pytest.approx(1 / R)


@pytest.mark.parametrize("lag", [0.0, 0.03], ids=["ideal", "wheel-lag-30ms"])
def test_follows_an_l_turn_and_stops_at_the_goal(lag: float) -> None:
    poses, outs = drive(l_turn(), PlanarPose(0.0, 0.0, 0.0), lag=lag)
    assert outs[-1].mode == "done"
    goal = l_turn().goal
    assert math.hypot(poses[-1].x - goal[0], poses[-1].y - goal[1]) < 0.02
    assert max(abs(o.cross_track_m) for o in outs) < 0.02
    peak = max(max(abs(o.left_rad_s), abs(o.right_rad_s)) for o in outs)
    assert peak <= PARAMS.max_wheel_speed_rad_s + 1e-9
    assert {"line", "arc"} <= {o.mode for o in outs}


def test_turns_on_the_spot_when_facing_away() -> None:
    _, outs = drive(l_turn(), PlanarPose(0.0, 0.0, math.pi * 0.9))
    assert outs[0].mode == "align" and outs[0].v_m_s == 0.0
    assert outs[-1].mode == "done"


def test_recovers_from_an_offset_start() -> None:
    _, outs = drive(l_turn(), PlanarPose(0.0, 0.05, 0.0))
    assert outs[-1].mode == "done"
    later = [abs(o.cross_track_m) for o in outs[len(outs) // 2 :]]
    assert max(later) < 0.01


def test_no_path_means_standing_still() -> None:
    out, _ = control_step(ControllerState(), PlanarPose(0.0, 0.0, 0.0), None, PARAMS)
    assert (out.left_rad_s, out.right_rad_s, out.mode) == (0.0, 0.0, "idle")
