"""How far a tangent leg can reach: a sub-linear bound that keeps the planner exact at scale.

A leg that leaves a danger circle (centre c, radius ρ, winding o) runs along a tangent ray
``t(φ) + λ u(φ)`` with ``t(φ) = c + ρ e(φ)`` and ``u(φ) = o e(φ + π/2)``; from a point (ρ = 0) the
rays go in every direction. A *blocker* is an open disc that no leg may enter: the disc of radius R
around any polygon vertex, the disc of radius r + R around a circle obstacle. For one blocker
(q, s) at distance d from c, the rays that meet it in front of their start (foot of q at λ >= 0)
form one interval of φ, and such a ray enters it before λ = d. Outside the shrunk box (a wall moved
in by R) no leg may go either; a wall's rays form an interval too.

:func:`tangent_reach` grows a radius ``reach`` (doubling) until the intervals of the blockers within
``reach`` of c, plus the walls reached within ``reach``, cover the whole circle of φ: then every leg
longer than ``reach`` enters a blocker or leaves the box, so it cannot be clear, and only danger
circles within ``reach + ρ + ρ_j`` of c need to be looked at. The claim "blocked" is only made
where it is true (blocker radii shrunk by :data:`SHRINK`), so the bound is exact, never a guess; it
is merely loose where blockers are sparse (then it grows to the box diagonal: every circle).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray

from turnpath_hil.geometry.clearance import point_segment_distance, ragged_ranges
from turnpath_hil.world import Bounds

__all__ = [
    "BINS",
    "BlockerIndex",
    "bin_of",
    "covers_circle",
    "covers_circle_grouped",
    "tangent_ray_intervals",
]

TWO_PI = 2.0 * math.pi
#: Blocker radii are shrunk by this much [m], so that a ray called blocked really comes closer
#: than R - 1e-9 (the planner's tolerance) to an obstacle.
SHRINK = 1e-7


def tangent_ray_intervals(
    center: tuple[float, float] | NDArray[np.float64],
    rho: float | NDArray[np.float64],
    orient: int | NDArray[np.int64],
    q: NDArray[np.float64],
    s: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Intervals ``[lo, hi]`` of φ whose tangent ray meets the disc (q_k, s_k) in front of its start.

    ``center``, ``rho`` and ``orient`` are one ray family, or one per disc (arrays of length k).

    With q - c = d e(β): the ray's line is at signed distance ``d cos(φ - β) - ρ`` from q, and q's
    foot lies at ``λ = o d sin(β - φ)``; both conditions together give one interval per disc.

    >>> lo, hi = tangent_ray_intervals((0.0, 0.0), 0.0, 1, np.array([[2.0, 0.0]]), np.array([1.0]))
    >>> [round(float(x + math.pi / 2), 4) for x in (lo[0], hi[0])]  # rays within ±30° of +x
    [-0.5236, 0.5236]
    """
    dv = q - np.asarray(center, dtype=float).reshape(-1, 2)
    d = np.hypot(dv[:, 0], dv[:, 1])
    beta = np.arctan2(dv[:, 1], dv[:, 0])
    safe_d = np.where(d > 0, d, 1.0)
    a_lo = np.arccos(np.clip((rho - s) / safe_d, -1.0, 1.0))
    a_hi = np.arccos(np.clip((rho + s) / safe_d, -1.0, 1.0))
    if np.ndim(orient) == 0:
        lo, hi = (beta - a_lo, beta - a_hi) if orient > 0 else (beta + a_hi, beta + a_lo)
    else:  # one (centre, rho, orient) per disc
        pos = np.asarray(orient) > 0
        lo, hi = np.where(pos, beta - a_lo, beta + a_hi), np.where(pos, beta - a_hi, beta + a_lo)
    # A disc centred on c is at distance ρ from every tangent line: it blocks all of them if ρ < s,
    # none otherwise (a corner's own disc, and the copies of that vertex in other polygons).
    centred = d == 0
    lo = np.where(centred, 0.0, lo)
    hi = np.where(centred, np.where(s > rho, TWO_PI, -1.0), hi)
    return lo, hi


