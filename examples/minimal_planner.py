#!/usr/bin/env python3
"""The minimal planner of docs/protocol.md ("Minimal planner"): polyline paths that keep the safety
radius R, for every robot of a run, under ``turnpath-hil run SCENARIO --planner external``.

Uses only the standard library and ``zenoh`` (no turnpath_hil import). It learns the robots from
the goals themselves (a subscription to ``P/*/goal``: the key's middle is the robot's namespace),
reads the world from ``P/sim/srv/world``, and answers each goal with the shortest path through a
visibility graph of points around the obstacles, every leg at least R from every obstacle and
wall (docs/protocol.md, "Valid paths": a polyline is valid; the robot turns on the spot at its
corners). ``--straight`` draws the straight line instead, through whatever is in the way: a
planner that the run must fail (check ``path_clearance``).

    turnpath-hil run SCENARIO --planner external --port 7447 &
    python examples/minimal_planner.py --connect tcp/127.0.0.1:7447 --prefix P
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import json
import logging
import math
import queue
import signal
import threading
import time

import zenoh

log = logging.getLogger("minimal_planner")

SCHEMA_VERSION = 1
MARGIN_M = 0.01  # the graph's points keep R + this from the obstacle they go round
AROUND = 16  # points per obstacle corner or circle

Point = tuple[float, float]


def session_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """Loopback endpoints, scouting off: the protocol's safe default."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer" if listen else "client"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


# ---- geometry ----------------------------------------------------------------------------------


def point_segment(p: Point, a: Point, b: Point) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    n2 = dx * dx + dy * dy
    u = 0.0 if n2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / n2))
    return math.dist(p, (a[0] + u * dx, a[1] + u * dy))


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    return _cross(a, b, c) * _cross(a, b, d) < 0 and _cross(c, d, a) * _cross(c, d, b) < 0


def inside(p: Point, polygon: list[Point]) -> bool:
    hit = False
    for (x1, y1), (x2, y2) in zip(polygon, polygon[1:] + polygon[:1], strict=True):
        if (y1 > p[1]) != (y2 > p[1]) and p[0] < x1 + (p[1] - y1) * (x2 - x1) / (y2 - y1):
            hit = not hit
    return hit


class World:
    """A WorldMessage's walls and obstacles, and the distance of a leg to them."""

    def __init__(self, msg: dict) -> None:
        self.name = msg["name"]
        self.bounds = msg["bounds"]
        self.R = float(msg["safety_radius"])
        self.start = (float(msg["start"]["x"]), float(msg["start"]["y"]))
        robots = msg.get("robots", [])  # every robot's start; with one robot, that one whatever its name
        self.starts = {r["name"]: (float(r["start"]["x"]), float(r["start"]["y"])) for r in robots}
        if len(robots) == 1:
            self.start = self.starts[robots[0]["name"]]
        self.circles = [
            (tuple(o["center"]), float(o["radius"])) for o in msg["obstacles"] if o["kind"] == "circle"
        ]
        self.polygons = [[tuple(p) for p in o["points"]] for o in msg["obstacles"] if o["kind"] == "polygon"]

    def clearance(self, a: Point, b: Point) -> float:
        """Distance of the leg a-b to the nearest wall or obstacle (0 when it touches one)."""
        xmin, ymin, xmax, ymax = self.bounds
        best = min(min(p[0] - xmin, xmax - p[0], p[1] - ymin, ymax - p[1]) for p in (a, b))
        for c, radius in self.circles:
            best = min(best, point_segment(c, a, b) - radius)
        for poly in self.polygons:
            edges = list(zip(poly, poly[1:] + poly[:1], strict=True))
            if inside(a, poly) or any(segments_cross(a, b, c, d) for c, d in edges):
                return 0.0
            for c, d in edges:
                best = min(best, point_segment(a, c, d), point_segment(b, c, d), point_segment(c, a, b))
        return max(best, 0.0)

    def waypoints(self) -> list[Point]:
        """Points round every corner and circle at R + MARGIN_M (on a polygon circumscribing the circle)."""
        out: list[Point] = []
        reach = (self.R + MARGIN_M) / math.cos(math.pi / AROUND)
        centres = [(c, radius + reach) for c, radius in self.circles]
        centres += [(p, reach) for poly in self.polygons for p in poly]
        for (cx, cy), rho in centres:
            for k in range(AROUND):
                a = 2 * math.pi * k / AROUND
                p = (cx + rho * math.cos(a), cy + rho * math.sin(a))
                if self.clearance(p, p) >= self.R + 1e-6:
                    out.append(p)
        return out


