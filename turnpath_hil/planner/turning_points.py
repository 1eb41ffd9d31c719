"""The turning-point planner of the seed paper (§4), made exact by a best-first search.

Paper → code:

* §4.1/§4.3 obstacles as chains of segments, merged where they touch or overlap (Algorithm 3):
  :func:`turnpath_hil.geometry.merge_polygons`.
* §4.2 danger circles of radius R at the obstacle ends (here: every convex corner; r + R around a
  circle obstacle); free segments vs dangerous gaps: a gap narrower than 2R is closed because the two
  inflated obstacles overlap, so no tangent line passes through it.
* §4.4.2 turning points: where a leg meets a danger circle tangentially (:func:`directed_tangents`).
* §4.5 left/right lists around the obstacle that blocks P_s P_T, the cheaper wins; Remark 4.4: a leg
  that is blocked again is extended by further turning points. Here both sides and all recursive
  extensions are one A* search over turning-point candidates, ordered by ``g`` (path so far, lines
  and arcs) + straight line to the goal, an admissible and consistent bound, so the first time the
  goal is taken from the queue the path is the shortest one with clearance >= R (on the tangent
  graph, which contains a shortest path whenever one exists). :func:`plan_sides` keeps the paper's
  view: the best path passing its first obstacle on the left (clockwise first turn), and the best
  passing it on the right (counter-clockwise).
* §4.6 local minima (cups, C shapes, traps): a global search with a closed set cannot get stuck; it
  leaves a cup over its rim when that is the only way, and reports :class:`NoPath` when none exists.
"""

from __future__ import annotations

import collections
import functools
import heapq
import itertools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from turnpath_hil.geometry import (
    ClearanceField,
    DangerCircles,
    ccw_delta,
    danger_circles,
    directed_tangents,
)
from turnpath_hil.geometry.obstacles import circle_discs, free_component_of, raw_free_space, raw_polygons
from turnpath_hil.geometry.tangents import TWO_PI, ccw_delta_float
from turnpath_hil.geometry.visibility import BINS, BlockerIndex, bin_of
from turnpath_hil.limits import CLEARANCE_TOL_M
from turnpath_hil.planner.path import ArcSegment, LineSegment, NoPath, PlannedPath, Segment
from turnpath_hil.world import CircleObstacle, World

__all__ = ["PreparedWorld", "SidePlans", "plan_path", "plan_sides", "prepare"]

log = logging.getLogger(__name__)

#: Absolute clearance tolerance [m]: a leg at distance R - TOL from an obstacle still counts as safe
#: (tangent legs are at exactly R up to rounding).
TOL = CLEARANCE_TOL_M  # the one tolerance, shared with the scenario loader (turnpath_hil/limits.py)
#: Angular tolerance [rad] for cone and free-arc membership.
ANG_TOL = 1e-9

Point = tuple[float, float]


@dataclass
class _OutEdges:
    """Candidate legs (not yet collision-checked) leaving one danger circle with one orientation."""

    target: NDArray[np.int64]
    target_orient: NDArray[np.int64]
    depart_angle: NDArray[np.float64]
    arrive_angle: NDArray[np.float64]
    depart_point: NDArray[np.float64]
    arrive_point: NDArray[np.float64]
    length: NDArray[np.float64]
    _lists: tuple[list[Any], ...] | None = field(default=None, repr=False, compare=False)

    def lists(self) -> tuple[list[Any], ...]:
        """(target, target_orient, depart_angle, length, arrive_angle) as Python lists, for the
        search loop (the points stay in numpy: only the legs taken from the queue need them)."""
        if self._lists is None:
            self._lists = (
                self.target.tolist(),
                self.target_orient.tolist(),
                self.depart_angle.tolist(),
                self.length.tolist(),
                self.arrive_angle.tolist(),
            )
        return self._lists


def _in_cone(
    angle: NDArray[np.float64], start: NDArray[np.float64], sweep: NDArray[np.float64]
) -> NDArray[np.bool_]:
    d = np.mod(angle - start + ANG_TOL, 2 * np.pi)
    return d <= sweep + 2 * ANG_TOL


