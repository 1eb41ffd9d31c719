"""Exact reference planner: a plain tangent visibility graph with Dijkstra. Slow, simple, independent.

It shares only the result types with the turning-point planner. Obstacles are the raw ones (no
merging for collision checks, no cones, no lazy evaluation, no caching): every common tangent of
every pair of danger circles is a candidate edge and is checked with shapely (GEOS) distances against
the raw obstacles; arcs between consecutive tangent points on a circle are checked with an exact
arc-to-segment distance. The whole graph is built, then Dijkstra runs on it. Used by tests and the
benchmark to measure the turning-point planner.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import shapely
from shapely.geometry import LineString, Point, Polygon

from turnpath_hil.planner.path import ArcSegment, LineSegment, NoPath, PlannedPath, Segment
from turnpath_hil.world import CircleObstacle, World

__all__ = ["plan_reference"]

TOL = 1e-9
Pt = tuple[float, float]


@dataclass(frozen=True)
class _Circle:
    cx: float
    cy: float
    r: float


def _convex_vertices(poly: Polygon) -> list[Pt]:
    """Convex corners of a (possibly holed) polygon, by the side of the interior at each vertex."""
    out = []
    for ring in [poly.exterior, *poly.interiors]:
        pts = list(ring.coords)[:-1]
        n = len(pts)
        for k in range(n):
            p0, p1, p2 = pts[k - 1], pts[k], pts[(k + 1) % n]
            # A vertex is convex when the obstacle material fills less than half a disc around it:
            # probe a small disc around the vertex.
            cross = (p1[0] - p0[0]) * (p2[1] - p1[1]) - (p1[1] - p0[1]) * (p2[0] - p1[0])
            if abs(cross) < 1e-14:
                continue
            bis_x = (p0[0] + p2[0]) / 2 - p1[0]
            bis_y = (p0[1] + p2[1]) / 2 - p1[1]
            nb = math.hypot(bis_x, bis_y)
            if nb == 0:
                continue
            eps = 1e-7 * max(1.0, math.hypot(p1[0], p1[1]))
            probe = Point(p1[0] + eps * bis_x / nb, p1[1] + eps * bis_y / nb)
            inside = poly.covers(probe)
            # The bisector towards the chord midpoint points into the material exactly at convex corners.
            if inside:
                out.append((p1[0], p1[1]))
    return out


def _tangents(c1: _Circle, o1: int, c2: _Circle, o2: int) -> tuple[Pt, Pt] | None:
    """Directed tangent leaving c1 with orientation o1 (+1 CCW), arriving on c2 with o2."""
    dx, dy = c2.cx - c1.cx, c2.cy - c1.cy
    d = math.hypot(dx, dy)
    s1, s2 = o1 * c1.r, o2 * c2.r
    if d <= abs(s2 - s1) - 1e-12 or d == 0:
        return None
    # Unit normal n with n·(c2 - c1) = s2 - s1 and the direction of travel (n rotated by -90°)
    # pointing from c1 towards c2.
    base = math.atan2(dy, dx)
    delta = math.acos(max(-1.0, min(1.0, (s2 - s1) / d)))
    nx, ny = math.cos(base + delta), math.sin(base + delta)
    return (c1.cx - s1 * nx, c1.cy - s1 * ny), (c2.cx - s2 * nx, c2.cy - s2 * ny)


class _Checker:
    def __init__(self, world: World, R: float) -> None:
        self.R = R
        self.b = world.bounds
        self.polys = [Polygon(o.points) for o in world.obstacles if not isinstance(o, CircleObstacle)]
        self.polys = [p if p.is_valid else shapely.make_valid(p) for p in self.polys]
        self.edges: list[tuple[Pt, Pt]] = []
        for o in world.obstacles:
            if not isinstance(o, CircleObstacle):
                pts = list(o.points)
                self.edges += [(pts[k], pts[(k + 1) % len(pts)]) for k in range(len(pts))]
        self.discs = [
            (o.center[0], o.center[1], o.radius) for o in world.obstacles if isinstance(o, CircleObstacle)
        ]
        self.tree = shapely.STRtree(self.polys) if self.polys else None

    def _near_polygon(self, geom: shapely.Geometry) -> bool:
        """True when some raw polygon is closer than R - TOL to ``geom`` (STRtree + GEOS distance)."""
        if self.tree is None:
            return False
        return len(self.tree.query(geom, predicate="dwithin", distance=(self.R - TOL) * (1 - 1e-12))) > 0

    def _near_disc(self, a: Pt, b: Pt) -> bool:
        return any(_pt_seg((cx, cy), a, b) - r < self.R - TOL for cx, cy, r in self.discs)

    def _inside_walls(self, p: Pt) -> bool:
        bd = self.b
        return min(p[0] - bd.xmin, bd.xmax - p[0], p[1] - bd.ymin, bd.ymax - p[1]) >= self.R - TOL

    def point_ok(self, p: Pt) -> bool:
        return self._inside_walls(p) and not self._near_disc(p, p) and not self._near_polygon(Point(p))

    def point_clearance(self, p: Pt) -> float:
        b = self.b
        best = min(p[0] - b.xmin, b.xmax - p[0], p[1] - b.ymin, b.ymax - p[1])
        q = Point(p)
        for poly in self.polys:
            best = min(best, poly.distance(q))
        for cx, cy, r in self.discs:
            best = min(best, max(0.0, math.hypot(p[0] - cx, p[1] - cy) - r))
        return best

    def line_clearance(self, a: Pt, b: Pt) -> float:
        bd = self.b
        best = min(min(p[0] - bd.xmin, bd.xmax - p[0], p[1] - bd.ymin, bd.ymax - p[1]) for p in (a, b))
        line = LineString([a, b]) if a != b else Point(a)
        for poly in self.polys:
            best = min(best, poly.distance(line))
        for cx, cy, r in self.discs:
            best = min(best, max(0.0, _pt_seg((cx, cy), a, b) - r))
        return best

    def line_ok(self, a: Pt, b: Pt) -> bool:
        if not (self._inside_walls(a) and self._inside_walls(b)) or self._near_disc(a, b):
            return False
        return not self._near_polygon(LineString([a, b]) if a != b else Point(a))

    def arc_clearance(self, c: Pt, rho: float, a0: float, sweep: float) -> float:
        """Exact minimum distance from the arc to obstacles and walls."""
        lo, span = (a0, sweep) if sweep >= 0 else (a0 + sweep, -sweep)
        best = math.inf
        bd = self.b
        # Walls: extremes of x and y over the arc.
        cand = [lo, lo + span] + [k * math.pi / 2 for k in range(-8, 9) if _in_arc(k * math.pi / 2, lo, span)]
        for ang in cand:
            x, y = c[0] + rho * math.cos(ang), c[1] + rho * math.sin(ang)
            best = min(best, x - bd.xmin, bd.xmax - x, y - bd.ymin, bd.ymax - y)
        for p, q in self.edges:
            best = min(best, _arc_seg(c, rho, lo, span, p, q))
        for cx, cy, r in self.discs:
            best = min(best, max(0.0, _pt_arc((cx, cy), c, rho, lo, span) - r))
        # An arc wholly inside a polygon would cross no edge: probe its middle.
        mid = lo + span / 2
        m = Point(c[0] + rho * math.cos(mid), c[1] + rho * math.sin(mid))
        if any(poly.covers(m) for poly in self.polys):
            best = 0.0
        return best


def _pt_seg(p: Pt, a: Pt, b: Pt) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    L2 = ax * ax + ay * ay
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / L2))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)


def _in_arc(ang: float, lo: float, span: float) -> bool:
    return (ang - lo) % (2 * math.pi) <= span + 1e-12


def _pt_arc(p: Pt, c: Pt, rho: float, lo: float, span: float) -> float:
    ang = math.atan2(p[1] - c[1], p[0] - c[0])
    if _in_arc(ang, lo, span) and (p[0], p[1]) != c:
        return abs(math.hypot(p[0] - c[0], p[1] - c[1]) - rho)
    ends = [(c[0] + rho * math.cos(a), c[1] + rho * math.sin(a)) for a in (lo, lo + span)]
    return min(math.hypot(p[0] - e[0], p[1] - e[1]) for e in ends)


def _arc_seg(c: Pt, rho: float, lo: float, span: float, a: Pt, b: Pt) -> float:
    """Minimum distance between an arc and a segment: critical points are the ends, the crossings,
    and the arc point on the normal from the centre to the segment's line."""
    best = min(_pt_arc(a, c, rho, lo, span), _pt_arc(b, c, rho, lo, span))
    for ang in (lo, lo + span):
        best = min(best, _pt_seg((c[0] + rho * math.cos(ang), c[1] + rho * math.sin(ang)), a, b))
    ux, uy = b[0] - a[0], b[1] - a[1]
    L = math.hypot(ux, uy)
    if L == 0:
        return best
    ux, uy = ux / L, uy / L
    t = (c[0] - a[0]) * ux + (c[1] - a[1]) * uy
    fx, fy = a[0] + t * ux, a[1] + t * uy  # foot of the centre on the line
    dperp = math.hypot(fx - c[0], fy - c[1])
    if 0 <= t <= L and dperp > 0:
        # The two arc points on the normal from the centre to the line, paired with the foot.
        ang = math.atan2(fy - c[1], fx - c[0])
        if _in_arc(ang, lo, span):
            best = min(best, abs(dperp - rho))
        if _in_arc(ang + math.pi, lo, span):
            best = min(best, dperp + rho)
    if dperp <= rho:  # line crosses the circle
        h = math.sqrt(max(0.0, rho * rho - dperp * dperp))
        for tt in (t - h, t + h):
            if 0 <= tt <= L:
                px, py = a[0] + tt * ux, a[1] + tt * uy
                if _in_arc(math.atan2(py - c[1], px - c[0]), lo, span):
                    return 0.0
    return best