def shortest_polyline(world: World, start: Point, goal: Point) -> list[Point] | None:
    """Dijkstra over the visibility graph of start, goal and the waypoints; None: no path."""
    nodes = [start, goal, *world.waypoints()]
    R = world.R
    dist = {0: 0.0}
    before: dict[int, int] = {}
    heap = [(0.0, 0)]
    done: set[int] = set()
    while heap:
        d, i = heapq.heappop(heap)
        if i in done:
            continue
        done.add(i)
        if i == 1:
            out = [goal]
            while i != 0:
                i = before[i]
                out.append(nodes[i])
            return out[::-1]
        for j, q in enumerate(nodes):
            if j in done:
                continue
            nd = d + math.dist(nodes[i], q)
            if nd < dist.get(j, math.inf) and world.clearance(nodes[i], q) >= R:
                dist[j], before[j] = nd, i
                heapq.heappush(heap, (nd, j))
    return None


def path_message(world: World, seq: int, goal_seq: int, start: Point, goal: Point, straight: bool) -> dict:
    """The PathMessage answering a goal: a polyline of line segments, or ``no_path``."""
    began = time.perf_counter()
    points = [start, goal] if straight else shortest_polyline(world, start, goal)
    ms = (time.perf_counter() - began) * 1e3
    msg = {"v": SCHEMA_VERSION, "seq": seq, "goal_seq": goal_seq, "start": list(start), "goal": list(goal)}
    msg.update({"safety_radius": world.R, "planning_ms": ms, "turning_points": []})
    if points is None:
        blocked = world.clearance(start, start) < world.R
        reason = (
            "start_blocked"
            if blocked
            else "goal_blocked"
            if world.clearance(goal, goal) < world.R
            else "gap_too_narrow"
        )
        msg.update(
            {"status": "no_path", "reason": reason, "length": 0.0, "min_clearance": 0.0, "segments": []}
        )
        return msg
    legs = list(itertools.pairwise(points))
    msg.update(
        {
            "status": "ok",
            "reason": "",
            "length": sum(math.dist(a, b) for a, b in legs),
            "min_clearance": min((world.clearance(a, b) for a, b in legs), default=0.0),
            "segments": [{"kind": "line", "start": list(a), "end": list(b)} for a, b in legs],
        }
    )
    return msg


PART_BYTES = 1800  # what one PathPart may hold at most (docs/protocol.md, "Path parts")


def path_parts(msg: dict) -> list[str]:
    """The PathMessage ``msg`` as its PathPart payloads, in order: every scalar field in each part,
    then as many segments as fit :data:`PART_BYTES` (this planner makes no turning points)."""
    head = {k: v for k, v in msg.items() if k not in ("segments", "turning_points")}
    segments = msg["segments"]
    runs: list[dict] = []
    i = 0
    while True:
        run = {**head, "part": len(runs), "parts": 0, "segment_count": len(segments),
               "first_segment": i, "segments": [], "turning_point_count": 0,
               "first_turning_point": 0, "turning_points": []}
        used = len(json.dumps(run)) + 8  # 8: room for the digits of "parts"
        while i < len(segments):
            cost = len(json.dumps(segments[i])) + 2  # 2: the ", " before it
            if used + cost > PART_BYTES and run["segments"]:
                break
            used += cost
            run["segments"].append(segments[i])
            i += 1
        runs.append(run)
        if i >= len(segments):
            break
    return [json.dumps({**run, "parts": len(runs)}) for run in runs]


# ---- the process -------------------------------------------------------------------------------


