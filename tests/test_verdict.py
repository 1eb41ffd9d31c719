"""The verdict from ground truth (turnpath_hil/verdict.py): exact ticks on synthetic streams."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pytest

from turnpath_hil.bus.messages import Odometry
from turnpath_hil.path_check import path_facts
from turnpath_hil.planner.path import ArcSegment, LineSegment
from turnpath_hil.verdict import (
    CONTACT_TOLERANCE_M,
    REST_HOLD_S,
    STALL_S,
    Expect,
    Footprint,
    Metrics,
    Outcome,
    Referee,
    RobotJudge,
    RobotRecord,
    checks_for,
    feed,
    judged_source,
    measure,
    odometry_as_pose,
    robot_separation,
    summarise,
    summary_text,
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


# ---- contact from geometry, odometry as the judged pose, path checks ----------------------------

BOX = PolygonObstacle(((1.0, 1.0), (2.0, 1.0), (2.0, 2.0), (1.0, 2.0)))
BOX_WORLD = World(Bounds(0, 0, 4, 4), (BOX, CircleObstacle((3.0, 3.0), 0.2)))
FOOTPRINT_M = 0.113


@dataclass(frozen=True)
class Pose:
    tick: int
    t: float
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    w_rad_s: float = 0.0


@dataclass(frozen=True)
class Contact:
    tick: int
    other: str


def test_a_footprint_that_touches_an_obstacle_collides_without_any_contact_message() -> None:
    """A robot without bumpers drives at the box and stops with its footprint exactly touching it
    (clearance equal to its footprint radius): collision at the first tick it touched."""
    fp = Footprint(BOX_WORLD, FOOTPRINT_M)
    stop_x = 1.0 - FOOTPRINT_M  # the footprint's rim on the box's left side
    xs = [0.5 + 0.005 * k for k in range(500)]
    track = [Pose(k, k * DT, min(x, stop_x), 1.5, 0.25 if x < stop_x else 0.0) for k, x in enumerate(xs)]
    judge = RobotJudge(goal=(3.5, 1.5), tolerance_m=0.05, limit_s=60.0, footprint=fp)
    feed(judge, track, [])
    first = next(p.tick for p in track if p.x >= stop_x - CONTACT_TOLERANCE_M)
    assert (judge.outcome, judge.reason, judge.tick) == ("collision", "obstacle:0", first)
    blind = RobotJudge(goal=(3.5, 1.5), tolerance_m=0.05, limit_s=60.0)  # contact messages only
    feed(blind, track, [])
    assert blind.outcome == "stopped_short"


def test_a_contact_message_still_decides_first_and_walls_and_circles_count() -> None:
    fp = Footprint(BOX_WORLD, FOOTPRINT_M)
    assert fp.touching([(0.1, 0.5), (3.0, 2.75), (0.5, 0.5), (1.5, 0.8)]) == [
        "wall",
        "obstacle:1",
        None,
        None,  # 0.2 m below the box: free
    ]
    track = [Pose(k, k * DT, 0.5, 0.5) for k in range(20)]
    judge = RobotJudge(goal=(3.5, 0.5), tolerance_m=0.05, limit_s=60.0, footprint=fp)
    feed(judge, track, [Contact(4, "robot:r2")])
    assert (judge.outcome, judge.reason, judge.tick) == ("collision", "robot:r2", 4)


def test_odometry_is_judged_only_when_no_ground_truth_comes() -> None:
    assert judged_source(0, [k * DT for k in range(5)]) is None  # 0.08 s: it may still come
    assert judged_source(0, [k * DT for k in range(6)]) == "odometry"
    assert judged_source(1, []) == "ground_truth"
    odom = Odometry(3, 0.06, 1.0, 2.0, math.pi / 2, 0.2, 0.1, 5.0, 6.0)
    pose = odometry_as_pose(odom)
    assert (pose.tick, pose.t, pose.x, pose.y, pose.w_rad_s) == (3, 0.06, 1.0, 2.0, 0.1)
    assert (pose.vx, pose.vy) == pytest.approx((0.0, 0.2))


def test_path_facts_measure_each_rule_of_a_valid_path() -> None:
    start, goal = (0.5, 0.5), (3.5, 0.5)
    corner = (0.5, 0.5), (0.5, 3.5), (3.5, 3.5)  # up the left wall, then along the top one
    through = (LineSegment((0.5, 1.5), (3.5, 1.5)),)
    f = path_facts(BOX_WORLD, through, (0.5, 1.5), (3.5, 1.5))
    assert f.min_clearance_m == 0.0 and f.start_error_m == 0.0 and f.goal_error_m == 0.0
    gap = (LineSegment(start, (2.0, 0.5)), LineSegment((2.0, 0.52), goal))
    g = path_facts(BOX_WORLD, gap, (0.6, 0.5), goal)
    assert g.max_gap_m == pytest.approx(0.02) and g.start_error_m == pytest.approx(0.1)
    assert g.min_clearance_m == pytest.approx(0.48)  # the box's bottom at y = 1
    poly = tuple(LineSegment(a, b) for a, b in itertools.pairwise(corner))
    p = path_facts(BOX_WORLD, poly, start, corner[-1])
    assert not p.g1 and p.max_heading_jump_rad == pytest.approx(math.pi / 2)
    assert p.max_curvature_per_m == 0.0 and p.min_clearance_m == pytest.approx(0.3)  # above the circle
    # a quarter arc of radius 0.3 round the circle (3, 3, r 0.2): clearance 0.1, curvature 1/0.3
    arc = ArcSegment((3.0, 3.0), 0.3, -math.pi / 2, math.pi / 2)
    lead_in = LineSegment((2.0, 2.7), arc.start_point)
    a = path_facts(BOX_WORLD, (lead_in, arc), (2.0, 2.7), arc.end_point)
    assert a.g1 and a.max_curvature_per_m == pytest.approx(1 / 0.3)
    assert a.min_clearance_m == pytest.approx(0.1, abs=1e-4) and a.min_clearance_m <= 0.1


def test_every_arriving_path_is_checked_and_the_worst_one_counts() -> None:
    good = (LineSegment((0.5, 0.5), (3.5, 0.5)),)
    bad = (LineSegment((0.5, 0.5), (0.5, 1.5)), LineSegment((0.5, 1.5), (3.5, 1.5)))  # through the box
    track = [Pose(k, k * DT, 3.5, 0.5) for k in range(20)]
    rec = RobotRecord(
        "robot",
        (3.5, 0.5),
        truth=track,
        truth_raw=[b"x"] * 20,
        limit_s=60.0,
        paths=[(good, (0.5, 0.5)), (bad, (0.5, 0.5))],
    )
    judge = RobotJudge(goal=(3.5, 0.5), tolerance_m=0.05, limit_s=60.0)
    feed(judge, track, [])
    rec.judge = judge
    s = summarise("s", BOX_WORLD, Expect(path_g1=True), 0.22, [rec])
    failed = sorted(c["check"] for c in s.checks if not c["passed"])
    assert failed == ["path_clearance", "path_g1", "path_goal"]  # bad ends at (3.5, 1.5)
    assert (s.robots[0].paths_checked, s.path_g1, s.max_path_curvature_per_m) == (2, False, 0.0)
    assert s.judged_from == "ground_truth" and not s.passed


# ---- robots against robots (the Referee) -------------------------------------------------------

OPEN = World(Bounds(0, 0, 4, 2), ())


def head_on(speed_m_s: float = 0.5, ticks: int = 200) -> dict[str, list[Pose]]:
    """r1 from x = 0.5 east, r2 from x = 3.5 west, on y = 1: they meet at x = 2."""
    step = speed_m_s * DT
    return {
        "r1": [Pose(k, k * DT, 0.5 + step * k, 1.0, speed_m_s) for k in range(ticks)],
        "r2": [Pose(k, k * DT, 3.5 - step * k, 1.0, -speed_m_s) for k in range(ticks)],
    }


def judges_for(goals: dict[str, tuple[float, float]]) -> dict[str, RobotJudge]:
    return {
        name: RobotJudge(goal=goal, tolerance_m=0.05, limit_s=60.0, footprint=Footprint(OPEN, FOOTPRINT_M))
        for name, goal in goals.items()
    }


def first_touch(tracks: dict[str, list[Pose]]) -> int:
    """The first tick at which the two footprints are within the contact tolerance (brute force)."""
    return next(
        a.tick
        for a, b in zip(tracks["r1"], tracks["r2"], strict=True)
        if math.hypot(a.x - b.x, a.y - b.y) <= 2 * FOOTPRINT_M + CONTACT_TOLERANCE_M
    )


def test_two_robots_whose_footprints_meet_both_end_as_collision_naming_each_other() -> None:
    """No contact message at all (an outside simulator without bumpers): the referee sees the two
    footprints meet in the judged poses of one tick and ends both robots there, each naming the
    other; tick by tick as the launcher's drive and simulate() offer samples, or all at once."""
    tracks = head_on()
    touch = first_touch(tracks)
    live = judges_for({"r1": (3.5, 1.0), "r2": (0.5, 1.0)})
    ref = Referee(live)
    for k in range(len(tracks["r1"])):
        for name, track in tracks.items():
            ref.offer(name, track[k : k + 1])
        ref.judge()
    verdicts = {n: (j.outcome, j.reason, j.tick) for n, j in live.items()}
    assert verdicts == {
        "r1": (Outcome.COLLISION, "robot:r2", touch),
        "r2": (Outcome.COLLISION, "robot:r1", touch),
    }
    assert ref.done and ref.count("r1") == ref.count("r2") == touch + 1  # samples up to the verdict
    whole = judges_for({"r1": (3.5, 1.0), "r2": (0.5, 1.0)})  # a recording: every sample at once
    ref = Referee(whole)
    for name, track in tracks.items():
        ref.offer(name, track)
    ref.judge(complete=True)
    assert {n: (j.outcome, j.reason, j.tick) for n, j in whole.items()} == verdicts


