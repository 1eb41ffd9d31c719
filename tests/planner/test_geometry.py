"""Geometry helpers: tangents, merging (§4.3), danger circles, gaps, clearance, free arcs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, box
from shapely.geometry.polygon import orient

from turnpath_hil.geometry import (
    ClearanceField,
    ccw_delta,
    danger_circles,
    dangerous_gaps,
    directed_tangents,
    merge_polygons,
)
from turnpath_hil.geometry.clearance import ragged_ranges
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

BIG = Bounds(-10, -10, 10, 10)


def rect(x0: float, y0: float, x1: float, y1: float) -> PolygonObstacle:
    return PolygonObstacle(((x0, y0), (x1, y0), (x1, y1), (x0, y1)))


coord = st.floats(-3, 3, allow_nan=False)
radius = st.floats(0.0, 1.0, allow_nan=False)


@settings(derandomize=True, max_examples=200, deadline=None)
@given(coord, coord, radius, coord, coord, radius, st.sampled_from([1, -1]), st.sampled_from([1, -1]))
def test_directed_tangents_touch_both_circles_with_the_right_winding(x1, y1, r1, x2, y2, r2, o1, o2):
    c1, c2 = np.array([x1, y1]), np.array([x2, y2])
    t1, t2, ok = directed_tangents(c1, o1 * r1, c2, o2 * r2)
    if not ok:
        assert math.dist(c1, c2) <= abs(o2 * r2 - o1 * r1) * (1 + 1e-9) + 1e-12
        return
    u = t2 - t1
    L = math.hypot(*u)
    if L < 1e-9:
        return
    u = u / L
    for c, r, o, t in ((c1, r1, o1, t1), (c2, r2, o2, t2)):
        assert math.dist(c, t) == pytest.approx(r, abs=1e-9)
        # Centre on the left of travel for counter-clockwise, on the right for clockwise.
        cross = u[0] * (c[1] - t[1]) - u[1] * (c[0] - t[0])
        assert cross == pytest.approx(o * r, abs=1e-9)


def test_ccw_delta_wraps_and_snaps_full_turns():
    assert ccw_delta(0.1, 0.0) == pytest.approx(2 * math.pi - 0.1)
    assert ccw_delta(2.0, 2.0 - 1e-12) == 0.0


def test_touching_and_overlapping_polygons_merge_into_one():
    sharing_an_edge = World(BIG, (rect(0, 0, 1, 1), rect(1, 0, 2, 1)))
    (merged,) = merge_polygons(sharing_an_edge)
    assert len(merged.exterior.coords) - 1 == 6  # the shared points stay on straight edges
    assert len(danger_circles((merged,), (), 0.2)) == 4  # ... and carry no danger circle
    # Touching at one corner: two polygons for shapely, one obstacle (gap 0) for the planner.
    corner = World(BIG, (rect(0, 0, 1, 1), rect(1, 1, 2, 2)))
    assert dangerous_gaps(corner, 0.2).groups == ((0, 1),)
    overlapping = World(BIG, (rect(0, 0, 1, 1), rect(0.5, 0.5, 1.5, 1.5)))
    (merged,) = merge_polygons(overlapping)
    assert merged.area == pytest.approx(1.75)
    apart = World(BIG, (rect(0, 0, 1, 1), rect(2, 0, 3, 1)))
    assert len(merge_polygons(apart)) == 2


def test_ring_of_touching_walls_keeps_its_hole():
    ring = World(
        BIG, (rect(0, 0, 3, 0.2), rect(2.8, 0.2, 3, 3), rect(0, 2.8, 2.8, 3), rect(0, 0.2, 0.2, 2.8))
    )
    (merged,) = merge_polygons(ring)
    assert len(merged.interiors) == 1


def test_only_convex_corners_carry_danger_circles():
    # An L: six corners, one reflex.
    ell = orient(shapely.Polygon([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]), 1.0)
    dc = danger_circles((ell,), (), 0.2)
    assert len(dc) == 5
    assert (1.0, 1.0) not in {tuple(c) for c in dc.centers.tolist()}
    assert np.all(dc.radii == 0.2)


def test_hole_corners_are_convex_towards_the_hole():
    frame = orient(box(0, 0, 4, 4).difference(box(1, 1, 3, 3)), 1.0)
    dc = danger_circles((frame,), (), 0.2)
    # The four outer corners; the hole's corners are reflex for the material (the hole is convex).
    assert len(dc) == 4
    cup = orient(shapely.Polygon([(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)]), 1.0)
    assert len(danger_circles((cup,), (), 0.2)) == 6


def test_circle_obstacles_get_radius_r_plus_R():
    dc = danger_circles((), (CircleObstacle((1.0, 2.0), 0.5),), 0.2)
    assert dc.radii.tolist() == [pytest.approx(0.7)]
    assert dc.cone_sweep.tolist() == [pytest.approx(2 * math.pi)]


def test_dangerous_gaps_group_obstacles_closer_than_2R():
    world = World(BIG, (rect(0, 0, 1, 1), rect(1.39, 0, 2, 1), rect(2.45, 0, 3, 1)))
    clusters = dangerous_gaps(world, 0.2)
    assert sorted(clusters.groups) == [(0, 1), (2,)]
    assert clusters.gaps[0][2] == pytest.approx(0.39)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_segment_checks_agree_with_shapely_distance(seed):
    rng = np.random.default_rng(seed)
    polys = tuple(
        box(*(lambda x, y: (x, y, x + rng.uniform(0.2, 1), y + rng.uniform(0.2, 1)))(*rng.uniform(0, 3, 2)))
        for _ in range(3)
    )
    centers, radii = rng.uniform(0, 4, (2, 2)), rng.uniform(0.1, 0.4, 2)
    field = ClearanceField(Bounds(-1, -1, 5, 5), polys, centers, radii)
    a, b = rng.uniform(-0.5, 4.5, (20, 2)), rng.uniform(-0.5, 4.5, (20, 2))
    R = 0.25
    got = field.segments_clear(a, b, R)
    for k in range(20):
        line = LineString([a[k], b[k]])
        d = min(
            [p.distance(line) for p in polys]
            + [Point(c).distance(line) - r for c, r in zip(centers, radii, strict=True)]
        )
        d = min(d, *(min(p[0] + 1, 5 - p[0], p[1] + 1, 5 - p[1]) for p in (a[k], b[k])))
        if abs(d - R) > 1e-6:
            assert got[k] == (d >= R), (k, d)
        assert field.segment_clear(tuple(a[k]), tuple(b[k]), R) == got[k]


@settings(derandomize=True, max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_free_arcs_agree_with_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    polys = tuple(orient(shapely.Polygon(rng.uniform(0, 3, (3, 2))).convex_hull, 1.0) for _ in range(3))
    polys = tuple(p for p in polys if p.area > 1e-3)
    centers, radii = rng.uniform(0, 3, (2, 2)), rng.uniform(0.1, 0.4, 2)
    field = ClearanceField(Bounds(-0.5, -0.5, 3.5, 3.5), polys, centers, radii)
    c, rho, R = rng.uniform(0, 3, 2), float(rng.uniform(0.15, 0.6)), 0.2
    arcs = field.free_arcs(c, rho, R)
    th = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    pts = c + rho * np.stack([np.cos(th), np.sin(th)], axis=1)
    clear = field.point_clearance(pts) - R
    inside = np.zeros(len(th), dtype=bool)
    for lo, hi in arcs:
        inside |= np.mod(th - lo, 2 * np.pi) <= hi - lo
    decided = np.abs(clear) > 1e-6
    assert np.array_equal(inside[decided], (clear >= 0)[decided])


@settings(derandomize=True, max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_free_arcs_of_many_circles_at_once_are_each_circles_own(seed):
    """free_arcs_many groups the breakpoints, probes and tests of several circles: every circle
    gets exactly (bit for bit) the arcs it gets alone, and those agree with dense sampling."""
    rng = np.random.default_rng(seed)
    polys = tuple(orient(shapely.Polygon(rng.uniform(0, 3, (4, 2))).convex_hull, 1.0) for _ in range(5))
    polys = tuple(p for p in polys if p.area > 1e-3)
    centers, radii = rng.uniform(0, 3, (3, 2)), rng.uniform(0.1, 0.4, 3)
    field = ClearanceField(Bounds(-0.5, -0.5, 3.5, 3.5), polys, centers, radii)
    R = 0.2
    # Probe circles: random ones, and circles of radius R around the polygons' vertices.
    verts = np.concatenate([np.asarray(p.exterior.coords)[:-1] for p in polys])
    cs = np.concatenate([rng.uniform(-0.3, 3.3, (8, 2)), verts])
    rhos = np.concatenate([rng.uniform(0.1, 0.6, 8), np.full(len(verts), R)])
    many = field.free_arcs_many(cs, rhos, R)
    assert len(many) == len(cs)
    th = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    for k in range(len(cs)):
        alone = field.free_arcs(cs[k], float(rhos[k]), R)
        assert alone.shape == many[k].shape and np.array_equal(alone, many[k])
        pts = cs[k] + rhos[k] * np.stack([np.cos(th), np.sin(th)], axis=1)
        clear = field.point_clearance(pts) - R
        inside = np.zeros(len(th), dtype=bool)
        for lo, hi in many[k]:
            inside |= np.mod(th - lo, 2 * np.pi) <= hi - lo
        decided = np.abs(clear) > 1e-6
        assert np.array_equal(inside[decided], (clear >= 0)[decided])
    assert field.free_arcs_many(np.zeros((0, 2)), np.zeros(0), R) == []


def test_ragged_ranges_concatenate_the_ranges():
    assert ragged_ranges(np.array([3, 7, 0]), np.array([0, 2, 1])).tolist() == [7, 8, 0]
    assert ragged_ranges(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)).tolist() == []


@settings(max_examples=40)
@given(st.integers(0, 10_000), st.integers(5, 60))
def test_free_space_from_a_union_without_islands_has_the_full_unions_components(seed, n):
    """`raw_free_space` leaves islands out of the union; which free points share a component must
    not change. Dense random boxes, L shapes, rings with holes and shapes across the box edge."""
    from turnpath_hil.geometry.obstacles import free_component_of, raw_free_space

    rng = np.random.default_rng(seed)
    bounds = Bounds(0, 0, 6, 6)
    shapes = []
    for _ in range(n):
        x, y = rng.uniform(-0.5, 6.5, 2)
        w, h = rng.uniform(0.1, 1.2, 2)
        kind = rng.integers(4)
        if kind == 0:
            shapes.append(box(x, y, x + w, y + h))
        elif kind == 1:  # an L
            shapes.append(box(x, y, x + w, y + 0.2).union(box(x, y, x + 0.2, y + h)))
        elif kind == 2:  # a ring: free space inside its hole
            shapes.append(
                box(x, y, x + w + 0.5, y + h + 0.5).difference(
                    box(x + 0.2, y + 0.2, x + w + 0.3, y + h + 0.3)
                )
            )
        else:
            shapes.append(Point(x, y).buffer(w / 2, quad_segs=8))
    arr = np.array(shapes, dtype=object)
    full = shapely.box(0, 0, 6, 6).difference(shapely.union_all(arr))
    fast = raw_free_space(bounds, arr)
    pts = rng.uniform(0, 6, (80, 2))
    pts = pts[~shapely.intersects(shapely.union_all(arr), shapely.points(pts))]  # free points only
    want = [free_component_of(full, *p) for p in pts]
    got = [free_component_of(fast, *p) for p in pts]
    assert None not in want and None not in got
    for i in range(len(pts)):
        for j in range(i):
            assert (want[i] == want[j]) == (got[i] == got[j]), (pts[i], pts[j])


@pytest.mark.parametrize(
    ("side", "shapes", "inside", "outside"),
    [
        # An L across the box's corner cuts the corner off: it touches no other shape, only the walls.
        (6, [box(5.3, 5.3, 6.3, 5.5).union(box(5.3, 5.3, 5.5, 6.3))], (5.8, 5.8), (1.0, 1.0)),
        # Two U shapes that only touch at two points enclose (2, 2).
        (
            8,
            [
                shapely.Polygon([(1, 1), (3, 1), (3, 2), (2.8, 2), (2.8, 1.2), (1.2, 1.2), (1.2, 2), (1, 2)]),
                shapely.Polygon([(1, 2), (1.2, 2), (1.2, 2.8), (2.8, 2.8), (2.8, 2), (3, 2), (3, 3), (1, 3)]),
            ],
            (2.0, 2.0),
            (5.0, 5.0),
        ),
        # A multi-part shape with a ring in it encloses (3, 3) although it touches nothing.
        (
            8,
            [shapely.MultiPolygon([box(1, 1, 5, 5).difference(box(2, 2, 4, 4)), box(5.5, 5.5, 5.8, 5.8)])],
            (3, 3),
            (0.5, 0.5),
        ),
    ],
    ids=["wall-corner", "touching-at-points", "multipolygon-ring"],
)
def test_free_space_without_islands_keeps_what_encloses(side, shapes, inside, outside):
    """The cases a random test rarely draws: walls, touching at single points, multi-part shapes."""
    from turnpath_hil.geometry.obstacles import free_component_of, raw_free_space

    free = raw_free_space(Bounds(0, 0, side, side), np.array(shapes, dtype=object))
    a, b = free_component_of(free, *inside), free_component_of(free, *outside)
    assert a is not None and b is not None and a != b