def fetch_world(session: zenoh.Session, prefix: str, stop: threading.Event) -> World:
    """The WorldMessage from ``P/sim/srv/world``, asked again each second until it comes."""
    while not stop.is_set():
        for reply in session.get(f"{prefix}/sim/srv/world", timeout=1.0):
            if reply.ok is not None:
                world = World(json.loads(reply.ok.payload.to_bytes()))
                log.info("world %r: R = %.3f m", world.name, world.R)
                return world
        stop.wait(1.0)
    raise SystemExit(0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--prefix", default="turnpath")
    ap.add_argument("--robot", default=None, help="ignored: the robots are learnt from their goals")
    ap.add_argument("--straight", action="store_true", help="the straight line, through obstacles")
    ap.add_argument("--log-level", default="WARNING")
    args = ap.parse_args()
    logging.basicConfig(level=args.log_level.upper(), format="%(name)s %(levelname)s: %(message)s")
    if not args.listen and not args.connect:
        args.connect = ["tcp/127.0.0.1:7447"]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    P = args.prefix
    inbox: queue.Queue = queue.Queue(maxsize=256)  # callbacks only enqueue; the loop below does the work
    poses: dict[str, Point] = {}  # each robot's latest odometry position (a latest-value slot)

    def robot_of(key: object) -> str:
        return str(key)[len(P) + 1 :].split("/", 1)[0]  # P/N/goal, P/N/path/part/K -> N

    def on_goal(sample: zenoh.Sample) -> None:
        try:
            goal = json.loads(sample.payload.to_bytes())
            inbox.put_nowait(
                ("goal", robot_of(sample.key_expr), (float(goal["x"]), float(goal["y"])), goal.get("seq", 0))
            )
        except (ValueError, KeyError, TypeError, queue.Full):
            log.warning("goal on %s ignored", sample.key_expr)

    def on_odom(sample: zenoh.Sample) -> None:
        try:
            odom = json.loads(sample.payload.to_bytes())
            poses[robot_of(sample.key_expr)] = (float(odom["x"]), float(odom["y"]))
        except (ValueError, KeyError, TypeError):
            pass

    def on_path_query(query: zenoh.Query) -> None:
        try:
            inbox.put_nowait(("query", robot_of(query.key_expr), query, 0))
        except queue.Full:
            query.drop()

    session = zenoh.open(session_config(args.listen, args.connect))
    try:
        entities = [
            session.declare_subscriber(f"{P}/*/goal", on_goal),
            session.declare_subscriber(f"{P}/*/odom", on_odom),
            session.declare_queryable(f"{P}/*/path", on_path_query),
            session.declare_queryable(f"{P}/*/path/part/*", on_path_query),
        ]
        world = fetch_world(session, P, stop)
        token = session.liveliness().declare_token(f"{P}/alive/planner")
        latest: dict[str, str] = {}
        parts: dict[str, list[str]] = {}
        publishers: dict[str, zenoh.Publisher] = {}
        seq = int(time.time() * 1e6)  # increases across restarts too
        while not stop.is_set():
            try:
                kind, robot, item, goal_seq = inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if kind == "query":
                if robot in latest and "/path/part/" in str(item.key_expr):
                    asked = zenoh.KeyExpr(str(item.key_expr))
                    for k, part in enumerate(parts[robot]):  # one reply per part, each on its own key
                        if asked.intersects(zenoh.KeyExpr(f"{P}/{robot}/path/part/{k}")):
                            item.reply(f"{P}/{robot}/path/part/{k}", part)
                elif robot in latest:
                    item.reply(f"{P}/{robot}/path", latest[robot])
                item.drop()  # answered from this thread: end the query now
                continue
            # no odometry yet (paused until the path is out): the robot's start in the world
            start = poses.get(robot) or world.starts.get(robot, world.start)
            seq += 1
            msg = path_message(world, seq, goal_seq, start, item, args.straight)
            latest[robot], parts[robot] = json.dumps(msg), path_parts(msg)
            for k, part in enumerate(parts[robot]):  # the parts first (controllers read them), then whole
                key = f"{P}/{robot}/path/part/{k}"
                session.put(key, part, congestion_control=zenoh.CongestionControl.BLOCK)
            if robot not in publishers:
                publishers[robot] = session.declare_publisher(
                    f"{P}/{robot}/path", congestion_control=zenoh.CongestionControl.BLOCK
                )
            publishers[robot].put(latest[robot])
            log.info("path %d for %r: %s", seq, robot, latest[robot][:200])
        token.undeclare()
        for entity in entities:
            entity.undeclare()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
