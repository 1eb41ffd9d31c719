"""Clearance of points and segments from the raw obstacles and the walls, vectorised.

Polygons go through a shapely ``STRtree`` (exact GEOS distances); circle obstacles are handled
analytically; the walls are the bounds of the world (a convex box, so a segment is inside the box
shrunk by R exactly when both of its ends are).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from turnpath_hil.world import Bounds

__all__ = ["ClearanceField", "point_segment_distance"]


def point_segment_distance(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Distance from points ``p`` to segments ``a``-``b`` (broadcasting over leading axes).

    >>> float(point_segment_distance([0.0, 1.0], [-1.0, 0.0], [1.0, 0.0]))
    1.0
    >>> float(point_segment_distance([3.0, 0.0], [-1.0, 0.0], [1.0, 0.0]))
    2.0
    """
    p = np.asarray(p, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ab = b - a
    ap = p - a
    den = np.sum(ab * ab, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(den > 0, np.sum(ap * ab, axis=-1) / np.where(den > 0, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    foot = a + t[..., None] * ab
    d = p - foot
    dist: NDArray[np.float64] = np.hypot(d[..., 0], d[..., 1])
    return dist


class ClearanceField:
    """Distances to raw obstacles (polygons, circles) and walls for one world.

    >>> from shapely.geometry import box
    >>> f = ClearanceField(Bounds(0, 0, 4, 4), (box(1, 1, 2, 2),), np.zeros((0, 2)), np.zeros(0))
    >>> f.segments_clear(np.array([[0.5, 3.0]]), np.array([[3.5, 3.0]]), 0.5).tolist()
    [True]
    >>> [round(v, 6) for v in f.point_clearance(np.array([[3.0, 1.5]])).tolist()]
    [1.0]
    """

    def __init__(
        self,
        bounds: Bounds,
        polygons: tuple[Polygon, ...] | NDArray[np.object_],
        circle_centers: NDArray[np.float64],
        circle_radii: NDArray[np.float64],
    ) -> None:
        self.bounds = bounds
        self.polygons = np.asarray(polygons, dtype=object).reshape(-1)
        self.tree = shapely.STRtree(self.polygons) if len(self.polygons) else None
        self.circle_centers = np.asarray(circle_centers, dtype=float).reshape(-1, 2)
        self.circle_radii = np.asarray(circle_radii, dtype=float).reshape(-1)
        # Every ring edge at once (O(V) vectorised): consecutive points of one closed ring.
        if len(self.polygons):
            rings, ring_owner = shapely.get_rings(self.polygons, return_index=True)
            coords, ring = shapely.get_coordinates(rings, return_index=True)
            same = ring[1:] == ring[:-1]
            self.edge_a = coords[:-1][same]
            self.edge_b = coords[1:][same]
            edge_owner = ring_owner[ring[:-1][same]]
        else:
            self.edge_a = self.edge_b = np.zeros((0, 2))
            edge_owner = np.zeros(0, dtype=np.int64)
        #: Edges of polygon k: ``edge_a[edge_lo[k]:edge_lo[k + 1]]``.
        self.edge_lo = np.searchsorted(edge_owner, np.arange(len(self.polygons) + 1))
        self._circle_tree = (
            shapely.STRtree(shapely.points(self.circle_centers)) if len(self.circle_radii) else None
        )
        self._r_max = float(self.circle_radii.max()) if len(self.circle_radii) else 0.0
        # Piece length for tree queries of long segments: a few mean obstacle spacings.
        area = max(bounds.width * bounds.height, 1e-12)
        self._piece = max(4.0 * math.sqrt(area / max(len(self.polygons), 1)), 1e-3)

    def _near_circles(self, geom: shapely.Geometry | NDArray[np.object_], reach: float) -> NDArray[np.int64]:
        """Circle obstacles whose rim may come within ``reach`` of ``geom`` (STRtree on centres).

        For an array of geometries: the (geometry, circle) index pairs, shape (2, k)."""
        if self._circle_tree is None:
            return np.zeros((2, 0), dtype=np.int64) if isinstance(geom, np.ndarray) else np.zeros(0, np.int64)
        tree = self._circle_tree
        near: NDArray[np.int64] = tree.query(geom, predicate="dwithin", distance=reach + self._r_max)
        return near

    # -- walls ---------------------------------------------------------------------------------
    def wall_clearance(self, pts: NDArray[np.float64]) -> NDArray[np.float64]:
        """Distance of points to the nearest wall (negative outside the bounds)."""
        b = self.bounds
        walls: NDArray[np.float64] = np.minimum.reduce(
            [pts[:, 0] - b.xmin, b.xmax - pts[:, 0], pts[:, 1] - b.ymin, b.ymax - pts[:, 1]]
        )
        return walls

    # -- points --------------------------------------------------------------------------------
    def point_clearance(self, pts: ArrayLike) -> NDArray[np.float64]:
        """Distance of each point to the nearest obstacle or wall [m] (0 inside an obstacle)."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        best = self.wall_clearance(pts)
        if self.tree is not None and len(pts):
            geoms = shapely.points(pts)
            idx, dist = self.tree.query_nearest(geoms, return_distance=True, all_matches=False)
            d = np.full(len(pts), np.inf)
            d[idx[0]] = dist
            best = np.minimum(best, d)
        if len(self.circle_radii) and len(pts):
            diff = pts[:, None, :] - self.circle_centers[None, :, :]
            dc = np.hypot(diff[..., 0], diff[..., 1]) - self.circle_radii[None, :]
            best = np.minimum(best, np.maximum(dc.min(axis=1), 0.0))
        return best

    # -- segments ------------------------------------------------------------------------------
    def segment_clearance(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Exact distance of each segment ``a[i]``-``b[i]`` to the nearest obstacle or wall [m]."""
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        best = np.minimum(self.wall_clearance(a), self.wall_clearance(b))
        if self.tree is not None and len(a):
            # In pieces (see segments_clear): the nearest-neighbour search of a long line is slow.
            pa, pb, owner = _pieces(a, b, self._piece)
            lines = shapely.linestrings(np.stack([pa, pb], axis=1))
            idx, dist = self.tree.query_nearest(lines, return_distance=True, all_matches=False)
            d = np.full(len(a), np.inf)
            np.minimum.at(d, owner[idx[0]], dist)
            best = np.minimum(best, d)
        if len(self.circle_radii) and len(a):
            dc = point_segment_distance(self.circle_centers[None, :, :], a[:, None, :], b[:, None, :])
            best = np.minimum(best, np.maximum((dc - self.circle_radii[None, :]).min(axis=1), 0.0))
        return best

    def segments_clear(self, a: ArrayLike, b: ArrayLike, R: float, tol: float = 1e-9) -> NDArray[np.bool_]:
        """True where segment ``a[i]``-``b[i]`` keeps at least ``R - tol`` from obstacles and walls."""
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        limit = R - tol
        ok = (self.wall_clearance(a) >= limit) & (self.wall_clearance(b) >= limit)
        if self.tree is not None and ok.any():
            cand = np.flatnonzero(ok)
            # Long segments go to the tree in pieces of at most PIECE_R * R: the tree prunes by
            # bounding boxes, and a long diagonal's box would hold most of a big world.
            pa, pb, owner = _pieces(a[cand], b[cand], max(PIECE_R * R, 1e-3))
            lines = shapely.linestrings(np.stack([pa, pb], axis=1))
            hits = self.tree.query(lines, predicate="dwithin", distance=limit * (1 - 1e-12))
            # dwithin is "distance <= d"; scale down so that exactly-tangent lines stay free.
            ok[cand[np.unique(owner[hits[0]])]] = False
        if len(self.circle_radii) and ok.any():
            cand = np.flatnonzero(ok)
            lines = shapely.linestrings(np.stack([a[cand], b[cand]], axis=1))
            seg, circ = self._near_circles(lines, limit)
            if len(seg):
                k = cand[seg]
                dc = point_segment_distance(self.circle_centers[circ], a[k], b[k]) - self.circle_radii[circ]
                ok[k[dc < limit]] = False
        return ok

    def _near_edges(
        self, c: NDArray[np.float64], reach: float
    ) -> tuple[list[int], NDArray[np.float64], NDArray[np.float64]]:
        """Polygons within ``reach`` of ``c`` (STRtree) and their edges."""
        if self.tree is None:
            return [], np.zeros((0, 2)), np.zeros((0, 2))
        polys = self.tree.query(shapely.points(c), predicate="dwithin", distance=reach).tolist()
        if not polys:
            return [], np.zeros((0, 2)), np.zeros((0, 2))
        lo, hi = self.edge_lo[polys], self.edge_lo[np.asarray(polys) + 1]
        idx = np.concatenate([np.arange(x, y) for x, y in zip(lo.tolist(), hi.tolist(), strict=True)])
        return polys, self.edge_a[idx], self.edge_b[idx]

    def _local_clearance(
        self,
        pts: NDArray[np.float64],
        polys: list[int],
        a: NDArray[np.float64],
        b: NDArray[np.float64],
        circles: NDArray[np.int64],
    ) -> NDArray[np.float64]:
        """Clearance of points on a circle, looking only at the nearby polygons (edges ``a``-``b``),
        the nearby circle obstacles and the walls: enough to decide "< R" (see :meth:`free_arcs`)."""
        best = self.wall_clearance(pts)
        if len(a):
            d = point_segment_distance(pts[:, None, :], a[None, :, :], b[None, :, :])
            best = np.minimum(best, d.min(axis=1))
            inside = shapely.contains_xy(self.polygons[polys][:, None], pts[None, :, 0], pts[None, :, 1])
            best = np.where(inside.any(axis=0), 0.0, best)
        if len(circles):
            diff = pts[:, None, :] - self.circle_centers[None, circles, :]
            dc = np.hypot(diff[..., 0], diff[..., 1]) - self.circle_radii[None, circles]
            best = np.minimum(best, np.maximum(dc.min(axis=1), 0.0))
        return best

    def segment_clear(
        self, a: tuple[float, float], b: tuple[float, float], R: float, tol: float = 1e-9
    ) -> bool:
        """Scalar fast path of :meth:`segments_clear` for one segment."""
        limit = R - tol
        bd = self.bounds
        for x, y in (a, b):
            if min(x - bd.xmin, bd.xmax - x, y - bd.ymin, bd.ymax - y) < limit:
                return False
        line = shapely.LineString([a, b]) if a != b else shapely.Point(a)
        if self._circle_tree is not None:
            for k in self._near_circles(line, limit).tolist():
                (cx, cy), r = self.circle_centers[k].tolist(), float(self.circle_radii[k])
                if _scalar_point_segment((cx, cy), a, b) - r < limit:
                    return False
        near_polygon = self.tree is not None and len(
            self.tree.query(line, predicate="dwithin", distance=limit * (1 - 1e-12))
        )
        return not near_polygon

    # -- arcs ----------------------------------------------------------------------------------
    def free_arcs(self, center: ArrayLike, rho: float, R: float, tol: float = 1e-9) -> NDArray[np.float64]:
        """Counter-clockwise angle intervals ``[lo, hi]`` of the circle (center, rho) with clearance >= R.

        Exact up to rounding: the clearance of a point on the circle can only change sign where the
        circle crosses the boundary of an inflated feature (an offset edge line, a disc of radius R
        around an edge end, a disc of radius r + R around a circle obstacle, a wall moved in by R),
        so every such crossing is a breakpoint and one midpoint test per piece decides it.
        Returns an array ``(k, 2)`` with ``0 <= lo < 2π`` and ``hi > lo``; ``[[0, 2π]]`` if all free.

        >>> f = ClearanceField(Bounds(-5, -5, 5, 5), (), np.array([[1.0, 0.0]]), np.array([0.5]))
        >>> np.round(f.free_arcs((0.0, 0.0), 1.0, 0.5), 4).tolist()
        [[1.0472, 5.236]]
        """
        c = np.asarray(center, dtype=float)
        reach = rho + R + tol
        bd = self.bounds
        # Lines (base, unit direction): the walls moved in by R, then per nearby edge its two
        # offset lines and the end lines of its rectangle (where a corner's own circle leaves the
        # boundary of the inflated edge: the offset line only touches it there).
        bases = [np.array([[bd.xmin + R, 0], [bd.xmax - R, 0], [0, bd.ymin + R], [0, bd.ymax - R]], float)]
        dirs = [np.array([[0, 1], [0, 1], [1, 0], [1, 0]], float)]
        # Circles (centre, radius): edge ends with R, nearby circle obstacles with r + R (a farther
        # one cannot come within R of the circle).
        circles = self._near_circles(shapely.points(c), reach)
        centres = [self.circle_centers[circles]]
        radii = [self.circle_radii[circles] + R]
        polys, a, b = self._near_edges(c, reach)
        if len(a):
            near = point_segment_distance(c[None, :], a, b) < reach
            a, b = a[near], b[near]
            e = b - a
            u = e / np.hypot(e[:, 0], e[:, 1])[:, None]
            n = np.stack([-u[:, 1], u[:, 0]], axis=1)
            bases += [a + R * n, a - R * n, a, b]
            dirs += [u, u, n, n]
            centres += [a, b]
            radii += [np.full(2 * len(a), R)]
        angles = np.concatenate(
            [
                _circle_line_angles(c, rho, np.concatenate(bases), np.concatenate(dirs)),
                _circle_circle_angles(c, rho, np.concatenate(centres), np.concatenate(radii)),
            ]
        )
        brk = np.unique(np.mod(angles, 2 * np.pi))
        if len(brk) == 0:
            probe = c[None, :] + rho * np.array([[1.0, 0.0]])
            free = self._local_clearance(probe, polys, a, b, circles)[0] >= R - tol
            return np.array([[0.0, 2 * np.pi]]) if free else np.zeros((0, 2))
        lo = brk
        hi = np.append(brk[1:], brk[0] + 2 * np.pi)
        mid = 0.5 * (lo + hi)
        pts = c[None, :] + rho * np.stack([np.cos(mid), np.sin(mid)], axis=1)
        free = self._local_clearance(pts, polys, a, b, circles) >= R - tol
        if free.all():
            return np.array([[0.0, 2 * np.pi]])
        # Merge runs of free pieces, cyclically, starting after a blocked piece.
        k0 = int(np.flatnonzero(~free)[0])
        order = [(k0 + 1 + k) % len(lo) for k in range(len(lo))]
        out: list[list[float]] = []
        offset = 0.0
        prev = None
        for k in order:
            if prev is not None and k < prev:
                offset = 2 * np.pi
            prev = k
            if not free[k]:
                continue
            s, e = lo[k] + offset, hi[k] + offset
            if out and abs(out[-1][1] - s) < 1e-15 + 1e-12 * abs(s):
                out[-1][1] = e
            else:
                out.append([s, e])
        res = np.asarray(out, dtype=float).reshape(-1, 2)
        shift = np.floor(res[:, 0] / (2 * np.pi)) * 2 * np.pi
        return res - shift[:, None]


#: Longest piece [in units of R] a segment is cut into for the STRtree query.
PIECE_R = 8.0


def _pieces(
    a: NDArray[np.float64], b: NDArray[np.float64], piece: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Segments a[k]-b[k] cut into equal pieces no longer than ``piece``; owner index per piece.

    >>> pa, pb, owner = _pieces(np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]]), 1.0)
    >>> pa[:, 0].tolist(), pb[:, 0].tolist(), owner.tolist()
    ([0.0, 1.0, 2.0], [1.0, 2.0, 3.0], [0, 0, 0])
    """
    length = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    count = np.maximum(np.ceil(length / piece), 1).astype(np.int64)
    if count.max(initial=1) == 1:
        return a, b, np.arange(len(a))
    owner = np.repeat(np.arange(len(a)), count)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    n = count[owner]
    d = b[owner] - a[owner]
    pa = a[owner] + d * (k / n)[:, None]
    pb = np.where((k + 1 == n)[:, None], b[owner], a[owner] + d * ((k + 1) / n)[:, None])
    return pa, pb, owner


def _scalar_point_segment(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    den = ax * ax + ay * ay
    t = 0.0 if den == 0 else min(1.0, max(0.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / den))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)


def _circle_line_angles(
    c: NDArray[np.float64], rho: float, base: NDArray[np.float64], u: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Angles (around c) where the circle (c, rho) meets the lines base + t*u (u unit)."""
    w = base - c[None, :]
    wu = np.sum(w * u, axis=1)
    disc = wu * wu - (np.sum(w * w, axis=1) - rho * rho)
    ok = disc >= -1e-12 * rho * rho  # keep tangencies lost to rounding
    root = np.sqrt(np.where(ok, np.maximum(disc, 0.0), 0.0))
    out = []
    for t in (-wu + root, -wu - root):
        p = w + t[:, None] * u
        out.append(np.arctan2(p[ok, 1], p[ok, 0]))
    return np.concatenate(out)


def _circle_circle_angles(
    c: NDArray[np.float64], rho: float, q: NDArray[np.float64], r: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Angles (around c) where the circle (c, rho) meets the circles (q, r)."""
    dv = q - c[None, :]
    d = np.hypot(dv[:, 0], dv[:, 1])
    ok = (d > 0) & (d <= rho + r) & (d >= np.abs(rho - r))
    if not ok.any():
        return np.zeros(0)
    phi = np.arctan2(dv[ok, 1], dv[ok, 0])
    cosv = np.clip((rho * rho + d[ok] ** 2 - r[ok] ** 2) / (2 * rho * d[ok]), -1.0, 1.0)
    half = np.arccos(cosv)
    return np.concatenate([phi + half, phi - half])