def _wall_intervals(
    center: tuple[float, float], rho: float, orient: int, bounds: Bounds, R: float, reach: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """φ whose tangent ray is sure to leave the box shrunk by R before ``λ = reach``.

    A ray leaves through the wall with outward normal n = e(ν) at ``λ <= (w - n·c + ρ) / (n·u)``,
    so ``n·u >= k = (w - n·c + ρ) / reach`` is enough; ``n·u = o cos(φ + o π/2 - ν)``.
    """
    cx, cy = center
    walls = (  # (ν, w - n·c)
        (math.pi, cx - (bounds.xmin + R)),
        (0.0, bounds.xmax - R - cx),
        (-math.pi / 2, cy - (bounds.ymin + R)),
        (math.pi / 2, bounds.ymax - R - cy),
    )
    lo, hi = [], []
    for nu, gap in walls:
        k = max((gap + rho) / reach, 1e-12)
        if k >= 1.0:
            continue
        mid = nu - orient * math.pi / 2
        half = math.acos(k)
        lo.append(mid - half)
        hi.append(mid + half)
    return np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)


def covers_circle(lo: NDArray[np.float64], hi: NDArray[np.float64]) -> bool:
    """True when the closed intervals ``[lo_k, hi_k]`` (any real angles) cover the whole circle.

    >>> covers_circle(np.array([0.0, 3.0]), np.array([3.5, 6.5]))
    True
    >>> covers_circle(np.array([0.0, 3.0]), np.array([2.9, 6.5]))
    False
    """
    width = hi - lo
    keep = width >= 0
    lo, width = lo[keep], width[keep]
    if len(lo) == 0:
        return False
    if width.max() >= TWO_PI:
        return True
    lo = np.mod(lo, TWO_PI)
    hi = lo + width
    wrap = hi > TWO_PI
    lo = np.concatenate([lo, lo[wrap] - TWO_PI])
    hi = np.concatenate([hi, hi[wrap] - TWO_PI])
    order = np.argsort(lo, kind="stable")
    lo, hi = lo[order], hi[order]
    reach = np.maximum.accumulate(hi)
    return bool(lo[0] <= 0.0 and (lo[1:] <= reach[:-1]).all() and reach[-1] >= TWO_PI)


def covers_circle_grouped(
    lo: NDArray[np.float64], hi: NDArray[np.float64], group: NDArray[np.int64], groups: int
) -> NDArray[np.bool_]:
    """:func:`covers_circle` for each group of intervals at once (``group[k]`` in ``[0, groups)``).

    Each group is sorted on its own and padded, so every comparison is the one
    :func:`covers_circle` makes (no offsets added to the angles, no rounding changed).

    >>> covers_circle_grouped(np.array([0.0, 3.0, 0.0, 3.0]), np.array([3.5, 6.5, 2.9, 6.5]),
    ...                       np.array([0, 0, 1, 1]), 3).tolist()
    [True, False, False]
    """
    out = np.zeros(groups, dtype=bool)
    width = hi - lo
    keep = width >= 0
    lo, width, group = lo[keep], width[keep], group[keep]
    if len(lo) == 0:
        return out
    out[group[width >= TWO_PI]] = True
    lo = np.mod(lo, TWO_PI)
    hi = lo + width
    wrap = hi > TWO_PI
    lo = np.concatenate([lo, lo[wrap] - TWO_PI])
    hi = np.concatenate([hi, hi[wrap] - TWO_PI])
    group = np.concatenate([group, group[wrap]])
    order = np.lexsort((lo, group))
    lo, hi, group = lo[order], hi[order], group[order]
    first = np.searchsorted(group, np.arange(groups))
    rank = np.arange(len(lo)) - first[group]
    width_max = int(rank.max()) + 1
    LO = np.full((groups, width_max), np.inf)
    HI = np.full((groups, width_max), -np.inf)
    LO[group, rank] = lo
    HI[group, rank] = hi
    reach = np.maximum.accumulate(HI, axis=1)
    pad = np.isinf(LO[:, 1:])
    joined = ((LO[:, 1:] <= reach[:, :-1]) | pad).all(axis=1)
    covered: NDArray[np.bool_] = out | ((LO[:, 0] <= 0.0) & joined & (reach[:, -1] >= TWO_PI))
    return covered


#: Angular bins of :meth:`BlockerIndex.direction_bound`.
BINS = 1024
#: Doubling levels of :meth:`BlockerIndex.direction_bound` served by one tree query.
LOOKAHEAD = 1


def _bin_bound(
    lo: NDArray[np.float64], hi: NDArray[np.float64], dist: NDArray[np.float64], reach: float
) -> NDArray[np.float64]:
    """Per bin, the smallest ``dist`` of an interval that contains the whole bin (else ``reach``).

    >>> h = _bin_bound(np.array([0.0]), np.array([math.pi]), np.array([2.0]), 5.0)
    >>> float(h[0]), float(h[BINS // 2 - 1]), float(h[BINS // 2])
    (2.0, 2.0, 5.0)
    """
    h: NDArray[np.float64] = _bin_bound_grouped(lo, hi, dist, np.zeros(len(lo), dtype=np.int64), 1, reach)[0]
    return h


