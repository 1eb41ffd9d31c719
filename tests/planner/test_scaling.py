"""The fast paths of the planner at scale give the answers of the slow ones.

* the visibility bound (geometry/visibility.py) never drops a clear leg: every leg the exhaustive
  candidate set finds clear is found by the bounded one, and the planned lengths agree;
* the straight-line answer needs no danger circles and is the reference's answer;
* long segments checked in pieces agree with one GEOS distance per segment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from turnpath_hil.geometry.visibility import BlockerIndex, covers_circle
from turnpath_hil.planner import PlannedPath, plan_path, plan_reference
from turnpath_hil.planner.turning_points import PreparedWorld
from turnpath_hil.scenegen import random_triangles, random_world

R = 0.2


def _field(seed: int, n: int, side: float):
    s, g = (0.5, side / 2), (side - 0.5, side / 2)
    world = random_world(
        np.random.default_rng(seed),
        n,
        size_m=side,
        obstacle_radius_m=(0.05, 0.15),
        circle_fraction=0.1,
        keep_free=(s, g),
        keep_free_radius_m=0.4,
    )
    return world, s, g


@pytest.mark.parametrize("seed", range(4), ids=lambda s: f"seed{s}")
def test_bounded_legs_are_exactly_the_exhaustive_clear_legs(seed):
    world, _, _ = _field(seed, 150, 6.0)
    bounded, exhaustive = PreparedWorld(world, R), PreparedWorld(world, R, exhaustive=True)
    rng = np.random.default_rng(seed)
    for i in rng.choice(len(bounded.circles), 40, replace=False).tolist():
        for orient in (1, -1):
            a, b = bounded.out_edges(i, orient), exhaustive.out_edges(i, orient)
            assert set(zip(a.target.tolist(), a.target_orient.tolist(), strict=True)) == set(
                zip(b.target.tolist(), b.target_orient.tolist(), strict=True)
            )


@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_bounded_search_plans_the_exhaustive_length(seed):
    world, s, g = _field(100 + seed, 120, 6.0)
    fast = plan_path(world, s, g, R, prepared=PreparedWorld(world, R))
    slow = plan_path(world, s, g, R, prepared=PreparedWorld(world, R, exhaustive=True))
    assert type(fast) is type(slow)
    if isinstance(fast, PlannedPath):
        assert fast.length == pytest.approx(slow.length, rel=1e-9, abs=1e-9)
        assert len(fast.segments) > 1  # the scene needs turning points


def test_no_clear_leg_is_longer_than_the_reach_bound():
    """The certificate itself: clear tangent rays from random circles never outrun ``reach``."""
    world, _, _ = _field(7, 150, 6.0)
    pw = PreparedWorld(world, R, exhaustive=True)
    rng = np.random.default_rng(7)
    checked = 0
    for i in rng.choice(len(pw.circles), 30, replace=False).tolist():
        c, rho = pw.circles.centers[i], float(pw.circles.radii[i])
        for orient in (1, -1):
            reach = pw.blockers.tangent_reach((float(c[0]), float(c[1])), rho, orient)
            e = pw.out_edges(i, orient)
            checked += len(e.length)
            assert (e.length <= reach + 1e-9).all()
    assert checked > 0


def test_an_open_box_bounds_rays_by_its_walls_and_a_gap_is_not_covered():
    idx = BlockerIndex(_bounds(10.0), np.zeros((0, 2)), np.zeros(0), R)
    assert idx.tangent_reach((5.0, 5.0), 0.0, 1) <= 2 * math.hypot(10, 10)
    assert not covers_circle(np.array([0.0, math.pi]), np.array([math.pi - 1e-9, 2 * math.pi]))


def _bounds(side: float):
    from turnpath_hil.world import Bounds

    return Bounds(0.0, 0.0, side, side)


def test_straight_line_needs_no_danger_circles_and_matches_the_reference():
    s, g = (1.0, 5.0), (9.0, 6.0)
    world = random_triangles(np.random.default_rng(5), 400, 10.0, 0.05, (s, g), 0.3)
    pw = PreparedWorld(world, R)
    res = plan_path(world, s, g, R, prepared=pw)
    assert isinstance(res, PlannedPath) and len(res.segments) == 1
    assert res.length == pytest.approx(math.dist(s, g), abs=1e-12)
    assert "circles" not in pw.__dict__  # nothing per corner was built
    small = random_triangles(np.random.default_rng(5), 25, 10.0, 0.05, (s, g), 0.3)
    ref = plan_reference(small, s, g, R)
    mine = plan_path(small, s, g, R)
    assert isinstance(ref, PlannedPath) and isinstance(mine, PlannedPath)
    assert mine.length == pytest.approx(ref.length, abs=1e-9)


def test_segments_in_pieces_agree_with_one_distance_per_segment():
    world = random_triangles(np.random.default_rng(2), 3000, 20.0, 0.05)
    field = PreparedWorld(world, R).field
    rng = np.random.default_rng(2)
    a, b = rng.uniform(0.5, 19.5, (60, 2)), rng.uniform(0.5, 19.5, (60, 2))
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    union = shapely.union_all(field.polygons)
    exact = shapely.distance(union, lines)
    walls = np.minimum(field.wall_clearance(a), field.wall_clearance(b))
    np.testing.assert_allclose(field.segment_clearance(a, b), np.minimum(exact, walls), atol=1e-12)
    clear = field.segments_clear(a, b, 0.01)
    assert (clear == (np.minimum(exact, walls) >= 0.01 - 1e-9)).all()


@pytest.mark.parametrize("seed", range(3), ids=lambda s: f"seed{s}")
def test_batched_preparation_gives_the_exhaustive_clear_legs(seed):
    """Many (circle, winding) pairs prepared in one batch (batched bound, window filter, one
    segment check) keep exactly the clear legs of the exhaustive candidate set, in the same order
    as one pair at a time."""
    world, _, _ = _field(200 + seed, 150, 6.0)
    batched, single = PreparedWorld(world, R), PreparedWorld(world, R)
    exhaustive = PreparedWorld(world, R, exhaustive=True)
    rng = np.random.default_rng(seed)
    pairs = [(int(i), int(o)) for i in rng.choice(len(batched.circles), 40, replace=False) for o in (1, -1)]
    batched.prepare_out_edges(pairs)
    for i, o in pairs:
        a, b, c = batched.out_edges(i, o), single.out_edges(i, o), exhaustive.out_edges(i, o)
        assert a.target.tolist() == b.target.tolist() and a.target_orient.tolist() == b.target_orient.tolist()
        np.testing.assert_array_equal(a.length, b.length)
        assert set(zip(a.target.tolist(), a.target_orient.tolist(), strict=True)) == set(
            zip(c.target.tolist(), c.target_orient.tolist(), strict=True)
        )


def test_batched_direction_bounds_equal_one_at_a_time():
    world, _, _ = _field(9, 150, 6.0)
    pw = PreparedWorld(world, R)
    dc = pw.circles
    rng = np.random.default_rng(9)
    idx = rng.choice(len(dc), 30, replace=False)
    orients = rng.choice([-1, 1], 30)
    reach, bounds = pw.blockers.direction_bounds(dc.centers[idx], dc.radii[idx], orients)
    for k, (i, o) in enumerate(zip(idx.tolist(), orients.tolist(), strict=True)):
        c = (float(dc.centers[i, 0]), float(dc.centers[i, 1]))
        r1, _, h1 = pw.blockers.direction_bound(c, float(dc.radii[i]), o)
        assert r1 == reach[k]
        np.testing.assert_array_equal(h1, bounds[k])


@pytest.mark.parametrize(
    ("n", "seed"),
    [(60, 7), (200, 8), pytest.param(400, 9, marks=pytest.mark.soak)],  # 400: 9 s of CPU, soak only
    ids=lambda v: str(v),
)
def test_cold_search_plans_the_exhaustive_length_on_fields_of_several_sizes(n, seed):
    """The cold search (look-ahead batches of free arcs and legs, visibility bound) against the
    exhaustive candidate set on fresh worlds of the bench's density (2.5 obstacles per m²)."""
    side = math.sqrt(n / 2.5)
    world, s, g = _field(seed, n, side)
    fast_pw = PreparedWorld(world, R)
    fast = plan_path(world, s, g, R, prepared=fast_pw)
    slow = plan_path(world, s, g, R, prepared=PreparedWorld(world, R, exhaustive=True))
    assert type(fast) is type(slow)
    if isinstance(fast, PlannedPath):
        assert fast.length == pytest.approx(slow.length, rel=1e-9, abs=1e-9)
    # Every circle's free arcs, prepared in batches, are the ones it gets alone.
    for i, arcs in list(fast_pw._free.items())[:200]:
        alone = fast_pw.field.free_arcs(fast_pw.circles.centers[i], float(fast_pw.circles.radii[i]), R)
        assert np.array_equal(arcs, alone)