class PreparedWorld:
    """Everything about (world, R) that does not depend on start and goal, built once and reused.

    Built at once (O(V) vectorised, enough for the straight-line test and the end-point checks):
    the raw polygons and the :class:`ClearanceField` with its STRtrees. Built when a search first
    needs them: the danger circles, their STRtree and the blocker index of
    :mod:`turnpath_hil.geometry.visibility`. Filled per circle the search reaches (shared by all
    later queries): its free arcs and its clear legs. ``exhaustive=True`` offers every circle as a
    leg target, with no visibility bound (a test oracle and the benchmark's length comparison).
    """

    def __init__(self, world: World, R: float, exhaustive: bool = False) -> None:
        if not R > 0:
            raise ValueError(f"safety_radius must be > 0, got {R}")
        t0 = time.perf_counter()
        self.world = world
        self.R = float(R)
        self.exhaustive = exhaustive
        self.polygons = raw_polygons(world)
        self.circle_obstacles = tuple(o for o in world.obstacles if isinstance(o, CircleObstacle))
        self.field = ClearanceField(
            world.bounds,
            self.polygons,
            np.array([c.center for c in self.circle_obstacles], dtype=float).reshape(-1, 2),
            np.array([c.radius for c in self.circle_obstacles], dtype=float),
        )
        self._free: dict[int, NDArray[np.float64]] = {}
        self._free_lists: dict[int, list[list[float]]] = {}  # the same arcs, for arc_budget
        self._out: dict[tuple[int, int], _OutEdges] = {}
        self._raw_free: shapely.Geometry | None = None
        self.prepare_ms = (time.perf_counter() - t0) * 1e3

    @functools.cached_property
    def circles(self) -> DangerCircles:
        """§4.2: danger circles at every convex corner of the raw polygons and around every circle."""
        return danger_circles(self.polygons, self.circle_obstacles, self.R)

    @functools.cached_property
    def _circle_tree(self) -> shapely.STRtree:
        return shapely.STRtree(shapely.points(self.circles.centers))

    @functools.cached_property
    def _rho_max(self) -> float:
        return float(self.circles.radii.max()) if len(self.circles) else 0.0

    @functools.cached_property
    def blockers(self) -> BlockerIndex:
        """Open discs no leg may enter: r + R around circles; for a polygon, R around each vertex,
        or one disc (p, R + δ) around an inner point p at distance δ from its boundary.

        The one disc is inside the polygon dilated by R (a point closer than R + δ to p is closer
        than R to the disc (p, δ), which lies in the polygon), so it is a valid blocker. It is used
        for compact polygons (every vertex within R + δ of p: the vertex discs stick out little):
        one blocker instead of 3-7 makes the visibility bound several times cheaper.
        """
        f = self.field
        centers, radii = [f.circle_centers], [f.circle_radii + self.R]
        if len(f.polygons):
            inner = shapely.centroid(f.polygons)
            delta = shapely.distance(inner, shapely.boundary(f.polygons))
            inside = shapely.contains(f.polygons, inner)
            pxy = shapely.get_coordinates(inner).reshape(-1, 2)
            owner = np.repeat(np.arange(len(f.polygons)), np.diff(f.edge_lo))
            spread = np.zeros(len(f.polygons))
            np.maximum.at(spread, owner, np.hypot(*(f.edge_a - pxy[owner]).T))
            compact = inside & (delta > 0) & (spread <= delta + self.R)
            vertex = ~compact[owner]
            centers += [pxy[compact], f.edge_a[vertex]]
            radii += [delta[compact] + self.R, np.full(int(vertex.sum()), self.R)]
        return BlockerIndex(self.world.bounds, np.concatenate(centers), np.concatenate(radii), self.R)

    def _targets(
        self, center: NDArray[np.float64], rho: float, orient: int
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
        """Circles that a clear leg leaving (center, rho, orient) may reach, the legs' length bound
        per tangent-angle bin, and the blockers within reach (for :meth:`BlockerIndex.blocked`).

        Exact: a longer leg enters a blocker or leaves the box (:meth:`BlockerIndex.direction_bound`),
        and a circle farther than ``max(H) + rho + rho_j`` cannot be touched by a shorter one.
        """
        n = len(self.circles)
        none = np.zeros(0, dtype=np.int64)
        if self.exhaustive or n == 0:
            return np.arange(n), np.full(BINS, math.inf), none
        c = (float(center[0]), float(center[1]))
        reach, blockers, bound = self.blockers.direction_bound(c, rho, orient)
        if not math.isfinite(reach):
            return np.arange(n), bound, none
        near = self._circle_tree.query(
            shapely.points(center), predicate="dwithin", distance=float(bound.max()) + rho + self._rho_max
        )
        return np.sort(near), bound, blockers

    def _targets_many(
        self, pairs: list[tuple[int, int]], bounds: list[NDArray[np.float64]]
    ) -> list[NDArray[np.int64]]:
        """:meth:`_targets` for several (circle, winding) pairs: one batched bound
        (:meth:`BlockerIndex.direction_bounds`) and one circle-tree query for all of them.

        Returns the candidate circles of each pair (sorted) and appends each pair's bin bound to
        ``bounds``.
        """
        n = len(self.circles)
        if self.exhaustive or n == 0:
            bounds += [np.full(BINS, math.inf)] * len(pairs)
            return [np.arange(n)] * len(pairs)
        idx = np.array([i for i, _ in pairs], dtype=np.int64)
        centers, rhos = self.circles.centers[idx], self.circles.radii[idx]
        reach, h = self.blockers.direction_bounds(centers, rhos, np.array([o for _, o in pairs]))
        finite = np.isfinite(reach)
        dist = np.where(finite, h.max(axis=1, initial=0.0) + rhos + self._rho_max, 0.0)
        # A box query and the distances in numpy: the same set as a "dwithin" query, cheaper.
        cf, df = centers[finite], dist[finite]
        q, c = self._circle_tree.query(shapely.box(*(cf - df[:, None]).T, *(cf + df[:, None]).T))
        gap = self.circles.centers[c] - cf[q]
        inside = np.hypot(gap[:, 0], gap[:, 1]) <= df[q] * (1 + 1e-12) + 1e-12  # a superset
        q, c = q[inside], c[inside]
        order = np.lexsort((c, q))
        q, c = q[order], c[order]
        cut = np.searchsorted(q, np.arange(int(finite.sum()) + 1))
        out, k = [], 0
        for p in range(len(pairs)):
            bounds.append(h[p])
            if finite[p]:
                out.append(c[cut[k] : cut[k + 1]])
                k += 1
            else:
                out.append(np.arange(n))
        return out

    # -- §4.2: free parts of the danger circles ------------------------------------------------
    def free_arcs(self, i: int) -> NDArray[np.float64]:
        """The free arcs of circle i (cached; :meth:`ClearanceField.free_arcs`)."""
        arcs = self._free.get(i)
        if arcs is None:
            self.prepare_free_arcs([i])
            arcs = self._free[i]
        return arcs

    def prepare_free_arcs(self, circles: list[int]) -> None:
        """Build and cache :meth:`free_arcs` for several circles in one vectorised pass
        (:meth:`ClearanceField.free_arcs_many`: the same arcs as one circle at a time)."""
        todo = [i for i in dict.fromkeys(circles) if i not in self._free]
        if not todo:
            return
        idx = np.array(todo, dtype=np.int64)
        arcs = self.field.free_arcs_many(self.circles.centers[idx], self.circles.radii[idx], self.R, TOL)
        self._free.update(zip(todo, arcs, strict=True))

    def arc_budget(self, i: int, angle: float, orient: int) -> float:
        """How far [rad] one may turn on circle i from ``angle`` in direction ``orient`` and stay free."""
        arcs = self._free_lists.get(i)
        if arcs is None:
            arcs = self._free_lists[i] = self.free_arcs(i).tolist()
        best = -1.0
        for lo, hi in arcs:
            if hi - lo >= TWO_PI - 1e-12:
                return TWO_PI
            a = lo + ccw_delta_float(lo, angle, 0.0)
            if a > hi + ANG_TOL:
                a -= TWO_PI  # angle just below lo
                if a < lo - ANG_TOL:
                    continue
            best = max(best, (hi - a) if orient > 0 else (a - lo))
        return best

    # -- §4.4.2: legs between turning points -------------------------------------------------
    def out_edges(self, i: int, orient: int) -> _OutEdges:
        """The clear legs leaving circle i with winding ``orient`` (tangent, in both cones, checked).

        Only the circles within the visibility bound are candidates (:meth:`_targets`), and the
        surviving legs are collision-checked in one vectorised call, so each (circle, winding)
        costs O(local) once, whatever the size of the world.
        """
        key = (i, orient)
        cached = self._out.get(key)
        if cached is None:
            self.prepare_out_edges([key])
            cached = self._out[key]
        return cached

    def prepare_out_edges(self, pairs: list[tuple[int, int]]) -> None:
        """Build and cache :meth:`out_edges` for several (circle, winding) pairs in one pass.

        The tangents, cone and bound tests of all pairs are one set of flat numpy calls and their
        surviving legs one :meth:`ClearanceField.segments_clear` call: elementwise the same
        arithmetic as pair by pair (so the same legs, in the same order), with the per-call
        overhead paid once per batch instead of once per pair.
        """
        todo = [p for p in dict.fromkeys(pairs) if p not in self._out]
        if not todo:
            return
        dc = self.circles
        bounds: list[NDArray[np.float64]] = []
        nears = self._targets_many(todo, bounds)
        if not self.exhaustive:
            nears = _window_filter(dc, todo, nears, np.stack(bounds))
        src_l, orient_l, j_l, o2_l = [], [], [], []
        for (i, orient), near in zip(todo, nears, strict=True):
            near = near[near != i]
            m = len(near)
            src_l.append(np.full(2 * m, i, dtype=np.int64))
            orient_l.append(np.full(2 * m, orient, dtype=np.int64))
            j_l += [near, near]
            o2_l += [np.ones(m, dtype=np.int64), -np.ones(m, dtype=np.int64)]
        counts = np.array([len(a) for a in src_l], dtype=np.int64)
        src, orient_all = np.concatenate(src_l), np.concatenate(orient_l)
        j, o2 = np.concatenate(j_l).astype(np.int64), np.concatenate(o2_l)
        group = np.repeat(np.arange(len(todo)), counts)
        ci = dc.centers[src]
        t1, t2, ok = directed_tangents(ci, orient_all * dc.radii[src], dc.centers[j], o2 * dc.radii[j])
        dep = np.arctan2(t1[:, 1] - ci[:, 1], t1[:, 0] - ci[:, 0])
        arr = np.arctan2(t2[:, 1] - dc.centers[j, 1], t2[:, 0] - dc.centers[j, 0])
        ok &= _in_cone(dep, dc.cone_start[src], dc.cone_sweep[src])
        ok &= _in_cone(arr, dc.cone_start[j], dc.cone_sweep[j])
        seg = t2 - t1
        length = np.hypot(seg[:, 0], seg[:, 1])
        ok &= length <= np.stack(bounds)[group, bin_of(dep)] * (1 + 1e-12) + 1e-12
        idx = np.flatnonzero(ok)
        idx = idx[self.field.segments_clear(t1[idx], t2[idx], self.R, TOL)]
        cut = np.searchsorted(group[idx], np.arange(len(todo) + 1))
        for g, key in enumerate(todo):
            sel = idx[cut[g] : cut[g + 1]]
            self._out[key] = _OutEdges(
                target=j[sel],
                target_orient=o2[sel],
                depart_angle=dep[sel],
                arrive_angle=arr[sel],
                depart_point=t1[sel],
                arrive_point=t2[sel],
                length=length[sel],
            )

    def point_legs(self, p: NDArray[np.float64], towards: bool) -> tuple[NDArray[Any], ...]:
        """Legs between the point ``p`` and the danger circles it may see (both orientations).

        ``towards=True``: from p to the circles (start legs); False: from the circles to p (goal legs;
        reversed, they are rays from p too, so one visibility bound serves both).
        Returns (circle, orientation, angle on circle, tangent point, length) arrays of the candidate
        legs (tangent, in the corner's cone and within the bound; not yet collision-checked).
        """
        dc = self.circles
        near, bound, blockers = self._targets(p, 0.0, 1)
        m = len(near)
        if m == 0:
            empty = np.zeros(0)
            return empty.astype(np.int64), empty.astype(np.int64), empty, np.zeros((0, 2)), empty
        j = np.concatenate([near, near])
        o = np.concatenate([np.ones(m, dtype=np.int64), -np.ones(m, dtype=np.int64)])
        if towards:
            _, t, ok = directed_tangents(p[None, :], 0.0, dc.centers[j], o * dc.radii[j])
        else:
            t, _, ok = directed_tangents(dc.centers[j], o * dc.radii[j], p[None, :], 0.0)
        ang = np.arctan2(t[:, 1] - dc.centers[j, 1], t[:, 0] - dc.centers[j, 0])
        ok &= _in_cone(ang, dc.cone_start[j], dc.cone_sweep[j])
        seg = t - p[None, :]
        length = np.hypot(seg[:, 0], seg[:, 1])
        # Seen from p both kinds are rays leaving p (u = e(φ + π/2) for winding +1).
        phi = np.arctan2(seg[:, 1], seg[:, 0]) - np.pi / 2
        ok &= length <= bound[bin_of(phi)] * (1 + 1e-12) + 1e-12
        idx = np.flatnonzero(ok)
        idx = idx[~self.blockers.blocked(np.broadcast_to(p, t[idx].shape), t[idx], blockers)]
        return j[idx], o[idx], ang[idx], t[idx], length[idx]

    # -- "no path": why -------------------------------------------------------------------------
    def raw_free_space(self) -> shapely.Geometry:
        """The box minus the raw obstacles (circles as polygons, :func:`circle_discs`):
        its components tell an enclosed goal from a too narrow gap (:func:`raw_free_space`)."""
        if self._raw_free is None:
            f = self.field
            discs = circle_discs(f.circle_centers, f.circle_radii)
            shapes = np.concatenate(
                [np.asarray(self.polygons, dtype=object), np.asarray(discs, dtype=object)]
            )
            self._raw_free = raw_free_space(self.world.bounds, shapes)
        return self._raw_free


#: Sectors of :func:`_window_filter` (each BINS / SECTORS bins of the visibility bound).
SECTORS = 128


def _window_filter(
    dc: DangerCircles, pairs: list[tuple[int, int]], nears: list[NDArray[np.int64]], h: NDArray[np.float64]
) -> list[NDArray[np.int64]]:
    """Drop the candidate circles that no leg within the bin bounds ``h`` can reach, before any
    tangent is computed.

    A leg from circle i (winding o) to circle j leaves in direction ψ with ``c_j - c_i = L u(ψ) +
    Δs n``, ``|Δs| <= ρ_i + ρ_j``, so ψ lies within ``asin((ρ_i + ρ_j) / d)`` of the bearing β of
    c_j, its tangent angle φ = ψ - o π/2 within the same of β - o π/2, and its length is at least
    ``sqrt(d² - (ρ_i + ρ_j)²)``. If that exceeds the largest bound of every bin of the window (a
    range maximum over sectors, widened by 1e-6 rad), the later test ``length <= H[bin(φ)]``
    fails for both windings of j: the kept legs are exactly the same.
    """
    width = BINS // SECTORS
    sec = h.reshape(len(pairs), SECTORS, width).max(axis=2)
    # Sparse table of cyclic range maxima: table[l][p, s] = max of sec[p, s : s + 2^l] (cyclic).
    table = [np.concatenate([sec, sec], axis=1)]
    while (1 << len(table)) <= SECTORS:
        prev, step = table[-1], 1 << (len(table) - 1)
        nxt = prev.copy()
        nxt[:, :-step] = np.maximum(prev[:, :-step], prev[:, step:])
        table.append(nxt)
    counts = np.array([len(n) for n in nears])
    grp = np.repeat(np.arange(len(pairs)), counts)
    src = np.array([i for i, _ in pairs], dtype=np.int64)[grp]
    orient = np.array([o for _, o in pairs], dtype=np.int64)[grp]
    j = np.concatenate(nears).astype(np.int64)
    dv = dc.centers[j] - dc.centers[src]
    d = np.hypot(dv[:, 0], dv[:, 1])
    rsum = dc.radii[src] + dc.radii[j]
    with np.errstate(invalid="ignore", divide="ignore"):
        half = np.arcsin(np.clip(rsum / np.where(d > 0, d, 1.0), 0.0, 1.0)) + 1e-6
    half = np.where(d > rsum, half, np.pi)
    centre = np.arctan2(dv[:, 1], dv[:, 0]) - orient * (np.pi / 2)
    sector_rad = 2 * np.pi / SECTORS
    first = np.floor((centre - half) / sector_rad).astype(np.int64)
    n_sec = np.minimum(np.floor((centre + half) / sector_rad).astype(np.int64) - first + 1, SECTORS)
    first %= SECTORS
    level = np.floor(np.log2(n_sec)).astype(np.int64)
    stacked = np.stack(table)  # (levels, pairs, 2 * SECTORS)
    top = np.maximum(stacked[level, grp, first], stacked[level, grp, first + n_sec - (1 << level)])
    shortest = np.sqrt(np.maximum(d * d - rsum * rsum, 0.0))
    keep = shortest <= top * (1 + 1e-9) + 1e-9
    cut = np.concatenate([[0], np.cumsum(counts)])
    return [n[keep[cut[k] : cut[k + 1]]] for k, n in enumerate(nears)]


#: The last few worlds prepared, by identity first (hashing a world of 10^5 obstacles costs more
#: than the straight-line query), then by equality (World is frozen and hashable).
_PREPARED: collections.OrderedDict[tuple[int, float], tuple[World, PreparedWorld]] = collections.OrderedDict()
_PREPARED_MAX = 16


def prepare(world: World, safety_radius: float) -> PreparedWorld:
    """The per-world, per-R structures, cached (the last 16 worlds).

    >>> from turnpath_hil.world import Bounds
    >>> prepare(World(Bounds(0, 0, 3, 3)), 0.2) is prepare(World(Bounds(0, 0, 3, 3)), 0.2)
    True
    """
    R = float(safety_radius)
    hit = _PREPARED.get((id(world), R))
    if hit is not None and hit[0] is world:
        _PREPARED.move_to_end((id(world), R))
        return hit[1]
    return _prepare_equal(world, R)


@functools.lru_cache(maxsize=_PREPARED_MAX)
def _prepare_equal(world: World, R: float) -> PreparedWorld:
    pw = PreparedWorld(world, R)
    _PREPARED[(id(world), R)] = (world, pw)
    while len(_PREPARED) > _PREPARED_MAX:
        _PREPARED.popitem(last=False)
    return pw


# Node keys: (pred circle, pred orient, circle, orient) name the leg that arrives at the node;
# pred circle -1 = a leg from the start, circle -2 = a leg into the goal.
Key = tuple[int, int, int, int]


@dataclass(frozen=True, slots=True)
class _Node:
    circle: int
    orient: int
    arrive_angle: float
    arrive_point: Point
    parent: Key | None
    depart_angle: float  # on the parent's circle (unused for start legs)
    depart_point: Point
    g: float


def _search(
    pw: PreparedWorld,
    s: NDArray[np.float64],
    t: NDArray[np.float64],
    first_side: int = 0,
    on_expand: Callable[[_Node, float], None] | None = None,
) -> tuple[dict[Key, _Node], Key] | None:
    """Lazy A* over turning points; returns the nodes and the key of the goal leg, or None.

    Legs are pushed with their exact cost and collision-checked only when taken from the queue
    (lazy evaluation: most candidates never get that far). ``first_side`` = +1/-1 keeps only paths
    that pass their first obstacle on the left (turning clockwise around it) / on the right
    (counter-clockwise): the paper's two lists (§4.5); 0 = both. ``on_expand(node, budget)`` is
    called for every node expanded, with its free turning budget [rad] (measurements only:
    ``bench/planner.py --lazy-count``).
    """
    sp = (float(s[0]), float(s[1]))
    tp = (float(t[0]), float(t[1]))
    nodes: dict[Key, _Node] = {}
    closed: set[Key] = set()
    heap: list[tuple[float, int, Key]] = []
    tie = itertools.count()

    if first_side == 0 and pw.field.segments_clear(s[None, :], t[None, :], pw.R, TOL)[0]:
        # §4.5, Fig. 6: P_s sees P_T, the straight line is optimal.
        key = (-1, 0, -2, 0)
        nodes[key] = _Node(-2, 0, 0.0, tp, None, 0.0, sp, float(np.hypot(*(t - s))))
        return nodes, key

    dc = pw.circles  # built here, on the first query that needs turning points
    j, o, ang, pts, length = pw.point_legs(s, towards=True)
    if first_side:
        # Passing left of the first obstacle = keeping it on the right = turning clockwise (-1).
        keep = o == -first_side
        j, o, ang, pts, length = j[keep], o[keep], ang[keep], pts[keep], length[keep]
    f = length + np.hypot(pts[:, 0] - t[0], pts[:, 1] - t[1])
    # Pending (pushed, not yet taken) legs: key -> (g, parent key, builder of the node).
    pending: dict[Key, tuple[float, Key | None, Callable[[], _Node]]] = {}

    def start_node(k: int) -> _Node:
        ap = (float(pts[k, 0]), float(pts[k, 1]))
        return _Node(int(j[k]), int(o[k]), float(ang[k]), ap, None, 0.0, sp, float(length[k]))

    for k, (jk, ok_, fk, gk) in enumerate(
        zip(j.tolist(), o.tolist(), f.tolist(), length.tolist(), strict=True)
    ):
        key = (-1, 0, jk, ok_)
        pending[key] = (gk, None, functools.partial(start_node, k))
        heapq.heappush(heap, (fk, next(tie), key))

    goal_legs: dict[tuple[int, int], tuple[float, float, Point]] = {}
    gj, go, gang, gpts, glen = pw.point_legs(t, towards=False)
    for k in range(len(gj)):
        goal_legs[(int(gj[k]), int(go[k]))] = (
            float(gang[k]),
            float(glen[k]),
            (float(gpts[k, 0]), float(gpts[k, 1])),
        )
    # Incumbent: the cheapest goal leg found so far, checked eagerly so it is a true upper bound
    # that prunes every candidate with f >= it (branch and bound on top of A*).
    best_goal = math.inf
    # Straight line from each leg's end to the goal, per (circle, winding) of this query.
    to_goal: dict[tuple[int, int], list[float]] = {}

    expansions = 0
    while heap:
        _, _, key = heapq.heappop(heap)
        if key in closed:
            continue
        closed.add(key)
        node = pending.pop(key)[2]()
        nodes[key] = node
        if key[2] == -2:
            log.debug("A*: goal after %d expansions", expansions)
            return nodes, key
        # Lazy collision check of a start leg (legs between circles are checked by out_edges).
        if key[0] < 0 and not pw.field.segment_clear(node.depart_point, node.arrive_point, pw.R, TOL):
            continue
        expansions += 1
        i, oi = node.circle, node.orient
        if i not in pw._free or (i, oi) not in pw._out:
            _prepare_ahead(pw, heap, closed, i, (i, oi))
        budget = pw.arc_budget(i, node.arrive_angle, oi)
        if budget < -ANG_TOL:
            continue
        rho = float(dc.radii[i])
        if on_expand is not None:
            on_expand(node, budget)
        # Leg to the goal (Remark 4.4: the goal is seen from this circle).
        leg = goal_legs.get((i, oi))
        if leg is not None:
            sweep = (
                ccw_delta_float(node.arrive_angle, leg[0])
                if oi > 0
                else ccw_delta_float(leg[0], node.arrive_angle)
            )
            gkey = (i, oi, -2, 0)
            g_goal = node.g + rho * sweep + leg[1]
            if (
                sweep <= budget + ANG_TOL
                and g_goal < best_goal
                and pw.field.segment_clear(leg[2], tp, pw.R, TOL)
            ):
                best_goal = g_goal
                goal_node = _Node(-2, 0, 0.0, tp, key, leg[0], leg[2], g_goal)
                pending[gkey] = (g_goal, key, functools.partial(_given, goal_node))
                heapq.heappush(heap, (g_goal, next(tie), gkey))
        # Legs to further turning points, in floats: a handful per pair, where numpy's per-call
        # cost would dominate (the same IEEE operations in the same order as the array form).
        e = pw.out_edges(i, oi)
        if len(e.target) == 0:
            continue
        target, target_orient, depart, leg_len = e.lists()[:4]
        h_goal = to_goal.get((i, oi))
        if h_goal is None:
            h_goal = to_goal[(i, oi)] = np.hypot(
                e.arrive_point[:, 0] - t[0], e.arrive_point[:, 1] - t[1]
            ).tolist()
        a0, g0, limit = node.arrive_angle, node.g, budget + ANG_TOL
        for k, dep in enumerate(depart):
            sweep = ccw_delta_float(a0, dep) if oi > 0 else ccw_delta_float(dep, a0)
            if not sweep <= limit:
                continue
            gk = g0 + rho * sweep + leg_len[k]
            fk = gk + h_goal[k]
            if not fk < best_goal:
                continue
            nkey = (i, oi, target[k], target_orient[k])
            if nkey in closed:
                continue
            old = pending.get(nkey)
            if old is not None and old[0] <= gk:
                continue
            pending[nkey] = (gk, key, functools.partial(_edge_node, e, k, key, gk))
            heapq.heappush(heap, (fk, next(tie), nkey))
    return None


#: (circle, winding) pairs prepared together when the search reaches an unprepared one.
BATCH = 16


def _prepare_ahead(
    pw: PreparedWorld,
    heap: list[tuple[float, int, Key]],
    closed: set[Key],
    circle: int,
    pair: tuple[int, int],
) -> None:
    """Prepare ``circle``'s free arcs, ``pair``'s legs, and those of the next heap entries, in batches.

    The entries are popped and pushed back unchanged (same priority, same tie number), so the
    search order, and with it the answer, is the same as without the look-ahead; only the
    preparation of the circles and (circle, winding) pairs the search is about to expand is done in
    one vectorised pass each (at most BATCH of each, from at most 4 BATCH entries).
    """
    circles = {circle: None}
    pairs = {pair: None}
    taken: list[Any] = []
    while heap and (len(circles) < BATCH or len(pairs) < BATCH) and len(taken) < 4 * BATCH:
        item = heapq.heappop(heap)
        taken.append(item)
        k = item[2]
        if k[2] >= 0 and k not in closed:
            if len(circles) < BATCH and k[2] not in pw._free:
                circles[k[2]] = None
            if len(pairs) < BATCH and (k[2], k[3]) not in pw._out:
                pairs[(k[2], k[3])] = None
    for item in taken:
        heapq.heappush(heap, item)
    pw.prepare_free_arcs(list(circles))
    pw.prepare_out_edges(list(pairs))


def _given(node: _Node) -> _Node:
    return node


def _edge_node(e: _OutEdges, k: int, parent: Key, g: float) -> _Node:
    target, target_orient, depart, _, arrive = e.lists()
    ax, ay = e.arrive_point[k].tolist()
    dx, dy = e.depart_point[k].tolist()
    return _Node(target[k], target_orient[k], arrive[k], (ax, ay), parent, depart[k], (dx, dy), g)


def _build_path(
    pw: PreparedWorld, found: tuple[dict[Key, _Node], Key], s: Point, t: Point, t0: float
) -> PlannedPath:
    nodes, goal_key = found
    chain: list[_Node] = []
    key: Key | None = goal_key
    while key is not None:
        chain.append(nodes[key])
        key = nodes[key].parent
    chain.reverse()  # circles ..., goal
    segments: list[Segment] = []
    turning: list[Point] = []
    pos = s
    for k, node in enumerate(chain):
        if node.circle == -2:
            break
        segments.append(LineSegment(pos, node.arrive_point))
        turning.append(node.arrive_point)
        nxt = chain[k + 1]
        depart = nxt.depart_angle
        sweep_abs = float(
            ccw_delta(node.arrive_angle, depart) if node.orient > 0 else ccw_delta(depart, node.arrive_angle)
        )
        c = (float(pw.circles.centers[node.circle, 0]), float(pw.circles.centers[node.circle, 1]))
        rho = float(pw.circles.radii[node.circle])
        if sweep_abs * rho > 1e-12:
            arc = ArcSegment(c, rho, node.arrive_angle, node.orient * sweep_abs)
            segments.append(arc)
            pos = arc.end_point
            turning.append(pos)
        else:
            pos = node.arrive_point
    segments.append(LineSegment(pos, t))
    segments = [sg for sg in segments if sg.length > 1e-12]
    # Turning points: distinct, in order.
    tp: list[Point] = []
    for p in turning:
        if not tp or math.hypot(p[0] - tp[-1][0], p[1] - tp[-1][1]) > 1e-12:
            tp.append(p)
    return PlannedPath(
        segments=tuple(segments),
        turning_points=tuple(tp),
        length=float(sum(sg.length for sg in segments)),
        min_clearance=path_clearance(pw, segments, s),
        planning_ms=(time.perf_counter() - t0) * 1e3,
        safety_radius=pw.R,
        start=s,
        goal=t,
    )


def path_clearance(pw: PreparedWorld, segments: list[Segment], start: Point) -> float:
    """Minimum clearance of a path [m]: exact on lines; arcs lie on danger circles at exactly R from
    their own corner (or circle) and, being on free arcs, at >= R from the rest."""
    lines = [sg for sg in segments if isinstance(sg, LineSegment)]
    best = math.inf
    if lines:
        a = np.array([sg.start for sg in lines])
        b = np.array([sg.end for sg in lines])
        best = float(pw.field.segment_clearance(a, b).min())
    if any(isinstance(sg, ArcSegment) for sg in segments):
        best = min(best, pw.R)
    if not segments:
        best = float(pw.field.point_clearance(np.array([start]))[0])
    return best


def _classify_no_path(pw: PreparedWorld, s: Point, t: Point) -> tuple[str, str]:
    free = pw.raw_free_space()
    cs = free_component_of(free, *s)
    ct = free_component_of(free, *t)
    if cs is None or ct is None or cs != ct:
        return "goal_enclosed", "the obstacles and walls enclose the goal: no opening at all"
    return (
        "gap_too_narrow",
        f"every opening towards the goal is narrower than 2R = {2 * pw.R:.3f} m (dangerous gaps, §4.3)",
    )


def _check_endpoints(
    pw: PreparedWorld, s: NDArray[np.float64], t: NDArray[np.float64], t0: float
) -> NoPath | None:
    cl = pw.field.point_clearance(np.stack([s, t]))
    if cl[0] < pw.R - TOL:
        return NoPath(
            "start_blocked",
            f"start ({s[0]:.3f}, {s[1]:.3f}) is {cl[0]:.3f} m from an obstacle or wall, needs {pw.R:.3f} m",
            (time.perf_counter() - t0) * 1e3,
        )
    if cl[1] < pw.R - TOL:
        return NoPath(
            "goal_blocked",
            f"goal ({t[0]:.3f}, {t[1]:.3f}) is {cl[1]:.3f} m from an obstacle or wall, needs {pw.R:.3f} m",
            (time.perf_counter() - t0) * 1e3,
        )
    return None


def _as_point(p: tuple[float, float]) -> Point:
    x, y = float(p[0]), float(p[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"point must be finite, got {p!r}")
    return (x, y)


def plan_path(
    world: World,
    start: tuple[float, float],
    goal: tuple[float, float],
    safety_radius: float,
    prepared: PreparedWorld | None = None,
) -> PlannedPath | NoPath:
    """Shortest G1 path of lines and danger-circle arcs with clearance >= ``safety_radius``.

    ``planning_ms`` includes building the per-world structures when they were not cached (cold);
    pass ``prepared`` (or call twice) to measure a warm query.

    >>> from turnpath_hil.world import Bounds, PolygonObstacle
    >>> w = World(Bounds(0, 0, 4, 4), (PolygonObstacle(((1.5, 1.0), (2.5, 1.0), (2.5, 3.0), (1.5, 3.0))),))
    >>> p = plan_path(w, (0.5, 2.0), (3.5, 2.0), 0.25)
    >>> round(p.length, 4), len(p.turning_points)
    (4.2654, 4)
    """
    t0 = time.perf_counter()
    s, t = _as_point(start), _as_point(goal)
    pw = prepared if prepared is not None else prepare(world, float(safety_radius))
    sa, ta = np.array(s), np.array(t)
    blocked = _check_endpoints(pw, sa, ta, t0)
    if blocked is not None:
        return blocked
    found = _search(pw, sa, ta)
    if found is None:
        reason, detail = _classify_no_path(pw, s, t)
        return NoPath(reason, detail, (time.perf_counter() - t0) * 1e3)
    return _build_path(pw, found, s, t, t0)


@dataclass(frozen=True)
class SidePlans:
    """§4.5: the best path passing its first obstacle on the left and the best passing it on the right."""

    left: PlannedPath | NoPath
    right: PlannedPath | NoPath


def plan_sides(
    world: World, start: tuple[float, float], goal: tuple[float, float], safety_radius: float
) -> SidePlans | None:
    """Both candidate sides of §4.5, or None when P_s sees P_T (no left/right choice applies)."""
    t0 = time.perf_counter()
    s, t = _as_point(start), _as_point(goal)
    pw = prepare(world, float(safety_radius))
    sa, ta = np.array(s), np.array(t)
    if _check_endpoints(pw, sa, ta, t0) is not None:
        return None
    if pw.field.segments_clear(sa[None, :], ta[None, :], pw.R, TOL)[0]:
        return None
    out: list[PlannedPath | NoPath] = []
    for side in (1, -1):
        t1 = time.perf_counter()
        found = _search(pw, sa, ta, first_side=side)
        if found is None:
            out.append(NoPath("gap_too_narrow", "no path on this side", (time.perf_counter() - t1) * 1e3))
        else:
            out.append(_build_path(pw, found, s, t, t1))
    return SidePlans(left=out[0], right=out[1])