def _bin_bound_grouped(
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    dist: NDArray[np.float64],
    group: NDArray[np.int64],
    groups: int,
    reach: float,
) -> NDArray[np.float64]:
    """:func:`_bin_bound` for each group at once: shape ``(groups, BINS)``, the same cells."""
    step = TWO_PI / BINS
    width = hi - lo
    start = np.mod(lo, TWO_PI)
    first = np.ceil(start / step).astype(np.int64)
    last = np.floor((start + np.minimum(width, TWO_PI)) / step).astype(np.int64) - 1
    count = np.where(width > 0, np.maximum(last - first + 1, 0), 0)
    h = np.full(groups * BINS, reach)
    if count.sum():
        cells = ragged_ranges(first, count) % BINS + np.repeat(group * BINS, count)
        np.minimum.at(h, cells, np.repeat(dist, count))
    return h.reshape(groups, BINS)


def bin_of(phi: NDArray[np.float64]) -> NDArray[np.int64]:
    """The bin of :meth:`BlockerIndex.direction_bound` that holds the angle φ."""
    return np.floor(np.mod(phi, TWO_PI) / (TWO_PI / BINS)).astype(np.int64) % BINS


class BlockerIndex:
    """The blockers of one world (vertex discs, inflated circle obstacles) in an STRtree.

    >>> idx = BlockerIndex(Bounds(0, 0, 10, 10), np.array([[5.0, 5.0]]), np.array([0.3]), 0.2)
    >>> round(idx.tangent_reach((1.0, 1.0), 0.0, 1), 3)  # open box: the walls bound every ray
    14.142
    """

    def __init__(self, bounds: Bounds, centers: NDArray[np.float64], radii: NDArray[np.float64], R: float):
        self.bounds = bounds
        self.R = float(R)
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 2)
        self.radii = np.maximum(np.asarray(radii, dtype=float).reshape(-1) - SHRINK, 0.0)
        self.tree = shapely.STRtree(shapely.points(self.centers)) if len(self.radii) else None
        self.diagonal = math.hypot(bounds.width, bounds.height)
        spacing = math.sqrt(bounds.width * bounds.height / max(len(self.radii), 1))
        #: First radius tried: a few mean blocker spacings (at least 4R).
        self.first_reach = min(max(4.0 * self.R, 4.0 * spacing), self.diagonal)

    def tangent_reach(self, center: tuple[float, float], rho: float, orient: int) -> float:
        """A length no clear leg leaving (center, rho) with winding ``orient`` exceeds [m].

        ``math.inf`` when even twice the box diagonal does not close every direction (then the
        box bounds the legs anyway).
        """
        return self.reach_and_blockers(center, rho, orient)[0]

    def reach_and_blockers(
        self, center: tuple[float, float], rho: float, orient: int
    ) -> tuple[float, NDArray[np.int64]]:
        """:meth:`tangent_reach` and the blockers within it (indices), for :meth:`blocked`."""
        reach, near, _ = self.direction_bound(center, rho, orient)
        return reach, near

    def direction_bound(
        self, center: tuple[float, float], rho: float, orient: int
    ) -> tuple[float, NDArray[np.int64], NDArray[np.float64]]:
        """``(reach, blockers within it, H)``: ``H[k]`` bounds the length of a clear leg whose
        tangent angle φ lies in bin k (``[k, k + 1] * 2π / BINS``).

        A bin lying wholly inside the interval of a blocker at distance d from c gets ``H <= d``
        (such a ray enters the blocker before its foot, at λ <= d), inside a wall's interval
        ``H <= reach``; a leg longer than its bin's H cannot be clear.
        """
        reach = self.first_reach
        none = np.zeros(0, dtype=np.int64)
        c = np.asarray(center, dtype=float)
        queried = -1.0  # blockers within `queried` of c are in near / blo, bhi, bd
        near, blo, bhi, bd = none, np.zeros(0), np.zeros(0), np.zeros(0)
        while True:
            if self.tree is not None and reach > queried:
                # One tree query and one interval computation for this level and the next
                # LOOKAHEAD - 1 ones; each level then takes the blockers within its reach.
                queried = reach * 2.0 ** (LOOKAHEAD - 1)
                near = self.tree.query(shapely.box(*(c - queried), *(c + queried)))
                q = self.centers[near]
                bd = np.hypot(q[:, 0] - c[0], q[:, 1] - c[1])
                keep = bd <= queried
                near, q, bd = near[keep], q[keep], bd[keep]
                blo, bhi = tangent_ray_intervals(center, rho, orient, q, self.radii[near])
            wlo, whi = _wall_intervals(center, rho, orient, self.bounds, self.R, reach)
            within = bd <= reach
            lo, hi = np.concatenate([wlo, blo[within]]), np.concatenate([whi, bhi[within]])
            if covers_circle(lo, hi):
                dist = np.concatenate([np.full(len(wlo), reach), bd[within]])
                return reach, near[within], _bin_bound(lo, hi, dist, reach)
            if reach >= 2.0 * self.diagonal:
                return math.inf, near[within], np.full(BINS, math.inf)
            reach *= 2.0

    def direction_bounds(
        self, centers: NDArray[np.float64], rhos: NDArray[np.float64], orients: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`direction_bound` for several ray families at once: ``(reach (P,), H (P, BINS))``.

        Every family starts at the same first radius and doubles, so the families still open at one
        level share that level's reach: one tree query (every LOOKAHEAD levels), one interval
        computation, one grouped cover test and one grouped bin bound per level for all of them,
        on the same blockers and with the same comparisons as :meth:`direction_bound`.
        """
        centers = np.asarray(centers, dtype=float).reshape(-1, 2)
        rhos = np.asarray(rhos, dtype=float).reshape(-1)
        orients = np.asarray(orients, dtype=np.int64).reshape(-1)
        count = len(rhos)
        out_reach = np.full(count, math.inf)
        out_h = np.full((count, BINS), math.inf)
        active = np.arange(count)
        is_active = np.ones(count, dtype=bool)
        reach = self.first_reach
        queried = -1.0
        pair, bd, blo, bhi = np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
        while len(active):
            if self.tree is not None and reach > queried:
                queried = reach * 2.0 ** (LOOKAHEAD - 1)
                c = centers[active]
                qi, bi = self.tree.query(shapely.box(*(c - queried).T, *(c + queried).T))
                pair = active[qi]
                q = self.centers[bi]
                cp = centers[pair]
                bd = np.hypot(q[:, 0] - cp[:, 0], q[:, 1] - cp[:, 1])
                keep = bd <= queried
                pair, bi, bd, cp = pair[keep], bi[keep], bd[keep], cp[keep]
                blo, bhi = tangent_ray_intervals(
                    cp, rhos[pair], orients[pair], self.centers[bi], self.radii[bi]
                )
            wlo_l, whi_l, wgrp_l = [], [], []
            for p in active.tolist():
                c0 = (float(centers[p, 0]), float(centers[p, 1]))
                wlo, whi = _wall_intervals(c0, float(rhos[p]), int(orients[p]), self.bounds, self.R, reach)
                wlo_l.append(wlo)
                whi_l.append(whi)
                wgrp_l.append(np.full(len(wlo), p, dtype=np.int64))
            within = (bd <= reach) & is_active[pair]
            wlo, whi, wgrp = np.concatenate(wlo_l), np.concatenate(whi_l), np.concatenate(wgrp_l)
            lo, hi = np.concatenate([wlo, blo[within]]), np.concatenate([whi, bhi[within]])
            grp = np.concatenate([wgrp, pair[within]])
            cov = covers_circle_grouped(lo, hi, grp, count) & is_active
            if cov.any():
                sel = cov[grp]
                dist = np.concatenate([np.full(len(wlo), reach), bd[within]])
                h = _bin_bound_grouped(lo[sel], hi[sel], dist[sel], grp[sel], count, reach)
                out_h[cov] = h[cov]
                out_reach[cov] = reach
                is_active &= ~cov
                active = np.flatnonzero(is_active)
            if reach >= 2.0 * self.diagonal:
                break
            reach *= 2.0
        return out_reach, out_h

    def blocked(
        self, a: NDArray[np.float64], b: NDArray[np.float64], which: NDArray[np.int64]
    ) -> NDArray[np.bool_]:
        """True where segment a[k]-b[k] enters one of the blockers ``which``: surely not clear.

        A cheap numpy pre-filter before the exact (GEOS) check; False proves nothing.
        """
        if len(which) == 0 or len(a) == 0:
            return np.zeros(len(a), dtype=bool)
        d = point_segment_distance(self.centers[which][None, :, :], a[:, None, :], b[:, None, :])
        return np.asarray((d < self.radii[which][None, :]).any(axis=1))  # asarray: a 1-d array, typed so
