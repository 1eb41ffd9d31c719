"""The turning-point planner: exact lengths on hand-checked scenes, reasons, types, caching."""

from __future__ import annotations

import itertools
import json
import math

import pytest

from tests.planner._check import g1_defect, sampled_clearance
from turnpath_hil.planner import (
    ArcSegment,
    LineSegment,
    NoPath,
    PlannedPath,
    path_to_json,
    plan_path,
    plan_sides,
    prepare,
)
from turnpath_hil.planner.turning_points import PreparedWorld
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

R = 0.25
BOX = World(Bounds(0, 0, 4, 4), (PolygonObstacle(((1.5, 1.0), (2.5, 1.0), (2.5, 3.0), (1.5, 3.0))),))


def rect(x0: float, y0: float, x1: float, y1: float) -> PolygonObstacle:
    return PolygonObstacle(((x0, y0), (x1, y0), (x1, y1), (x0, y1)))


def detour_length(d: float, r: float, edge: float) -> float:
    """Start and goal at distance d from two corner centres, symmetric around a box edge."""
    tangent = math.sqrt(d * d - r * r)
    # Heading of the tangent leg relative to the edge, then the arc back to the edge direction.
    turn = math.atan2(1.0, 1.0) + math.asin(r / d)
    return 2 * tangent + edge + 2 * r * turn


def test_free_line_is_one_segment_without_turning_points():
    p = plan_path(BOX, (0.5, 0.5), (3.5, 0.5), R)
    assert isinstance(p, PlannedPath)
    assert p.segments == (LineSegment((0.5, 0.5), (3.5, 0.5)),)
    assert p.turning_points == ()
    assert p.length == pytest.approx(3.0)


def test_detour_around_a_box_has_the_analytic_length():
    p = plan_path(BOX, (0.5, 2.0), (3.5, 2.0), R)
    assert isinstance(p, PlannedPath)
    assert p.length == pytest.approx(detour_length(math.sqrt(2.0), R, 1.0), rel=1e-12)
    kinds = [type(s).__name__ for s in p.segments]
    assert kinds == ["LineSegment", "ArcSegment", "LineSegment", "ArcSegment", "LineSegment"]
    assert all(s.radius == R for s in p.segments if isinstance(s, ArcSegment))
    assert p.min_clearance == pytest.approx(R, abs=1e-9)
    assert max(g1_defect(p)) < 1e-9
    assert sampled_clearance(BOX, p) >= R - 1e-6


def test_arcs_around_circle_obstacles_have_radius_r_plus_R():
    world = World(Bounds(0, 0, 4, 4), (CircleObstacle((2.0, 2.0), 0.5),))
    p = plan_path(world, (0.5, 2.0), (3.5, 2.0), R)
    assert isinstance(p, PlannedPath)
    (arc,) = [s for s in p.segments if isinstance(s, ArcSegment)]
    assert arc.radius == pytest.approx(0.75)
    d, r = 1.5, 0.75
    expected = 2 * math.sqrt(d * d - r * r) + r * (math.pi - 2 * math.acos(r / d))
    assert p.length == pytest.approx(expected, rel=1e-12)


def test_walls_count_as_obstacles():
    # The only way is between the box and the wall: 0.6 m wide, R = 0.25 fits, R = 0.31 does not.
    world = World(Bounds(0, 0, 4, 4), (rect(1.5, 0.6, 2.5, 4.0),))
    ok = plan_path(world, (0.5, 2.0), (3.5, 2.0), 0.25)
    assert isinstance(ok, PlannedPath)
    assert ok.min_clearance == pytest.approx(0.25, abs=1e-9)
    blocked = plan_path(world, (0.5, 2.0), (3.5, 2.0), 0.31)
    assert isinstance(blocked, NoPath) and blocked.reason == "gap_too_narrow"


