"""Property tests over random scenes: the turning-point planner is safe, G1, exact, complete.

Checked independently of the planner's own clearance code: path points sampled every 2 mm against
the raw obstacles with shapely (circles analytically) and the walls.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, event, settings
from hypothesis import strategies as st

from tests.conftest import examples
from tests.planner._check import arcs_ok, g1_defect, sampled_clearance
from turnpath_hil.planner import NoPath, PlannedPath, plan_path, plan_reference
from turnpath_hil.scenegen import random_world
from turnpath_hil.world import PolygonObstacle, World

SIZE = 3.0


@st.composite
def scenes(draw):
    """Random polygon/circle fields; half of them with a barrier whose opening is near 2R."""
    seed = draw(st.integers(0, 2**31 - 1))
    n = draw(st.integers(2, 9))
    R = draw(st.floats(0.12, 0.3))
    circles = draw(st.sampled_from([0.0, 0.3]))
    barrier = draw(st.booleans())
    rng = np.random.default_rng(seed)
    world = random_world(rng, n, size_m=SIZE, obstacle_radius_m=(0.15, 0.6), circle_fraction=circles)
    if barrier:
        # A wall across the world at mid height, with one opening of width 2R * (0.9 .. 1.1).
        width = 2 * R * float(rng.uniform(0.9, 1.1))
        x = float(rng.uniform(0.3, SIZE - 0.3 - width))
        y0, y1 = SIZE / 2 - 0.1, SIZE / 2 + 0.1
        walls = (
            PolygonObstacle(((0.0, y0), (x, y0), (x, y1), (0.0, y1))),
            PolygonObstacle(((x + width, y0), (SIZE, y0), (SIZE, y1), (x + width, y1))),
        )
        world = World(world.bounds, world.obstacles[: n // 2] + walls)
        start = (float(rng.uniform(R, SIZE - R)), float(rng.uniform(R, y0 - R)))
        goal = (float(rng.uniform(R, SIZE - R)), float(rng.uniform(y1 + R, SIZE - R)))
    else:
        # Start on the left, goal on the right, so most scenes need turning points.
        start = (float(rng.uniform(R, SIZE / 4)), float(rng.uniform(R, SIZE - R)))
        goal = (float(rng.uniform(3 * SIZE / 4, SIZE - R)), float(rng.uniform(R, SIZE - R)))
    return world, start, goal, R


def _valid_endpoint(world: World, p: tuple[float, float], R: float) -> bool:
    from turnpath_hil.scenario import world_clearance

    return world_clearance(world, *p) >= R + 1e-6


# 100 scenes in the default suite (about a quarter of the CPU), the 400 under soak.
@examples(settings(derandomize=True, deadline=None, database=None), 100, 400, scene=scenes())
def test_paths_are_safe_g1_exact_and_no_path_matches_the_reference(scene):
    world, start, goal, R = scene
    assume(_valid_endpoint(world, start, R) and _valid_endpoint(world, goal, R))
    got = plan_path(world, start, goal, R)
    ref = plan_reference(world, start, goal, R)
    assert isinstance(got, NoPath) == isinstance(ref, NoPath), (got, ref)
    event("no path" if isinstance(got, NoPath) else f"{min(len(got.turning_points), 4)}+ turning points")
    if isinstance(got, NoPath):
        assert got.reason in {"goal_enclosed", "gap_too_narrow"}
        return
    assert isinstance(got, PlannedPath) and isinstance(ref, PlannedPath)
    # Starts and ends where asked.
    assert got.point_at(0.0) == start and math.dist(got.point_at(got.length), goal) < 1e-9
    assert math.dist(got.segments[0].start_point, start) < 1e-9
    assert math.dist(got.segments[-1].end_point, goal) < 1e-9
    # G1 within 1e-6, arcs on danger circles (curvature <= 1/R).
    pos, head = g1_defect(got)
    assert pos < 1e-6 and head < 1e-6
    assert arcs_ok(got)
    # Clearance, checked independently by dense sampling against the raw obstacles and walls.
    assert sampled_clearance(world, got) >= R - 1e-6
    assert got.min_clearance >= R - 1e-6
    # Exact: no longer than 1.001 x the reference (and, being feasible, not shorter than it).
    assert got.length <= 1.001 * ref.length
    assert got.length >= ref.length - 1e-6
    assert abs(sum(s.length for s in got.segments) - got.length) < 1e-9


def test_scene_generator_is_deterministic_per_seed():
    a = random_world(np.random.default_rng(42), 20)
    b = random_world(np.random.default_rng(42), 20)
    c = random_world(np.random.default_rng(43), 20)
    assert a == b and a != c
