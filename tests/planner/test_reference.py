"""The exact reference (tangent visibility graph + Dijkstra) on scenes with known answers."""

from __future__ import annotations

import math

import pytest

from tests.planner._check import g1_defect, sampled_clearance
from turnpath_hil.planner import NoPath, PlannedPath, plan_reference
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World


def rect(x0: float, y0: float, x1: float, y1: float) -> PolygonObstacle:
    return PolygonObstacle(((x0, y0), (x1, y0), (x1, y1), (x0, y1)))


def test_reference_straight_line_and_circle_detour():
    world = World(Bounds(0, 0, 4, 4), (CircleObstacle((2.0, 2.0), 0.5),))
    assert plan_reference(world, (0.5, 0.5), (3.5, 0.5), 0.25).length == pytest.approx(3.0)
    p = plan_reference(world, (0.5, 2.0), (3.5, 2.0), 0.25)
    d, r = 1.5, 0.75
    assert p.length == pytest.approx(2 * math.sqrt(d * d - r * r) + r * (math.pi - 2 * math.acos(r / d)))
    assert max(g1_defect(p)) < 1e-9


def test_reference_goes_through_a_wide_gap_and_not_a_narrow_one():
    R = 0.2
    for width, through in ((2 * R + 0.01, True), (2 * R - 0.01, False)):
        barrier = (rect(0, 1.9, 2 - width / 2, 2.1), rect(2 + width / 2, 1.9, 4, 2.1))
        world = World(Bounds(0, 0, 4, 4), barrier)
        res = plan_reference(world, (2.0, 0.8), (2.0, 3.2), R)
        if through:
            assert isinstance(res, PlannedPath) and res.length == pytest.approx(2.4)
            assert sampled_clearance(world, res) >= R - 1e-6
        else:
            assert isinstance(res, NoPath)


def test_reference_handles_concave_and_overlapping_obstacles():
    ell = PolygonObstacle(((1, 1), (3, 1), (3, 1.4), (1.4, 1.4), (1.4, 3), (1, 3)))
    world = World(Bounds(0, 0, 4, 4), (ell, rect(2.5, 2.5, 3.5, 3.0), CircleObstacle((3.0, 3.0), 0.3)))
    p = plan_reference(world, (2.0, 2.0), (0.4, 0.4), 0.2)
    assert isinstance(p, PlannedPath)
    assert sampled_clearance(world, p) >= 0.2 - 1e-6
    assert p.start == (2.0, 2.0) and p.goal == (0.4, 0.4)