@pytest.mark.parametrize(
    ("start", "goal", "reason"),
    [
        ((0.1, 2.0), (3.5, 2.0), "start_blocked"),
        ((0.5, 2.0), (2.0, 2.0), "goal_blocked"),
        ((-1.0, 2.0), (3.5, 2.0), "start_blocked"),
    ],
    ids=["start-near-wall", "goal-in-obstacle", "start-outside"],
)
def test_blocked_endpoints_are_reported(start, goal, reason):
    res = plan_path(BOX, start, goal, R)
    assert isinstance(res, NoPath) and res.reason == reason


def test_enclosed_goal_vs_gap_too_narrow():
    ring = (rect(1, 1, 3, 1.2), rect(2.8, 1.2, 3, 3), rect(1, 2.8, 2.8, 3), rect(1, 1.2, 1.2, 2.8))
    closed = plan_path(World(Bounds(0, 0, 4, 4), ring), (0.5, 0.5), (2.0, 2.0), R)
    assert isinstance(closed, NoPath) and closed.reason == "goal_enclosed"
    # Same ring with a 0.4 m opening (< 2R = 0.5): only the inflation closes it.
    opened = (rect(1, 1, 3, 1.2), rect(2.8, 1.2, 3, 3), rect(1, 2.8, 2.8, 3), rect(1, 1.6, 1.2, 2.8))
    narrow = plan_path(World(Bounds(0, 0, 4, 4), opened), (0.5, 0.5), (2.0, 2.0), R)
    assert isinstance(narrow, NoPath) and narrow.reason == "gap_too_narrow"
    assert "2R" in narrow.detail


def test_local_minimum_cup_is_left_over_the_rim():
    cup = PolygonObstacle(
        ((1.2, 1.0), (1.4, 1.0), (1.4, 2.2), (2.6, 2.2), (2.6, 1.0), (2.8, 1.0), (2.8, 2.4), (1.2, 2.4))
    )
    world = World(Bounds(0, 0, 4, 4), (cup,))
    p = plan_path(world, (2.0, 1.6), (2.0, 3.4), 0.22)
    assert isinstance(p, PlannedPath)
    assert p.length > 3.0  # down out of the cup, round a leg, up again
    assert sampled_clearance(world, p) >= 0.22 - 1e-6


def test_plan_sides_are_the_two_lists_and_the_cheaper_wins():
    sides = plan_sides(BOX, (0.5, 2.0), (3.5, 1.9), R)
    assert sides is not None
    assert isinstance(sides.left, PlannedPath) and isinstance(sides.right, PlannedPath)
    best = plan_path(BOX, (0.5, 2.0), (3.5, 1.9), R)
    assert best.length == pytest.approx(min(sides.left.length, sides.right.length))
    assert sides.left.length != pytest.approx(sides.right.length)
    assert plan_sides(BOX, (0.5, 0.5), (3.5, 0.5), R) is None  # P_s sees P_T: no choice


def test_prepared_world_is_cached_and_warm_plans_match_cold_ones():
    world = World(Bounds(0, 0, 4, 4), (rect(1, 1, 2, 2), rect(2.5, 2, 3, 3.5)))
    assert prepare(world, R) is prepare(world, R)
    fresh = PreparedWorld(world, R)
    cold = plan_path(world, (0.5, 0.5), (3.5, 3.5), R, prepared=fresh)
    warm = plan_path(world, (0.5, 0.5), (3.5, 3.5), R, prepared=fresh)
    assert cold.segments == warm.segments
    with pytest.raises(ValueError, match="safety_radius must be > 0"):
        PreparedWorld(world, 0.0)


