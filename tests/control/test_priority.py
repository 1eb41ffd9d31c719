"""The priority rule (``coordination: priority``) as a pure function: zones, holds, releases."""

from __future__ import annotations

import itertools
import math

import pytest

from turnpath_hil.control import ControllerState, ControlParams, PathTrack
from turnpath_hil.control.priority import (
    HOLD_DISTANCE_M,
    PriorityGate,
    hold_step,
    priority_gates,
    samples,
    shared_zones,
)
from turnpath_hil.planner.path import ArcSegment, LineSegment

R = 0.2
HORIZONTAL = PathTrack.of([LineSegment((0.0, 2.0), (4.0, 2.0))])  # the earlier robot: x from 0 to 4
VERTICAL = PathTrack.of([LineSegment((2.0, 0.0), (2.0, 4.0))])  # the later one: y from 0 to 4


def test_crossing_lines_share_one_zone_of_4r_on_each() -> None:
    (zone,) = shared_zones(samples(VERTICAL), samples(HORIZONTAL), 2 * R)
    # the vertical path is within 2R of the horizontal one for y in (1.6, 2.4), and the other way round
    assert zone.own_from_m == pytest.approx(1.6, abs=0.021) and zone.own_to_m == pytest.approx(2.4, abs=0.021)
    assert zone.other_from_m == pytest.approx(1.6, abs=0.021)
    assert zone.other_to_m == pytest.approx(2.4, abs=0.021)


def test_paths_apart_share_nothing_and_an_arc_is_sampled_along_its_length() -> None:
    far = PathTrack.of([LineSegment((0.0, 0.0), (4.0, 0.0))])
    beside = PathTrack.of([LineSegment((0.0, 0.41), (4.0, 0.41))])
    assert shared_zones(samples(far), samples(beside), 2 * R) == ()
    arc = PathTrack.of([ArcSegment((0.0, 0.0), 1.0, 0.0, math.pi)])
    points = samples(arc)
    assert points[-1][0] == pytest.approx(math.pi)
    assert max(b[0] - a[0] for a, b in itertools.pairwise(points)) <= 0.02 + 1e-12
    assert all(math.hypot(x, y) == pytest.approx(1.0) for _, x, y in points)


def gate_for_vertical() -> PriorityGate:
    gate = PriorityGate(2 * R, robots_before=1)
    gate.set_other(0, HORIZONTAL)
    gate.set_own(VERTICAL)
    return gate


def test_the_later_robot_holds_short_of_the_zone_until_the_earlier_one_is_past_it() -> None:
    gate = gate_for_vertical()
    entry = 1.6
    # Far from the zone: go, wherever the earlier robot is.
    assert gate.hold(2.0, 1.0, 0, [(0.0, 2.0)]) is None
    # Within HOLD_DISTANCE_M of its entry while the earlier robot has not passed: hold.
    y = entry - HOLD_DISTANCE_M + 0.01
    assert gate.hold(2.0, y, 0, [(0.5, 2.0)]) == 0
    assert gate.hold(2.0, y, 0, [(2.0, 2.0)]) == 0  # in the middle of it
    assert gate.hold(2.0, y, 0, [(2.38, 2.0)]) == 0  # not yet past its end (2.4)
    assert gate.hold(2.0, y, 0, [(2.45, 2.0)]) is None  # past it: go
    assert gate.hold(2.0, y, 0, [(1.0, 2.0)]) == 0  # pushed back before it: where it is counts


def test_a_robot_already_in_the_zone_is_not_held() -> None:
    gate = gate_for_vertical()
    assert gate.hold(2.0, 1.7, 0, [(1.0, 2.0)]) is None  # standing still there would block the other


def test_a_robot_before_without_a_path_is_parked_where_it_is() -> None:
    gate = PriorityGate(2 * R, robots_before=1)
    gate.set_own(VERTICAL)  # the earlier robot has no path (no_path, or none yet)
    assert gate.hold(2.0, 1.0, 0, [(2.0, 2.0)]) is None  # its 2R disc starts at y = 1.6: far
    assert gate.hold(2.0, 1.5, 0, [(2.0, 2.0)]) == 0  # 0.1 m short of it: hold
    assert gate.hold(2.0, 1.5, 0, [(3.0, 2.0)]) is None  # it was moved away: go


def test_the_first_robot_yields_to_nobody_and_each_later_one_to_every_earlier_one() -> None:
    gates = priority_gates([HORIZONTAL, VERTICAL, None], 2 * R)
    assert gates[0] is None
    assert gates[1] is not None and gates[1].hold(2.0, 1.5, 0, [(0.5, 2.0)]) == 0
    assert gates[2] is not None and gates[2].hold(0.0, 0.0, 0, [(0.5, 2.0), (2.0, 0.5)]) is None  # no path


def test_holding_ramps_the_wheels_to_zero_and_keeps_the_mode() -> None:
    params = ControlParams(wheel_radius_m=0.05, wheel_separation_m=0.3, max_wheel_speed_rad_s=10.0)
    state = ControllerState(segment_index=2, speed_m_s=0.25, mode="line", left_rad_s=5.0, right_rad_s=-0.2)
    step = params.max_wheel_accel_rad_s2 * params.dt_s
    out, after = hold_step(state, params)
    assert (out.left_rad_s, out.right_rad_s) == pytest.approx((5.0 - step, 0.0))
    assert (after.mode, after.segment_index, after.speed_m_s) == ("line", 2, 0.0)
    for _ in range(20):
        out, after = hold_step(after, params)
    assert (out.left_rad_s, out.right_rad_s, out.v_m_s) == (0.0, 0.0, 0.0)
