"""Obstacles as shapely geometry: merging (§4.3), convex corners, danger circles, inflated C-space.

The paper describes each obstacle as a chain of segments (§4.1) and removes the points where two
obstacles touch or intersect (§4.3, Algorithm 3). Here that is a polygon union: touching and
overlapping polygons become one polygon (possibly with holes) whose corners are those of the union,
so the shared points drop out. Only *convex* corners (interior angle < 180°) carry a danger circle:
a shortest path never bends at a reflex corner.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon, box

from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

__all__ = [
    "DangerCircles",
    "ObstacleClusters",
    "circle_discs",
    "cspace_obstacles",
    "danger_circles",
    "dangerous_gaps",
    "merge_polygons",
    "raw_free_space",
    "raw_obstacle_geometry",
    "raw_polygons",
]

#: Polygon resolution used when a circle obstacle must become a shapely polygon (drawing and the
#: topological classification of "no path"); the planner itself treats circles exactly.
CIRCLE_QUAD_SEGS = 32


def merge_polygons(world: World) -> tuple[Polygon, ...]:
    """§4.3 / Algorithm 3: union of the polygon obstacles; touching or overlapping ones become one.

    >>> from turnpath_hil.world import Bounds
    >>> a = PolygonObstacle(((0, 0), (1, 0), (1, 1), (0, 1)))
    >>> b = PolygonObstacle(((1, 0), (2, 0), (2, 1), (1, 1)))
    >>> [round(p.area, 6) for p in merge_polygons(World(Bounds(-5, -5, 5, 5), (a, b)))]
    [2.0]
    """
    shapes = [o.points for o in world.obstacles if isinstance(o, PolygonObstacle)]
    if not shapes:
        return ()
    # Vectorised construction: one flat coordinate array with a ring index per point.
    coords = np.concatenate([np.asarray(pts, dtype=float) for pts in shapes])
    index = np.repeat(np.arange(len(shapes)), [len(pts) for pts in shapes])
    polys = shapely.polygons(shapely.linearrings(coords, indices=index))
    bad = ~shapely.is_valid(polys)
    if bad.any():
        polys[bad] = shapely.make_valid(polys[bad])
    union = shapely.union_all(polys)
    parts = np.asarray(shapely.get_parts(union))
    parts = parts[(shapely.get_type_id(parts) == 3) & (shapely.area(parts) > 0)]
    return tuple(shapely.orient_polygons(parts, exterior_cw=False).tolist())


def raw_polygons(world: World) -> NDArray[np.object_]:
    """The polygon obstacles as valid shapely polygons, material on the left of every ring.

    No union (unlike :func:`merge_polygons`): built in O(V) vectorised calls, it is what the planner
    uses. Distances to the raw polygons equal distances to their union, and every convex corner of
    the union is a convex corner of a raw polygon (docs/planner.md, "Why the answer stays exact at
    scale"), so nothing is lost. A self-intersecting polygon is split into valid parts by
    ``make_valid``.

    >>> from turnpath_hil.world import Bounds
    >>> a = PolygonObstacle(((0, 0), (1, 0), (1, 1), (0, 1)))
    >>> b = PolygonObstacle(((0.5, 0), (2, 0), (2, 1), (0.5, 1)))
    >>> [round(p.area, 6) for p in raw_polygons(World(Bounds(-5, -5, 5, 5), (a, b)))]
    [1.0, 1.5]
    """
    shapes = [o.points for o in world.obstacles if isinstance(o, PolygonObstacle)]
    if not shapes:
        return np.empty(0, dtype=object)
    counts = np.fromiter(map(len, shapes), dtype=np.int64, count=len(shapes))
    flat = itertools.chain.from_iterable(itertools.chain.from_iterable(shapes))
    coords = np.fromiter(flat, dtype=float, count=2 * int(counts.sum())).reshape(-1, 2)
    index = np.repeat(np.arange(len(shapes)), counts)
    polys = shapely.polygons(shapely.linearrings(coords, indices=index))
    bad = ~shapely.is_valid(polys)
    if bad.any():
        polys[bad] = shapely.make_valid(polys[bad])
        # make_valid may return multi-parts or collections (with stray lines): flatten fully.
        while (multi := np.isin(shapely.get_type_id(polys), (4, 6, 7))).any():
            polys = np.concatenate([polys[~multi], shapely.get_parts(polys[multi])])
        polys = polys[(shapely.get_type_id(polys) == 3) & (shapely.area(polys) > 0)]
    oriented: NDArray[np.object_] = shapely.orient_polygons(polys, exterior_cw=False)
    return oriented


@dataclass(frozen=True)
class DangerCircles:
    """Danger circles of §4.2: radius R around every convex corner, radius r + R around circles.

    ``cone_start``/``cone_sweep`` give, for a corner circle, the counter-clockwise range of angles on
    the circle that lie on the boundary of the inflated obstacle (between the outward normals of the
    two edges meeting there); a tangent touching the circle outside it runs into the obstacle.
    Circle obstacles have the full range (``cone_sweep = 2π``).
    """

    centers: NDArray[np.float64]  # (n, 2) [m]
    radii: NDArray[np.float64]  # (n,) [m]
    cone_start: NDArray[np.float64]  # (n,) [rad]
    cone_sweep: NDArray[np.float64]  # (n,) [rad]
    is_corner: NDArray[np.bool_]  # (n,) True for a polygon corner, False for a circle obstacle

    def __len__(self) -> int:
        return int(self.radii.shape[0])


def _convex_corners(polygons: tuple[Polygon, ...] | NDArray[np.object_], eps: float) -> NDArray[np.float64]:
    """Convex corners of oriented polygons (material on the left of every ring), all rings at once.

    Rows ``(x, y, cone_start, cone_sweep)``: the cone is the counter-clockwise range between the
    outward normals of the two edges that meet at the corner.
    """
    rings = shapely.get_rings(np.asarray(polygons, dtype=object).reshape(-1))
    coords, ring = shapely.get_coordinates(rings, return_index=True)
    # Drop each ring's closing point.
    last = np.append(ring[1:] != ring[:-1], True)
    pts, ring = coords[~last], ring[~last]
    if len(pts) == 0:
        return np.zeros((0, 4))
    first = np.flatnonzero(np.insert(ring[1:] != ring[:-1], 0, True))
    counts = np.diff(np.append(first, len(pts)))
    start_of = np.repeat(first, counts)
    end_of = start_of + np.repeat(counts, counts) - 1
    k = np.arange(len(pts))
    prev = np.where(k == start_of, end_of, k - 1)
    nxt = np.where(k == end_of, start_of, k + 1)
    e_in = pts - pts[prev]
    e_out = pts[nxt] - pts
    cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
    norm = np.hypot(e_in[:, 0], e_in[:, 1]) * np.hypot(e_out[:, 0], e_out[:, 1])
    convex = (norm > 0) & (cross > eps * norm)  # reflex or straight corners are never turning points
    # Outward normals (material on the left, so outward is the right-hand normal).
    a_in = np.mod(np.arctan2(-e_in[:, 0], e_in[:, 1]), 2 * math.pi)
    a_out = np.arctan2(-e_out[:, 0], e_out[:, 1])
    sweep = np.mod(a_out - a_in, 2 * math.pi)
    corners: NDArray[np.float64] = np.column_stack([pts[:, 0], pts[:, 1], a_in, sweep])[convex]
    return corners


def danger_circles(
    merged: tuple[Polygon, ...] | NDArray[np.object_], circles: tuple[CircleObstacle, ...], R: float
) -> DangerCircles:
    """Danger circles of the (merged or raw, oriented) polygons' convex corners and of the circles.

    Holes count too: oriented polygons have clockwise holes, so the material is on their left.

    >>> sq = shapely.orient_polygons(box(0, 0, 1, 1))
    >>> dc = danger_circles((sq,), (), 0.2)
    >>> len(dc), round(float(dc.cone_sweep[0]), 6)
    (4, 1.570796)
    """
    c = _convex_corners(merged, 1e-12) if len(merged) else np.zeros((0, 4))
    blocks = [np.column_stack([c[:, :2], np.full(len(c), R), c[:, 2:], np.ones(len(c))])]
    if circles:
        disc = np.array([(d.center[0], d.center[1], d.radius + R) for d in circles], dtype=float)
        ones = np.ones(len(circles))
        blocks.append(np.column_stack([disc, 0.0 * ones, 2 * math.pi * ones, 0.0 * ones]))
    arr = np.concatenate(blocks)
    return DangerCircles(
        centers=arr[:, :2].copy(),
        radii=arr[:, 2].copy(),
        cone_start=arr[:, 3].copy(),
        cone_sweep=arr[:, 4].copy(),
        is_corner=arr[:, 5] > 0.5,
    )


def circle_discs(centers: ArrayLike, radii: ArrayLike) -> Any:
    """Circle obstacles as polygons of CIRCLE_QUAD_SEGS segments per quarter: one (centre,
    radius), or arrays of them (then an array of polygons)."""
    return shapely.buffer(shapely.points(centers), radii, quad_segs=CIRCLE_QUAD_SEGS)


def raw_obstacle_geometry(world: World) -> list[Polygon]:
    """Every obstacle as a shapely polygon (circles approximated) for drawing and topology."""
    out: list[Polygon] = []
    for o in world.obstacles:
        if isinstance(o, CircleObstacle):
            out.append(circle_discs(o.center, o.radius))
        else:
            p = Polygon(o.points)
            out.append(p if p.is_valid else shapely.make_valid(p))
    return out


def cspace_obstacles(world: World, R: float) -> shapely.Geometry:
    """The inflated danger zones: every obstacle dilated by R, walls moved in by R (for drawing).

    Two obstacles closer than 2R overlap once dilated: the dangerous gap between them is closed (§4.3).
    """
    b = world.bounds
    inner = box(b.xmin + R, b.ymin + R, b.xmax - R, b.ymax - R)
    walls = box(b.xmin, b.ymin, b.xmax, b.ymax).difference(inner)
    zones = [g.buffer(R, quad_segs=CIRCLE_QUAD_SEGS) for g in raw_obstacle_geometry(world)]
    return shapely.unary_union([walls, *zones])


@dataclass(frozen=True)
class ObstacleClusters:
    """Obstacles grouped by dangerous gaps: members closer than 2R behave as one obstacle (§4.2-4.3)."""

    groups: tuple[tuple[int, ...], ...]  # indices into world.obstacles
    gaps: tuple[tuple[int, int, float], ...]  # (i, j, distance [m]) for every gap narrower than 2R


def dangerous_gaps(world: World, R: float) -> ObstacleClusters:
    """Pairs of obstacles with a gap < 2R (a *dangerous* gap, closed) and the resulting clusters.

    >>> from turnpath_hil.world import Bounds
    >>> a = PolygonObstacle(((0, 0), (1, 0), (1, 1), (0, 1)))
    >>> b = PolygonObstacle(((1.3, 0), (2, 0), (2, 1), (1.3, 1)))
    >>> dangerous_gaps(World(Bounds(-5, -5, 5, 5), (a, b)), 0.2).groups
    ((0, 1),)
    """
    geoms = raw_obstacle_geometry(world)
    n = len(geoms)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    gaps = []
    if n:
        tree = shapely.STRtree(geoms)
        pairs = tree.query(geoms, predicate="dwithin", distance=2 * R)
        for i, j in zip(pairs[0].tolist(), pairs[1].tolist(), strict=True):
            if i < j:
                d = float(geoms[i].distance(geoms[j]))
                if d < 2 * R:
                    gaps.append((i, j, d))
                    parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return ObstacleClusters(tuple(tuple(g) for g in groups.values()), tuple(gaps))


def free_component_of(region: shapely.Geometry, x: float, y: float) -> int | None:
    """Index of the polygon of ``region`` (Polygon or MultiPolygon) that contains (x, y), else None."""
    parts = shapely.get_parts(region)
    hit = np.flatnonzero(shapely.covers(parts, shapely.points(x, y)))
    return int(hit[0]) if len(hit) else None


def raw_free_space(bounds: Bounds, shapes: NDArray[np.object_]) -> shapely.Geometry:
    """The box minus the obstacles ``shapes`` (polygons), with the same components around every
    free point as the box minus their union, built from a union of only some of them.

    An *island* (a Polygon without holes that intersects no other shape and lies strictly inside
    the box; multi-part shapes are always kept) is left out of the union: a closed topological
    disc inside one component of the rest does not split it (its complement in a connected open
    set stays connected), and the points in question are free, so not on it. In a random field
    most obstacles are islands, so the union (the cost at 10,000 obstacles: over a second) shrinks
    to the clusters that meet each other or the box edge.

    >>> from shapely.geometry import box as b
    >>> ring = b(1, 1, 5, 5).difference(b(2, 2, 4, 4))  # an island with a hole, kept: it encloses
    >>> free = raw_free_space(Bounds(0, 0, 8, 8), np.array([ring, b(6, 6, 7, 7)], dtype=object))
    >>> free_component_of(free, 3, 3) != free_component_of(free, 0.5, 0.5)
    True
    """
    outer = shapely.box(bounds.xmin, bounds.ymin, bounds.xmax, bounds.ymax)
    shapes = np.asarray(shapes, dtype=object).reshape(-1)
    if len(shapes) == 0:
        return outer
    a, c = shapely.STRtree(shapes).query(shapes, predicate="intersects")
    meets = np.zeros(len(shapes), dtype=bool)
    meets[a[a != c]] = True
    plain = (shapely.get_type_id(shapes) == 3) & (shapely.get_num_interior_rings(shapes) == 0)
    island = ~meets & shapely.contains_properly(outer, shapes) & plain
    return outer.difference(shapely.union_all(shapes[~island]))
