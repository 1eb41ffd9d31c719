"""Convex decomposition of simple polygons, so concave obstacles become solids without filled-in hulls.

A polygon is cut into triangles by shapely's constrained Delaunay triangulation (every triangle
lies inside the polygon, its corners are the polygon's own vertices, notches stay empty), then
the triangles are merged across their shared edges by Hertel-Mehlhorn: an interior edge is
removed when the two pieces it separates form a convex polygon. The pieces live in a half-edge
structure, so one removal is a pointer splice and its convexity test looks only at the edge's two
end points (the only corners that change), so the merge is O(n). GEOS triangulates by ear
clipping over a spatial index of the vertices, then flips to Delaunay: near-linear as measured
(29 ms for 1,000 vertices, 62 ms for 2,000; docs/benchmarks.md). Hertel-Mehlhorn leaves at most
four times the minimum number of convex pieces.

Why the result is exact. The triangles tile the polygon (no gaps, no overlaps, nothing outside),
and merging across an edge keeps a tiling: the union never changes. Every piece stays convex
because a piece is convex when each of its corners turns left, and removing an edge changes the
corners only at its two end points, which are tested before the removal.
"""

from __future__ import annotations

from collections.abc import Sequence

import shapely
from shapely.geometry import Polygon

__all__ = ["convex_pieces", "is_convex"]

_AREA_RTOL = 1e-9

Ring = tuple[tuple[float, float], ...]


def is_convex(points: Sequence[tuple[float, float]]) -> bool:
    """True when the simple polygon through ``points`` equals its convex hull.

    >>> is_convex([(0, 0), (1, 0), (1, 1), (0, 1)])
    True
    >>> is_convex([(0, 0), (2, 0), (2, 2), (1, 1), (0, 2)])
    False
    """
    poly = Polygon(points)
    return _convex(poly)


def _convex(poly: Polygon) -> bool:
    hull_area = poly.convex_hull.area
    return abs(hull_area - poly.area) <= _AREA_RTOL * max(hull_area, 1e-12)


def _ring(poly: Polygon) -> Ring:
    coords = list(shapely.normalize(poly).exterior.coords)[:-1]
    return tuple((float(x), float(y)) for x, y in coords)


def _left_turn(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> bool:
    """The corner a -> b -> c turns left or goes straight (a convex corner of a CCW ring)."""
    return (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]) >= 0.0


def _triangles(poly: Polygon) -> tuple[list[tuple[float, float]], list[tuple[int, int, int]]]:
    """Vertices and counter-clockwise triangles (vertex indices) of the constrained Delaunay triangulation."""
    index: dict[tuple[float, float], int] = {}
    vertices: list[tuple[float, float]] = []
    triangles: list[tuple[int, int, int]] = []
    for tri in shapely.constrained_delaunay_triangles(poly).geoms:
        corners = []
        for x, y in list(tri.exterior.coords)[:3]:
            key = (float(x), float(y))
            k = index.get(key)
            if k is None:
                k = index[key] = len(vertices)
                vertices.append(key)
            corners.append(k)
        a, b, c = corners
        pa, pb, pc = vertices[a], vertices[b], vertices[c]
        cross = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0])
        if cross > 0.0:
            triangles.append((a, b, c))
        elif cross < 0.0:
            triangles.append((a, c, b))
        # cross == 0: a degenerate sliver with no area, nothing to tile
    return vertices, triangles


def _hertel_mehlhorn(
    vertices: list[tuple[float, float]], triangles: list[tuple[int, int, int]]
) -> list[Ring]:
    """Merge the triangles across interior edges while the pieces stay convex; the pieces' rings.

    Half-edge ``h = 3 t + k`` runs from corner ``k`` of triangle ``t`` to corner ``k + 1``.
    """
    n = 3 * len(triangles)
    origin = [0] * n
    nxt = [0] * n
    prv = [0] * n
    for t, corners in enumerate(triangles):
        for k in range(3):
            h = 3 * t + k
            origin[h] = corners[k]
            nxt[h] = 3 * t + (k + 1) % 3
            prv[h] = 3 * t + (k + 2) % 3
    by_edge = {(origin[h], origin[nxt[h]]): h for h in range(n)}
    alive = [True] * n
    for h in range(n):
        a, b = origin[h], origin[nxt[h]]
        twin = by_edge.get((b, a))
        if twin is None or twin < h or not alive[h]:
            continue  # a boundary edge, or this interior edge was seen from its other side
        # Merged piece: ... p -> a -> (twin's successor) ... and ... q -> b -> (h's successor) ...
        if not (
            _left_turn(vertices[origin[prv[h]]], vertices[a], vertices[origin[nxt[nxt[twin]]]])
            and _left_turn(vertices[origin[prv[twin]]], vertices[b], vertices[origin[nxt[nxt[h]]]])
        ):
            continue
        h_prev, h_next, t_prev, t_next = prv[h], nxt[h], prv[twin], nxt[twin]
        nxt[h_prev], prv[t_next] = t_next, h_prev
        nxt[t_prev], prv[h_next] = h_next, t_prev
        alive[h] = alive[twin] = False
    rings: list[Ring] = []
    seen = [False] * n
    for start in range(n):
        if seen[start] or not alive[start]:
            continue
        ring = []
        h = start
        while not seen[h]:
            seen[h] = True
            ring.append(vertices[origin[h]])
            h = nxt[h]
        rings.append(tuple(ring))
    return rings


def convex_pieces(points: Sequence[tuple[float, float]]) -> list[Ring]:
    """Cut a simple polygon into convex pieces whose union is the polygon (no area outside it).

    A convex polygon comes back as one piece. The pieces touch along shared edges and never
    overlap; each is a ring of the polygon's own vertices.

    >>> pieces = convex_pieces([(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)])
    >>> len(pieces) >= 3, round(sum(Polygon(p).area for p in pieces), 9)
    (True, 7.0)
    """
    poly = Polygon(points)
    if not poly.is_valid or poly.area <= 0.0:
        raise ValueError(f"not a simple polygon with area: {list(points)!r}")
    if _convex(poly):
        return [_ring(poly)]
    vertices, triangles = _triangles(poly)
    return [_ring(Polygon(ring)) for ring in _hertel_mehlhorn(vertices, triangles)]
