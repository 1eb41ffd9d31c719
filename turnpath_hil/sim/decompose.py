"""Convex decomposition of simple polygons, so concave obstacles become solids without filled-in hulls.

Pure shapely: a polygon is cut into triangles by a constrained Delaunay triangulation (every
triangle lies inside the polygon, notches stay empty), then neighbouring pieces are merged
greedily while their union stays convex (Hertel-Mehlhorn), which keeps the body count small.
"""

from __future__ import annotations

from collections.abc import Sequence

import shapely
from shapely.geometry import Polygon

__all__ = ["convex_pieces", "is_convex"]

_AREA_RTOL = 1e-9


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


def _ring(poly: Polygon) -> tuple[tuple[float, float], ...]:
    coords = list(shapely.normalize(poly).exterior.coords)[:-1]
    return tuple((float(x), float(y)) for x, y in coords)


def convex_pieces(points: Sequence[tuple[float, float]]) -> list[tuple[tuple[float, float], ...]]:
    """Cut a simple polygon into convex pieces whose union is the polygon (no area outside it).

    A convex polygon comes back as one piece. The pieces touch along shared edges.

    >>> pieces = convex_pieces([(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)])
    >>> len(pieces) >= 3, round(sum(Polygon(p).area for p in pieces), 9)
    (True, 7.0)
    """
    poly = Polygon(points)
    if not poly.is_valid or poly.area <= 0.0:
        raise ValueError(f"not a simple polygon with area: {list(points)!r}")
    if _convex(poly):
        return [_ring(poly)]
    triangles = [t for t in shapely.constrained_delaunay_triangles(poly).geoms if t.area > 0.0]
    pieces: list[Polygon] = list(triangles)
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                shared = pieces[i].intersection(pieces[j])
                if shared.length <= 0.0:  # touch in a point or not at all: no shared edge
                    continue
                union = shapely.union(pieces[i], pieces[j]).simplify(0.0)
                if union.geom_type == "Polygon" and _convex(union):
                    pieces[i] = union
                    del pieces[j]
                    merged = True
                    break
            if merged:
                break
    return [_ring(p) for p in pieces]