def test_robot_contact_messages_end_both_robots_and_a_decided_robot_keeps_its_verdict() -> None:
    tracks = head_on()
    judges = judges_for({"r1": (3.5, 1.0), "r2": (0.5, 1.0)})
    ref = Referee(judges, radii={"r1": 0.0, "r2": 0.0})  # centres only: the messages decide
    ref.offer("r1", tracks["r1"], [Contact(40, "robot:r2")])
    ref.offer("r2", tracks["r2"], [Contact(40, "robot:r1")])
    ref.judge()
    assert [(j.outcome, j.reason, j.tick) for j in judges.values()] == [
        ("collision", "robot:r2", 40),
        ("collision", "robot:r1", 40),
    ]
    # r2 sits at its goal (reached at tick 10) when r1 drives into it: r1 collides, r2 stays reached
    parked = [Pose(k, k * DT, 2.0, 1.0) for k in range(200)]
    judges = judges_for({"r1": (3.5, 1.0), "r2": (2.0, 1.0)})
    ref = Referee(judges)
    ref.offer("r1", tracks["r1"])
    ref.offer("r2", parked)
    ref.judge(complete=True)
    assert (judges["r2"].outcome, judges["r2"].tick) == ("reached", 10)
    assert (judges["r1"].outcome, judges["r1"].reason) == ("collision", "robot:r2")


