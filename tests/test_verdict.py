"""The verdict from ground truth (turnpath_hil/verdict.py): exact ticks on synthetic streams."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from turnpath_hil.verdict import (
    REST_HOLD_S,
    STALL_S,
    Expect,
    Metrics,
    RobotJudge,
    checks_for,
    measure,
    time_limit,
)
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

DT = 0.02  # 50 Hz ticks


def feed_track(judge: RobotJudge, track: list[tuple[float, float, float, float]]) -> None:
    """``track``: (x, y, v, w) per tick; v along +x."""
    for k, (x, y, v, w) in enumerate(track):
        judge.feed(k, k * DT, x, y, v, 0.0, w)


def test_reached_needs_rest_held_for_the_hold_time_within_tolerance() -> None:
    judge = RobotJudge(goal=(1.0, 0.0), tolerance_m=0.05, limit_s=100.0)
    # drives in at 0.1 m/s, arrives at tick 10, rests from tick 10 on
    track = [(0.9 + 0.01 * k, 0.0, 0.5, 0.0) for k in range(10)] + [(1.0, 0.0, 0.0, 0.0)] * 40
    feed_track(judge, track)
    assert judge.outcome == "reached"
    assert judge.tick == 10 + round(REST_HOLD_S / DT)


def test_passing_through_the_goal_is_not_reaching_it() -> None:
    judge = RobotJudge(goal=(1.0, 0.0), tolerance_m=0.05, limit_s=3.0)
    track = [(0.5 + 0.01 * k, 0.0, 0.5, 0.0) for k in range(400)]  # never rests
    feed_track(judge, track)
    assert judge.outcome == "timeout"


def test_turning_on_the_spot_at_the_goal_is_not_rest() -> None:
    judge = RobotJudge(goal=(1.0, 0.0), tolerance_m=0.05, limit_s=2.0)
    feed_track(judge, [(1.0, 0.0, 0.0, 0.5)] * 200)
    assert judge.outcome == "timeout"


def test_a_controller_that_stops_short_is_stopped_short_whatever_it_claims() -> None:
    judge = RobotJudge(goal=(3.0, 0.0), tolerance_m=0.05, limit_s=100.0)
    track = [(0.01 * k, 0.0, 0.5, 0.0) for k in range(100)] + [(1.0, 0.0, 0.0, 0.0)] * 400
    feed_track(judge, track)
    assert judge.outcome == "stopped_short"
    assert judge.tick == 100 + round(STALL_S / DT)
    assert "2.000 m from the goal" in judge.reason


def test_a_robot_that_never_moves_stops_short_after_the_stall_time() -> None:
    judge = RobotJudge(goal=(3.0, 0.0), tolerance_m=0.05, limit_s=100.0)
    feed_track(judge, [(0.0, 0.0, 0.0, 0.0)] * 400)
    assert judge.outcome == "stopped_short"
    assert "never moved" in judge.reason


def test_first_decision_stands() -> None:
    judge = RobotJudge(goal=(0.0, 0.0), tolerance_m=0.05, limit_s=100.0)
    judge.decide("collision", "obstacle:2", 7)
    feed_track(judge, [(0.0, 0.0, 0.0, 0.0)] * 40)
    assert (judge.outcome, judge.reason, judge.tick) == ("collision", "obstacle:2", 7)


def test_same_stream_same_verdict_tick() -> None:
    rng = np.random.default_rng(3)
    track = [
        (float(x), 0.0, float(v), 0.0)
        for x, v in zip(np.linspace(0, 1, 300), rng.uniform(0, 0.2, 300), strict=False)
    ]
    track += [(1.0, 0.0, 0.0, 0.0)] * 30
    ticks = set()
    for _ in range(3):
        judge = RobotJudge(goal=(1.0, 0.0), tolerance_m=0.05, limit_s=100.0)
        feed_track(judge, track)
        ticks.add((judge.outcome, judge.tick))
    assert len(ticks) == 1


def test_time_limit_grows_with_the_path() -> None:
    assert time_limit(31.0, 0.25) > 31.0 / 0.25  # a 31 m path is drivable within its limit
    assert time_limit(0.0, 0.25) == 20.0
    assert time_limit(10.0, 0.0) == 20.0  # no speed: just the base


def test_measure_matches_brute_force() -> None:
    world = World(
        Bounds(0, 0, 10, 10),
        (PolygonObstacle(((4.0, 4.0), (6.0, 4.0), (6.0, 6.0), (4.0, 6.0))), CircleObstacle((2.0, 8.0), 0.5)),
    )
    t = np.linspace(0, 1, 500)
    xy = np.stack([1 + 8 * t, 3 + 0.5 * np.sin(6 * t)], axis=1)
    path = np.stack([1 + 8 * t, np.full_like(t, 3.0)], axis=1)
    m = measure(world, xy, (9.0, 3.0), path)
    assert m.driven_length_m == pytest.approx(sum(math.dist(a, b) for a, b in itertools.pairwise(xy)))
    walls = np.minimum.reduce([xy[:, 0], 10 - xy[:, 0], xy[:, 1], 10 - xy[:, 1]])
    box_d = np.hypot(
        np.maximum(np.maximum(4 - xy[:, 0], xy[:, 0] - 6), 0),
        np.maximum(np.maximum(4 - xy[:, 1], xy[:, 1] - 6), 0),
    )
    circ = np.hypot(xy[:, 0] - 2, xy[:, 1] - 8) - 0.5
    assert m.min_clearance_m == pytest.approx(float(np.min(np.minimum.reduce([walls, box_d, circ]))))
    assert m.max_cross_track_m == pytest.approx(0.5, abs=2e-3)
    assert m.goal_error_m == pytest.approx(math.dist(xy[-1], (9.0, 3.0)))


def test_checks_cover_every_expectation() -> None:
    expect = Expect(goal_tolerance_m=0.01, max_time_s=5.0, min_clearance_m=0.3, max_cross_track_m=0.002)
    cs = checks_for(expect, "r", "reached", Metrics(1.0, 0.25, 0.003, 0.004), 4.0, 5.0, 0)
    got = {c.check: c.passed for c in cs}
    assert got == {
        "outcome": True,
        "goal_error_m": True,
        "sim_time_s": True,
        "min_clearance_m": False,
        "max_cross_track_m": False,
        "contacts": True,
    }


def test_expected_no_path_passes_only_when_the_robot_did_not_move() -> None:
    expect = Expect(outcome="no_path")
    still = checks_for(expect, "r", "no_path", Metrics(0.0), 0.0, 20.0, 0)
    moved = checks_for(expect, "r", "no_path", Metrics(0.5), 0.0, 20.0, 0)
    assert all(c.passed for c in still)
    assert not all(c.passed for c in moved)
    reached = checks_for(expect, "r", "reached", Metrics(2.0, 0.3, 0.01, 0.0), 9.0, 20.0, 0)
    assert not all(c.passed for c in reached)