def plan_reference(
    world: World, start: tuple[float, float], goal: tuple[float, float], safety_radius: float
) -> PlannedPath | NoPath:
    """Shortest path with clearance >= R on the full tangent visibility graph (Dijkstra).

    >>> from turnpath_hil.world import Bounds, PolygonObstacle
    >>> w = World(Bounds(0, 0, 4, 4), (PolygonObstacle(((1.5, 1.0), (2.5, 1.0), (2.5, 3.0), (1.5, 3.0))),))
    >>> round(plan_reference(w, (0.5, 2.0), (3.5, 2.0), 0.25).length, 4)
    4.2654
    """
    t0 = time.perf_counter()
    R = float(safety_radius)
    s = (float(start[0]), float(start[1]))
    t = (float(goal[0]), float(goal[1]))
    chk = _Checker(world, R)
    if not chk.point_ok(s):
        return NoPath("start_blocked", "start closer than R to an obstacle or wall", _ms(t0))
    if not chk.point_ok(t):
        return NoPath("goal_blocked", "goal closer than R to an obstacle or wall", _ms(t0))
    # Danger circles: convex corners of the union of the polygons, and the circle obstacles.
    union = shapely.unary_union(chk.polys) if chk.polys else None
    parts = [] if union is None else (list(union.geoms) if hasattr(union, "geoms") else [union])
    circles = [
        _Circle(x, y, R) for poly in parts if isinstance(poly, Polygon) for x, y in _convex_vertices(poly)
    ]
    circles += [_Circle(cx, cy, r + R) for cx, cy, r in chk.discs]
    # Graph nodes: 0 = start, 1 = goal, then tangent points (circle, orient, angle).
    pos: list[Pt] = [s, t]
    on: list[tuple[int, int, float] | None] = [None, None]
    adj: dict[int, list[tuple[int, float, Segment]]] = {0: [], 1: []}

    def add_node(p: Pt, ci: int, o: int) -> int:
        c = circles[ci]
        pos.append(p)
        on.append((ci, o, math.atan2(p[1] - c.cy, p[0] - c.cx)))
        adj[len(pos) - 1] = []
        return len(pos) - 1

    def add_line(u: int, v: int) -> None:
        if chk.line_ok(pos[u], pos[v]):
            seg = LineSegment(pos[u], pos[v])
            adj[u].append((v, seg.length, seg))

    add_line(0, 1)
    point_c = {0: _Circle(*s, 0.0), 1: _Circle(*t, 0.0)}
    for ci, c in enumerate(circles):
        for o in (1, -1):
            tg = _tangents(point_c[0], 1, c, o)
            if tg is not None:
                add_line(0, add_node(tg[1], ci, o))
            tg = _tangents(c, o, point_c[1], 1)
            if tg is not None:
                n = add_node(tg[0], ci, o)
                add_line(n, 1)
    for ci, c1 in enumerate(circles):
        for cj, c2 in enumerate(circles):
            if ci == cj:
                continue
            for o1 in (1, -1):
                for o2 in (1, -1):
                    tg = _tangents(c1, o1, c2, o2)
                    if tg is None or not chk.point_ok(tg[0]) or not chk.point_ok(tg[1]):
                        continue
                    if chk.line_ok(tg[0], tg[1]):
                        u, v = add_node(tg[0], ci, o1), add_node(tg[1], cj, o2)
                        seg: Segment = LineSegment(tg[0], tg[1])
                        adj[u].append((v, seg.length, seg))
    # Arcs: consecutive nodes of one circle and orientation, in the direction of travel.
    by_ring: dict[tuple[int, int], list[int]] = {}
    for n, info in enumerate(on):
        if info is not None:
            by_ring.setdefault((info[0], info[1]), []).append(n)
    for (ci, o), members in by_ring.items():
        c = circles[ci]
        # ignore: members are nodes on a circle, whose on[n] is never None (only the start's and goal's are)
        members.sort(key=lambda n: on[n][2] % (2 * math.pi))  # type: ignore[index]
        k = len(members)
        for idx in range(k):
            u = members[idx]
            v = members[(idx + o) % k]
            if u == v:
                continue
            au, av = on[u][2], on[v][2]  # type: ignore[index]  # nodes on a circle, as above
            span = (o * (av - au)) % (2 * math.pi)
            if span < 1e-12:
                arc_len, seg = 0.0, ArcSegment((c.cx, c.cy), c.r, au, 0.0)
            else:
                if chk.arc_clearance((c.cx, c.cy), c.r, au, o * span) < R - TOL:
                    continue
                seg = ArcSegment((c.cx, c.cy), c.r, au, o * span)
                arc_len = seg.length
            adj[u].append((v, arc_len, seg))
    # Dijkstra.
    dist = {0: 0.0}
    prev: dict[int, tuple[int, Segment]] = {}
    heap = [(0.0, 0)]
    done: set[int] = set()
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        done.add(u)
        if u == 1:
            break
        for v, w, seg in adj[u]:
            nd = d + w
            if nd < dist.get(v, math.inf) - 1e-15:
                dist[v] = nd
                prev[v] = (u, seg)
                heapq.heappush(heap, (nd, v))
    if 1 not in done:
        return NoPath("gap_too_narrow", "reference: goal not reachable on the tangent graph", _ms(t0))
    segs: list[Segment] = []
    n = 1
    while n != 0:
        n, seg = prev[n]
        segs.append(seg)
    segs.reverse()
    segs = [sg for sg in segs if sg.length > 1e-12]
    clear = min(
        [chk.line_clearance(sg.start, sg.end) for sg in segs if isinstance(sg, LineSegment)]
        + [
            chk.arc_clearance(sg.center, sg.radius, sg.start_angle, sg.sweep)
            for sg in segs
            if isinstance(sg, ArcSegment)
        ]
        or [chk.point_clearance(s)]
    )
    tps = tuple(sg.start_point for sg in segs[1:])
    return PlannedPath(
        segments=tuple(segs),
        turning_points=tps,
        length=float(sum(sg.length for sg in segs)),
        min_clearance=clear,
        planning_ms=_ms(t0),
        safety_radius=R,
        start=s,
        goal=t,
    )


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
