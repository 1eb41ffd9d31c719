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

__all__ = ["ClearanceField", "point_segment_distance", "ragged_ranges"]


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
            # (Repeated indices are fine for this assignment; np.unique would also import numpy.ma,
            # 30 ms on a process's first query, through np.ma.is_masked.)
            ok[cand[owner[hits[0]]]] = False
        if len(self.circle_radii) and ok.any():
            cand = np.flatnonzero(ok)
            lines = shapely.linestrings(np.stack([a[cand], b[cand]], axis=1))
            seg, circ = self._near_circles(lines, limit)
            if len(seg):
                k = cand[seg]
                dc = point_segment_distance(self.circle_centers[circ], a[k], b[k]) - self.circle_radii[circ]
                ok[k[dc < limit]] = False
        return ok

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
        return self.free_arcs_many(np.asarray(center, dtype=float)[None, :], [rho], R, tol)[0]

    def free_arcs_many(
        self, centers: ArrayLike, rhos: ArrayLike, R: float, tol: float = 1e-9
    ) -> list[NDArray[np.float64]]:
        """:meth:`free_arcs` of several circles at once: one list entry per circle.

        The same breakpoints, probes and tests as circle by circle (elementwise the same arithmetic,
        so the same arcs), with two tree queries and one set of numpy calls for all circles instead
        of per circle: the per-call overhead, most of a single circle's cost, is paid once.
        """
        centers = np.asarray(centers, dtype=float).reshape(-1, 2)
        rhos = np.asarray(rhos, dtype=float).reshape(-1)
        count = len(rhos)
        if count == 0:
            return []
        reach = rhos + R + tol
        pts = shapely.points(centers)
        bd = self.bounds
        # Nearby circle obstacles and polygons within reach, per circle (STRtree, dwithin).
        if self._circle_tree is not None:
            cg, cj = self._circle_tree.query(pts, predicate="dwithin", distance=reach + self._r_max)
        else:
            cg = cj = np.zeros(0, dtype=np.int64)
        if self.tree is not None:
            pg, pj = self.tree.query(pts, predicate="dwithin", distance=reach)
        else:
            pg = pj = np.zeros(0, dtype=np.int64)
        # The edges of those polygons, then only those within reach of the circle's centre.
        ecount = self.edge_lo[pj + 1] - self.edge_lo[pj]
        eg = np.repeat(pg, ecount)
        eidx = ragged_ranges(self.edge_lo[pj], ecount)
        a, b = self.edge_a[eidx], self.edge_b[eidx]
        near = point_segment_distance(centers[eg], a, b) < reach[eg]
        eg, a, b = eg[near], a[near], b[near]
        order = np.argsort(eg, kind="stable")
        eg, a, b = eg[order], a[order], b[order]
        # Lines: 4 shrunk walls per circle, then per edge its offset lines and end lines.
        e = b - a
        u = e / np.hypot(e[:, 0], e[:, 1])[:, None]
        n = np.stack([-u[:, 1], u[:, 0]], axis=1)
        wall_base = np.array([[bd.xmin + R, 0], [bd.xmax - R, 0], [0, bd.ymin + R], [0, bd.ymax - R]], float)
        wall_dir = np.array([[0, 1], [0, 1], [1, 0], [1, 0]], float)
        everyone = np.arange(count)
        line_g = np.concatenate([np.repeat(everyone, 4), eg, eg, eg, eg])
        base = np.concatenate([np.tile(wall_base, (count, 1)), a + R * n, a - R * n, a, b])
        dirs = np.concatenate([np.tile(wall_dir, (count, 1)), u, u, n, n])
        # Circles: nearby circle obstacles with r + R, edge ends with R.
        circ_g = np.concatenate([cg, eg, eg])
        circ_c = np.concatenate([self.circle_centers[cj], a, b])
        circ_r = np.concatenate([self.circle_radii[cj] + R, np.full(2 * len(a), R)])
        ang_l, grp_l = _circle_line_angles_grouped(centers, rhos, base, dirs, line_g)
        ang_c, grp_c = _circle_circle_angles_grouped(centers, rhos, circ_c, circ_r, circ_g)
        ang = np.mod(np.concatenate([ang_l, ang_c]), 2 * np.pi)
        grp = np.concatenate([grp_l, grp_c])
        # Sorted unique breakpoints per circle (np.unique's test: consecutive values differ).
        order = np.lexsort((ang, grp))
        ang, grp = ang[order], grp[order]
        keep = np.ones(len(ang), dtype=bool)
        keep[1:] = (ang[1:] != ang[:-1]) | (grp[1:] != grp[:-1])
        ang, grp = ang[keep], grp[keep]
        first = np.searchsorted(grp, everyone)
        last = np.searchsorted(grp, everyone, side="right")
        nbrk = last - first
        # Pieces [lo, hi) between consecutive breakpoints (the last one wraps); one probe each, or
        # one probe at angle 0 for a circle without breakpoints.
        has = nbrk > 0
        lo = ang
        nxt = np.arange(len(ang)) + 1
        wrap = nxt == last[grp]
        hi = np.where(wrap, ang[first[grp]] + 2 * np.pi, ang[np.minimum(nxt, max(len(ang) - 1, 0))])
        mid = 0.5 * (lo + hi)
        c_p = centers[grp]
        probe = c_p + rhos[grp][:, None] * np.stack([np.cos(mid), np.sin(mid)], axis=1)
        lonely = np.flatnonzero(~has)
        probe = np.concatenate([probe, centers[lonely] + rhos[lonely][:, None] * np.array([[1.0, 0.0]])])
        probe_g = np.concatenate([grp, lonely])
        free = self._local_clearance_grouped(probe, probe_g, pg, pj, eg, a, b, cg, cj) >= R - tol
        lonely_free = free[len(ang) :]
        free = free[: len(ang)]
        out: list[NDArray[np.float64]] = []
        full = np.array([[0.0, 2 * np.pi]])
        k_lonely = 0
        for g in range(count):
            if not has[g]:
                out.append(full.copy() if lonely_free[k_lonely] else np.zeros((0, 2)))
                k_lonely += 1
                continue
            s = slice(int(first[g]), int(last[g]))
            out.append(_merge_free_runs(lo[s], hi[s], free[s]))
        return out

    def _local_clearance_grouped(
        self,
        pts: NDArray[np.float64],
        pts_g: NDArray[np.int64],
        pg: NDArray[np.int64],
        pj: NDArray[np.int64],
        eg: NDArray[np.int64],
        a: NDArray[np.float64],
        b: NDArray[np.float64],
        cg: NDArray[np.int64],
        cj: NDArray[np.int64],
    ) -> NDArray[np.float64]:
        """Clearance of points grouped by circle (``pts_g``), enough to decide "< R": each point
        against the walls and its own circle's polygons (pairs ``pg``/``pj``), edges
        (``eg``-sorted ``a``-``b``) and circle obstacles (pairs ``cg``/``cj``); 0 inside one of
        those polygons."""
        best = self.wall_clearance(pts)
        if len(pts) == 0:
            return best
        groups = int(max(pts_g.max(), eg.max(initial=-1), pg.max(initial=-1), cg.max(initial=-1))) + 1
        ne = np.bincount(eg, minlength=groups)
        if len(a):
            e_first = np.concatenate([[0], np.cumsum(ne)])[:-1]
            per = ne[pts_g]
            pp = np.repeat(np.arange(len(pts)), per)
            pe = ragged_ranges(e_first[pts_g], per)
            d = point_segment_distance(pts[pp], a[pe], b[pe])
            dmin = np.full(len(pts), np.inf)
            np.minimum.at(dmin, pp, d)
            best = np.minimum(best, dmin)
            # Inside one of the circle's polygons (tested where the circle has edges within reach:
            # elsewhere the probes are farther than R from every edge anyway).
            order = np.argsort(pg, kind="stable")
            pg_s, pj_s = pg[order], pj[order]
            npoly = np.bincount(pg_s, minlength=groups)
            p_first = np.concatenate([[0], np.cumsum(npoly)])[:-1]
            per = np.where(ne[pts_g] > 0, npoly[pts_g], 0)
            qp = np.repeat(np.arange(len(pts)), per)
            qk = ragged_ranges(p_first[pts_g], per)
            inside = shapely.contains_xy(self.polygons[pj_s[qk]], pts[qp, 0], pts[qp, 1])
            hit = np.zeros(len(pts), dtype=bool)
            hit[qp[inside]] = True
            best = np.where(hit, 0.0, best)
        if len(cj):
            order = np.argsort(cg, kind="stable")
            cg_s, cj_s = cg[order], cj[order]
            nc = np.bincount(cg_s, minlength=groups)
            c_first = np.concatenate([[0], np.cumsum(nc)])[:-1]
            per = nc[pts_g]
            cp = np.repeat(np.arange(len(pts)), per)
            ck = cj_s[ragged_ranges(c_first[pts_g], per)]
            diff = pts[cp] - self.circle_centers[ck]
            dc = np.hypot(diff[:, 0], diff[:, 1]) - self.circle_radii[ck]
            cmin = np.full(len(pts), np.inf)
            np.minimum.at(cmin, cp, dc)
            has_c = nc[pts_g] > 0
            best = np.where(has_c, np.minimum(best, np.maximum(cmin, 0.0)), best)
        return best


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
    k = ragged_ranges(np.zeros(len(a), dtype=np.int64), count)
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