def test_path_methods_and_json_encoding():
    p = plan_path(BOX, (0.5, 2.0), (3.5, 2.0), R)
    assert isinstance(p, PlannedPath)
    assert p.point_at(0.0) == pytest.approx((0.5, 2.0))
    assert p.point_at(p.length) == pytest.approx((3.5, 2.0))
    pts = p.sample(0.01)
    assert pts.shape[1] == 2 and tuple(pts[0]) == (0.5, 2.0) and tuple(pts[-1]) == pytest.approx((3.5, 2.0))
    steps = [math.dist(a, b) for a, b in itertools.pairwise(pts)]
    assert max(steps) <= 0.01 + 1e-9
    assert p.heading_at(p.length / 2) == pytest.approx(0.0, abs=1e-9)  # along the top edge
    doc = path_to_json(p)
    assert json.loads(json.dumps(doc)) == doc  # plain JSON types only
    assert set(doc) == {
        "status",
        "reason",
        "length",
        "turning_points",
        "segments",
        "min_clearance",
        "planning_ms",
    }
    assert doc["status"] == "ok" and doc["reason"] is None
    assert doc["segments"][0] == {"kind": "line", "start": [0.5, 2.0], "end": list(p.segments[0].end)}
    arc = doc["segments"][1]
    assert set(arc) == {"kind", "center", "radius", "start_angle", "sweep"} and arc["kind"] == "arc"
    nothing = path_to_json(NoPath("gap_too_narrow", "x", 1.0))
    assert nothing["status"] == "no_path" and nothing["reason"] == "gap_too_narrow"
    with pytest.raises(ValueError, match="unknown no-path reason"):
        NoPath("stuck", "", 0.0)


def test_non_finite_points_are_rejected():
    with pytest.raises(ValueError, match="finite"):
        plan_path(BOX, (math.nan, 1.0), (3.5, 2.0), R)


def test_on_expand_sees_every_expanded_node_and_changes_nothing():
    """The measurement hook of ``_search`` (bench/planner.py --lazy-count) only observes."""
    import numpy as np

    from turnpath_hil.planner.turning_points import _search

    pw = PreparedWorld(BOX, R)
    s, t = np.array([0.5, 2.0]), np.array([3.5, 2.0])
    seen: list[tuple[int, int, float]] = []
    plain = _search(pw, s, t)
    hooked = _search(pw, s, t, on_expand=lambda node, budget: seen.append((node.circle, node.orient, budget)))
    assert plain is not None and hooked is not None
    assert hooked[0][hooked[1]].g == plain[0][plain[1]].g
    assert seen and all(c >= 0 and o in (-1, 1) and b >= 0 for c, o, b in seen)
    # Every node on the optimal chain but the goal was expanded.
    chain, key = [], hooked[0][hooked[1]].parent
    while key is not None:
        chain.append((hooked[0][key].circle, hooked[0][key].orient))
        key = hooked[0][key].parent
    assert set(chain) <= {(c, o) for c, o, _ in seen}


def test_the_search_loops_float_angle_delta_is_ccw_delta_bit_for_bit():
    """The search's inner loop turns angles in Python floats (`ccw_delta_float`); the array form is
    `ccw_delta`. They must agree to the last bit, or warm and cold answers could drift apart."""
    import numpy as np

    from turnpath_hil.geometry import ccw_delta
    from turnpath_hil.geometry.tangents import ccw_delta_float as _ccw

    rng = np.random.default_rng(13)
    two_pi = 2 * math.pi
    edge = [0.0, -0.0, 1e-13, -1e-13, two_pi, -two_pi, two_pi - 1e-9, two_pi - 1e-10, math.pi, -math.pi]
    a = np.concatenate([rng.uniform(-10, 10, 4000), np.repeat(edge, len(edge))])
    b = np.concatenate([rng.uniform(-10, 10, 4000), np.tile(edge, len(edge))])
    b[:500] = a[:500] - rng.uniform(-1e-9, 1e-9, 500)  # nearly a full turn or none
    want = ccw_delta(a, b)
    got = np.array([_ccw(x, y) for x, y in zip(a.tolist(), b.tolist(), strict=True)])
    assert np.array_equal(want.view(np.int64), got.view(np.int64))
