"""Convex decomposition: the pieces tile the polygon exactly (union = polygon, convex, no overlaps)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon
from shapely.strtree import STRtree

from turnpath_hil.sim.decompose import convex_pieces, is_convex

Points = list[tuple[float, float]]
Shape = Callable[[int, np.random.Generator], Points]


def star(n: int, rng: np.random.Generator) -> Points:
    """A random star-shaped polygon of ``n`` vertices around the origin (about half of them reflex)."""
    angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
    radii = rng.uniform(0.3, 1.0, n)
    return [(float(r * math.cos(a)), float(r * math.sin(a))) for r, a in zip(radii, angles, strict=True)]


def comb(n: int, rng: np.random.Generator) -> Points:
    """A comb of about ``n`` vertices: a spine at the bottom, teeth of random length and width upwards."""
    teeth = max(2, (n - 2) // 4)
    cuts = np.sort(rng.uniform(0.0, 1.0, 2 * teeth - 1))
    xs = [0.0, *cuts.tolist(), 1.0]
    heights = rng.uniform(0.2, 1.0, teeth)
    points: Points = [(1.0, 0.0)]
    # Walk right to left along the top: tooth k spans [xs[2k], xs[2k+1]], a gap up to the next tooth.
    for k in reversed(range(teeth)):
        left, right = xs[2 * k], xs[2 * k + 1]
        top = 0.1 + float(heights[k])
        points += [(right, top), (left, top)]
        if k > 0:
            points += [(left, 0.1), (xs[2 * k - 1], 0.1)]
    points.append((0.0, 0.0))
    return points


def assert_exact_tiling(points: Points) -> list[Polygon]:
    poly = Polygon(points)
    assert poly.is_valid, "bad test polygon"
    pieces = [Polygon(ring) for ring in convex_pieces(points)]
    scale = poly.area
    for piece in pieces:
        assert piece.is_valid and piece.area > 0.0
        assert is_convex(list(piece.exterior.coords)[:-1])
    # Union equals the polygon: the pieces' areas add up to it and nothing lies outside it.
    assert sum(p.area for p in pieces) == pytest.approx(scale, rel=1e-9)
    union = shapely.union_all(pieces)
    assert union.symmetric_difference(poly).area <= 1e-9 * scale
    # No overlaps (pairs found through a tree, so 1,000 vertices stay quick).
    tree = STRtree(pieces)
    for i, j in zip(*tree.query(pieces, predicate="intersects"), strict=True):
        if i < j:
            assert pieces[i].intersection(pieces[j]).area <= 1e-12 * scale
    # Every corner is one of the polygon's own vertices.
    own = {(float(x), float(y)) for x, y in points}
    assert all(corner in own for piece in pieces for corner in list(piece.exterior.coords)[:-1])
    return pieces


@pytest.mark.parametrize("n", [10, 30, 100, 300, 1000])
@pytest.mark.parametrize("shape", [star, comb], ids=["star", "comb"])
def test_random_polygons_are_tiled_exactly(shape: Shape, n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(3 if n <= 100 else 1):
        assert_exact_tiling(shape(n, rng))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 120), shape=st.sampled_from([star, comb]))
def test_property_exact_tiling(seed: int, n: int, shape: Shape) -> None:
    points = shape(n, np.random.default_rng(seed))
    if not Polygon(points).is_valid:  # a star with two vertices at one angle
        return
    assert_exact_tiling(points)


def test_convex_polygon_is_one_piece_and_clockwise_input_is_fine() -> None:
    square = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    assert len(convex_pieces(square)) == 1
    notch = [(0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (2.0, 3.0), (2.0, 1.0), (1.0, 1.0), (1.0, 3.0), (0.0, 3.0)]
    for ring in (notch, notch[::-1]):
        pieces = assert_exact_tiling(ring)
        assert 3 <= len(pieces) <= 4  # Hertel-Mehlhorn: at most 4x the minimum (3 here)


def test_collinear_vertices_and_many_pieces_merge() -> None:
    # An L with extra vertices on its straight edges: still few pieces, each convex.
    ell = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 1.0), (1.0, 2.0), (0.0, 2.0), (0.0, 1.0)]
    pieces = assert_exact_tiling(ell)
    assert len(pieces) == 2


def test_not_a_simple_polygon_is_refused() -> None:
    with pytest.raises(ValueError, match="not a simple polygon"):
        convex_pieces([(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)])  # a bow tie


def test_time_grows_near_linearly() -> None:
    # Ratio within one run, not a wall-clock limit: 8x the vertices may cost at most 30x the time
    # (n log n predicts about 10x; a cubic greedy all-pairs merge takes 500x).
    rng = np.random.default_rng(7)
    small, large = star(250, rng), star(2000, rng)

    def best(points: Points) -> float:
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            convex_pieces(points)
            times.append(time.perf_counter() - t0)
        return min(times)

    assert best(large) < 30.0 * best(small)
