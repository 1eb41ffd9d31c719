"""Obstacles as shapely geometry: merging (§4.3), convex corners, danger circles, inflated C-space.

The paper describes each obstacle as a chain of segments (§4.1) and removes the points where two
obstacles touch or intersect (§4.3, Algorithm 3). Here that is a polygon union: touching and
overlapping polygons become one polygon (possibly with holes) whose corners are those of the union,
so the shared points drop out. Only *convex* corners (interior angle < 180°) carry a danger circle:
a shortest path never bends at a reflex corner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Point, Polygon, box
from shapely.geometry.polygon import orient

from turnpath_hil.world import CircleObstacle, PolygonObstacle, World

__all__ = [
    "DangerCircles",
    "ObstacleClusters",
    "cspace_obstacles",
    "danger_circles",
    "dangerous_gaps",
    "merge_polygons",
    "raw_obstacle_geometry",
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
    polys = [Polygon(o.points) for o in world.obstacles if isinstance(o, PolygonObstacle)]
    if not polys:
        return ()
    union = shapely.unary_union([p if p.is_valid else shapely.make_valid(p) for p in polys])
    parts = list(union.geoms) if hasattr(union, "geoms") else [union]
    out = [orient(p, 1.0) for p in parts if isinstance(p, Polygon) and p.area > 0]
    return tuple(out)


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


def _ring_convex_corners(coords: NDArray[np.float64], eps: float) -> list[tuple[float, ...]]:
    """Convex corners of a ring with the material on its left: (x, y, cone_start, cone_sweep)."""
    pts = coords[:-1] if np.allclose(coords[0], coords[-1]) else coords
    n = len(pts)
    out = []
    for k in range(n):
        prev, cur, nxt = pts[k - 1], pts[k], pts[(k + 1) % n]
        e_in = cur - prev
        e_out = nxt - cur
        cross = e_in[0] * e_out[1] - e_in[1] * e_out[0]
        norm = math.hypot(*e_in) * math.hypot(*e_out)
        if norm == 0 or cross <= eps * norm:
            continue  # reflex or straight: never a turning point
        # Outward normals (material on the left, so outward is the right-hand normal).
        a_in = math.atan2(-e_in[0], e_in[1])
        a_out = math.atan2(-e_out[0], e_out[1])
        sweep = (a_out - a_in) % (2 * math.pi)
        out.append((float(cur[0]), float(cur[1]), a_in % (2 * math.pi), sweep))
    return out


def danger_circles(
    merged: tuple[Polygon, ...], circles: tuple[CircleObstacle, ...], R: float
) -> DangerCircles:
    """Danger circles of the merged polygons' convex corners and of the circle obstacles.

    >>> sq = orient(box(0, 0, 1, 1), 1.0)
    >>> dc = danger_circles((sq,), (), 0.2)
    >>> len(dc), round(float(dc.cone_sweep[0]), 6)
    (4, 1.570796)
    """
    rows: list[tuple[float, ...]] = []
    for poly in merged:
        rings = [np.asarray(poly.exterior.coords)]
        # Holes: orient() made them clockwise, so the material is on their left too.
        rings += [np.asarray(r.coords) for r in poly.interiors]
        for ring in rings:
            rows += [(x, y, R, a, s, 1.0) for x, y, a, s in _ring_convex_corners(ring, 1e-12)]
    for c in circles:
        rows.append((c.center[0], c.center[1], c.radius + R, 0.0, 2 * math.pi, 0.0))
    arr = np.asarray(rows, dtype=float).reshape(-1, 6)
    return DangerCircles(
        centers=arr[:, :2].copy(),
        radii=arr[:, 2].copy(),
        cone_start=arr[:, 3].copy(),
        cone_sweep=arr[:, 4].copy(),
        is_corner=arr[:, 5] > 0.5,
    )


def raw_obstacle_geometry(world: World) -> list[Polygon]:
    """Every obstacle as a shapely polygon (circles approximated) for drawing and topology."""
    out: list[Polygon] = []
    for o in world.obstacles:
        if isinstance(o, CircleObstacle):
            out.append(Point(o.center).buffer(o.radius, quad_segs=CIRCLE_QUAD_SEGS))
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
    parts = list(region.geoms) if isinstance(region, MultiPolygon) else [region]
    p = Point(x, y)
    for k, part in enumerate(parts):
        if part.covers(p):
            return k
    return None