def ragged_ranges(start: NDArray[np.int64], count: NDArray[np.int64]) -> NDArray[np.int64]:
    """The concatenated ranges ``start[k] .. start[k] + count[k] - 1`` (one numpy pass).

    >>> ragged_ranges(np.array([5, 0, 9]), np.array([2, 0, 3])).tolist()
    [5, 6, 9, 10, 11]
    """
    start = np.asarray(start, dtype=np.int64)
    count = np.asarray(count, dtype=np.int64)
    offset = np.arange(int(count.sum()), dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    out: NDArray[np.int64] = np.repeat(start, count) + offset
    return out


def _merge_free_runs(
    lo: NDArray[np.float64], hi: NDArray[np.float64], free: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """The free pieces ``[lo_k, hi_k]`` (cyclically consecutive, ``lo`` sorted in ``[0, 2π)``)
    merged into arcs ``(k, 2)`` with ``0 <= lo < 2π``; ``[[0, 2π]]`` if every piece is free.

    >>> _merge_free_runs(np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0, 2 * np.pi]),
    ...                  np.array([True, False, True])).round(4).tolist()
    [[2.0, 7.2832]]
    """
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
    merged: NDArray[np.float64] = res - shift[:, None]
    return merged


def _circle_line_angles_grouped(
    c: NDArray[np.float64],
    rho: NDArray[np.float64],
    base: NDArray[np.float64],
    u: NDArray[np.float64],
    group: NDArray[np.int64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Angles (around ``c[group]``) where the circles (c, rho)[group] meet the lines ``base + t*u``
    (u unit): (angles, circle of each angle)."""
    r = rho[group]
    w = base - c[group]
    wu = np.sum(w * u, axis=1)
    disc = wu * wu - (np.sum(w * w, axis=1) - r * r)
    ok = disc >= -1e-12 * r * r  # keep tangencies lost to rounding
    root = np.sqrt(np.where(ok, np.maximum(disc, 0.0), 0.0))
    out = []
    for t in (-wu + root, -wu - root):
        p = w + t[:, None] * u
        out.append(np.arctan2(p[ok, 1], p[ok, 0]))
    return np.concatenate(out), np.concatenate([group[ok], group[ok]])


def _circle_circle_angles_grouped(
    c: NDArray[np.float64],
    rho: NDArray[np.float64],
    q: NDArray[np.float64],
    r: NDArray[np.float64],
    group: NDArray[np.int64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Angles (around ``c[group]``) where the circles (c, rho)[group] meet the circles (q, r)."""
    rh = rho[group]
    dv = q - c[group]
    d = np.hypot(dv[:, 0], dv[:, 1])
    ok = (d > 0) & (d <= rh + r) & (d >= np.abs(rh - r))
    phi = np.arctan2(dv[ok, 1], dv[ok, 0])
    rh, d, r = rh[ok], d[ok], r[ok]
    cosv = np.clip((rh * rh + d**2 - r**2) / (2 * rh * d), -1.0, 1.0)
    half = np.arccos(cosv)
    return np.concatenate([phi + half, phi - half]), np.concatenate([group[ok], group[ok]])