def test_the_summary_reports_the_closest_approach_and_expect_bounds_it() -> None:
    tracks = head_on()
    records = []
    judges = judges_for({"r1": (3.5, 1.0), "r2": (0.5, 1.0)})
    ref = Referee(judges)
    for name, track in tracks.items():
        ref.offer(name, track)
    ref.judge(complete=True)
    for name, goal in (("r1", (3.5, 1.0)), ("r2", (0.5, 1.0))):
        n = ref.count(name)
        records.append(RobotRecord(name, goal, truth=tracks[name][:n], limit_s=60.0, judge=judges[name]))
    s = summarise("head_on", OPEN, Expect(min_robot_separation_m=0.1), 0.22, records)
    touch = first_touch(tracks)
    a, b = tracks["r1"][touch], tracks["r2"][touch]
    closest = math.hypot(a.x - b.x, a.y - b.y) - 2 * FOOTPRINT_M
    assert s.min_robot_separation_m == pytest.approx(closest, abs=1e-12)
    assert [r.min_robot_separation_m for r in s.robots] == [s.min_robot_separation_m] * 2
    failed = {(c["robot"], c["check"]): c["value"] for c in s.checks if not c["passed"]}
    assert failed[("r1", "robot_contact")] == "r2" and failed[("r2", "robot_contact")] == "r1"
    assert failed[("r1", "min_robot_separation_m")] == pytest.approx(closest, abs=1e-12)
    assert (s.outcome, s.reason) == ("collision", "robot:r2")
    text = summary_text(s).splitlines()  # what run and report print: each robot, its checks beneath
    r1, r2 = (
        next(i for i, line in enumerate(text) if line.startswith(f"  {n}: collision")) for n in ("r1", "r2")
    )
    assert "    check failed: robot_contact = r2 (limit none)" in text[r1 + 1 : r2]
    assert "    check failed: robot_contact = r1 (limit none)" in text[r2 + 1 :]
    alone = summarise("alone", OPEN, Expect(), 0.22, records[:1])
    assert alone.min_robot_separation_m is None and alone.robots[0].min_robot_separation_m is None
    assert math.isnan(robot_separation(tracks["r1"][:3], tracks["r2"][5:], 0.1, 0.1))  # no common tick
