#!/usr/bin/env python3
"""A naive planner that takes the planner's role on the turnpath-hil bus: a straight line to the goal.

Uses only the standard library and ``zenoh`` (no turnpath_hil import): everything it knows about
the bus comes from docs/protocol.md. It asks the world service for the world (the simulator's;
under ``run --sim external`` the launcher's), plans from the robot's latest odometry
pose to each GoalRequest with one line segment, publishes the PathMessage on the robot's path key
(``goal_seq`` echoed, ``seq`` increasing) and its parts on ``P/N/path/part/<k>`` (what
controllers read; :func:`path_parts` splits any path), answers queries on both with the latest
path and declares the planner's liveliness token. It never looks at obstacles except to report the line's
true clearance (and warn when that is below the safety radius): a stand-in to show the protocol,
not a planner to trust.

    turnpath-hil run SCENARIO --planner external --port 7447 &
    python examples/external_planner.py --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import queue
import signal
import threading
import time

import zenoh

log = logging.getLogger("external_planner")

SCHEMA_VERSION = 1
MAX_BYTES = 64 * 1024


def session_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """Loopback endpoints, scouting off: the protocol's safe default."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer" if listen else "client"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    if not listen:  # a client keeps retrying its router instead of failing when started first
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
    return conf


def _number(value: object) -> bool:
    return (
        not isinstance(value, bool)
        and isinstance(value, (int, float))
        and math.isfinite(value)
        and abs(value) <= 1e9
    )


def parse(
    payload: bytes, fields: dict[str, type], optional: frozenset[str] = frozenset(), limit: int = MAX_BYTES
) -> tuple[dict | None, str]:
    """Strict decoding of a flat message: (message, "") or (None, the documented rejection reason)."""
    if len(payload) > limit:
        return None, "too_large"

    def no_constants(name: str) -> float:
        raise OverflowError(name)

    try:
        msg = json.loads(payload, parse_constant=no_constants)
    except OverflowError:
        return None, "not_finite"
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None, "not_json"
    if not isinstance(msg, dict):
        return None, "bad_type"
    if "v" not in msg:
        return None, "missing_field"
    if type(msg["v"]) is not int or msg["v"] != SCHEMA_VERSION:
        return None, "bad_version"
    if set(msg) - {"v", *fields}:
        return None, "unknown_field"
    if set(fields) - optional - set(msg):
        return None, "missing_field"
    for name, kind in fields.items():
        if name not in msg:
            continue
        value = msg[name]
        if kind is int:
            if type(value) is not int:
                return None, "bad_type"
            if not 0 <= value <= 2**53:
                return None, "out_of_range"
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return None, "bad_type"
            if not math.isfinite(value):
                return None, "not_finite"
            if abs(value) > 1e9:
                return None, "out_of_range"
    return msg, ""


GOAL_FIELDS = {"x": float, "y": float, "seq": int}
ODOM_FIELDS = {
    "tick": int,
    "t": float,
    "x": float,
    "y": float,
    "yaw": float,
    "v_m_s": float,
    "w_rad_s": float,
    "left_rad_s": float,
    "right_rad_s": float,
}


# ---- geometry, only to report the straight line's clearance ---------------------------------


def _point_segment(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    n2 = dx * dx + dy * dy
    u = 0.0 if n2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / n2))
    return math.dist(p, (a[0] + u * dx, a[1] + u * dy))


def _cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segments_cross(
    a: tuple[float, float], b: tuple[float, float], c: tuple[float, float], d: tuple[float, float]
) -> bool:
    return _cross(a, b, c) * _cross(a, b, d) < 0 and _cross(c, d, a) * _cross(c, d, b) < 0


def _inside(p: tuple[float, float], polygon: list[tuple[float, float]]) -> bool:
    inside = False
    for (x1, y1), (x2, y2) in zip(polygon, polygon[1:] + polygon[:1], strict=True):
        if (y1 > p[1]) != (y2 > p[1]) and p[0] < x1 + (p[1] - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def line_clearance(world: dict, a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance from segment a-b to the nearest obstacle or wall of a WorldMessage (0 when it touches one)."""
    xmin, ymin, xmax, ymax = world["bounds"]
    best = min(min(p[0] - xmin, xmax - p[0], p[1] - ymin, ymax - p[1]) for p in (a, b))
    for ob in world["obstacles"]:
        if ob["kind"] == "circle":
            best = min(best, _point_segment(tuple(ob["center"]), a, b) - ob["radius"])
            continue
        poly = [tuple(p) for p in ob["points"]]
        edges = list(zip(poly, poly[1:] + poly[:1], strict=True))
        if _inside(a, poly) or any(_segments_cross(a, b, c, d) for c, d in edges):
            return 0.0
        best = min(
            best,
            *(
                min(_point_segment(a, c, d), _point_segment(b, c, d), _point_segment(c, a, b))
                for c, d in edges
            ),
        )
    return max(best, 0.0)


# ---- path parts (docs/protocol.md, "Path parts") ------------------------------------------------

PART_BYTES = 1800  # what one part may hold at most


def _dumps(value: object) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def path_parts(path: dict, budget: int = PART_BYTES) -> list[str]:
    """A PathMessage (a dict without ``v``) as its PathPart payloads: the scalar fields in every
    part, then as many segments, then turning points, as fit ``budget`` bytes."""
    head = {k: v for k, v in path.items() if k not in ("segments", "turning_points")}
    segments, points = path["segments"], path["turning_points"]
    items = [("segments", s) for s in segments] + [("turning_points", t) for t in points]
    runs: list[dict] = []
    i = 0
    while True:
        run = {
            **head,
            "part": len(runs),
            "parts": 0,
            "segment_count": len(segments),
            "first_segment": min(i, len(segments)),
            "segments": [],
            "turning_point_count": len(points),
            "first_turning_point": max(0, i - len(segments)),
            "turning_points": [],
        }
        used = len(_dumps({"v": SCHEMA_VERSION, **run})) + 8  # 8: room for the digits of "parts"
        while i < len(items):
            field, item = items[i]
            cost = len(_dumps(item)) + (1 if run[field] else 0)
            if used + cost > budget:
                break
            run[field].append(item)
            used += cost
            i += 1
        runs.append(run)
        if i >= len(items):
            break
    return [_dumps({"v": SCHEMA_VERSION, **run, "parts": len(runs)}) for run in runs]


# ---- the process -------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--prefix", default="turnpath")
    ap.add_argument("--robot", default="robot")
    ap.add_argument(
        "--start",
        nargs=2,
        type=float,
        default=None,
        metavar=("X", "Y"),
        help="plan from here until odometry arrives (default: the world's start)",
    )
    ap.add_argument("--safety-radius", type=float, default=0.22, help="[m] reported when no world is known")
    ap.add_argument(
        "--world-timeout", type=float, default=1.0, help="wall seconds to wait for the world service"
    )
    ap.add_argument("--log-level", default="WARNING")
    args = ap.parse_args()
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s: %(message)s"
    )
    if not args.listen and not args.connect:
        args.connect = ["tcp/127.0.0.1:7447"]

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    ns = f"{args.prefix}/{args.robot}"
    keys = {"goal": f"{ns}/goal", "odom": f"{ns}/odom", "path": f"{ns}/path"}
    inbox: queue.Queue = queue.Queue(maxsize=256)  # callbacks only enqueue; the loop below does the work
    counters: dict[str, int] = {}
    counters_lock = threading.Lock()
    latest_odom: dict | None = None

    def reject(key: str, reason: str) -> None:
        tag = f"rejected:{key}:{reason}"
        with counters_lock:
            counters[tag] = counters.get(tag, 0) + 1
            first = counters[tag] == 1
        if first:
            log.warning("rejected a message on %s: %s (logged once per kind)", key, reason)

    def snapshot() -> dict[str, int]:
        with counters_lock:
            return dict(counters)

    def enqueue(kind: str, item: object) -> None:
        try:
            inbox.put_nowait((kind, item))
        except queue.Full:  # flooded: drop rather than block Zenoh's callback thread
            log.warning("inbox full: dropped a %s", kind)
            if kind == "query":
                item.drop()  # type: ignore[attr-defined]

    def on_goal(sample: zenoh.Sample) -> None:
        msg, reason = parse(sample.payload.to_bytes(), GOAL_FIELDS, optional=frozenset({"seq"}))
        if msg is None:
            reject(keys["goal"], reason)
        else:
            enqueue("goal", msg)

    def on_odom(sample: zenoh.Sample) -> None:
        nonlocal latest_odom
        msg, reason = parse(sample.payload.to_bytes(), ODOM_FIELDS)
        if msg is None:
            reject(keys["odom"], reason)
        else:
            latest_odom = msg  # a latest-value slot: one reference assignment

    zenoh.init_log_from_env_or("error")
    session = zenoh.open(session_config(args.listen, args.connect))
    try:
        entities = [  # held for the session's life
            session.declare_subscriber(keys["goal"], on_goal),
            session.declare_subscriber(keys["odom"], on_odom),
            session.declare_queryable(keys["path"], lambda q: enqueue("query", q)),
            session.declare_queryable(f"{ns}/path/part/*", lambda q: enqueue("query", q)),
        ]
        publish_path = session.declare_publisher(
            keys["path"],
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        publish_status = session.declare_publisher(
            f"{args.prefix}/planner/status", congestion_control=zenoh.CongestionControl.DROP
        )

        token = session.liveliness().declare_token(f"{args.prefix}/alive/planner")
        world = fetch_world(session, args.prefix, args.world_timeout)

        latest: str | None = None
        latest_parts: list[str] = []
        part_publishers: list[zenoh.Publisher] = []
        seq = plans = 0
        last_ms = 0.0
        next_status = 0.0

        def put_status() -> None:
            nonlocal next_status
            next_status = time.monotonic() + 1.0  # after each plan and once a second
            publish_status.put(
                json.dumps(
                    {
                        "v": SCHEMA_VERSION,
                        "state": "ready",
                        "world": world["name"] if world else "",
                        "plans": plans,
                        "last_planning_ms": last_ms,
                        "counters": snapshot(),
                    }
                )
            )

        while not stop.is_set():
            if time.monotonic() >= next_status:
                put_status()
            try:
                kind, item = inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if kind == "query":
                asked = zenoh.KeyExpr(str(item.key_expr))
                if asked.intersects(zenoh.KeyExpr(keys["path"])):
                    if latest is not None:
                        item.reply(keys["path"], latest)
                else:  # the parts: one reply per part, each on its own key
                    for k, part in enumerate(latest_parts):
                        if asked.intersects(zenoh.KeyExpr(f"{ns}/path/part/{k}")):
                            item.reply(f"{ns}/path/part/{k}", part)
                item.drop()  # the query ends here (no reply before the first plan)
                continue
            if world is None:  # the simulator may have come up after us, or serve no world
                world = fetch_world(session, args.prefix, args.world_timeout)
            began = time.perf_counter()
            if latest_odom is not None:
                start = (float(latest_odom["x"]), float(latest_odom["y"]))
            elif args.start is not None:
                start = (args.start[0], args.start[1])
            elif world is not None:  # the robot's own entry in the world's robots (else the world's start)
                robots = [r for r in world["robots"] if isinstance(r, dict)]
                mine = [r["start"] for r in robots if r.get("name") == args.robot]
                pose = mine[0] if mine else world["start"]
                start = (float(pose["x"]), float(pose["y"]))
            else:
                log.warning("goal %s ignored: no odometry, no --start and no world to start from", item)
                continue
            goal = (float(item["x"]), float(item["y"]))
            clearance = line_clearance(world, start, goal) if world else 0.0
            R = world["safety_radius"] if world else args.safety_radius
            if world and clearance < R:
                log.warning("the straight line passes %.3f m from an obstacle (R = %.3f m)", clearance, R)
            seq += 1
            plans += 1
            last_ms = (time.perf_counter() - began) * 1e3
            path = {
                "seq": seq,
                "goal_seq": item.get("seq", 0),
                "status": "ok",
                "reason": "",
                "start": list(start),
                "goal": list(goal),
                "safety_radius": R,
                "length": math.dist(start, goal),
                "min_clearance": clearance,
                "planning_ms": last_ms,
                "turning_points": [],
                "segments": [{"kind": "line", "start": list(start), "end": list(goal)}],
            }
            latest = _dumps({"v": SCHEMA_VERSION, **path})
            latest_parts = path_parts(path)
            while len(part_publishers) < len(latest_parts):
                part_publishers.append(
                    session.declare_publisher(
                        f"{ns}/path/part/{len(part_publishers)}",
                        congestion_control=zenoh.CongestionControl.BLOCK,
                        reliability=zenoh.Reliability.RELIABLE,
                    )
                )
            for publisher, part in zip(part_publishers, latest_parts, strict=False):
                publisher.put(part)  # the parts first: a controller reads them, run waits on the whole
            publish_path.put(latest)
            put_status()
            log.info("path seq %d: straight line %s -> %s, %.3f m", seq, start, goal, math.dist(start, goal))
        token.undeclare()
        for entity in entities:
            entity.undeclare()
    finally:
        session.close()
    return 0


def fetch_world(session: zenoh.Session, prefix: str, timeout_s: float) -> dict | None:
    """The WorldMessage from ``P/sim/srv/world``, or None when nobody serves one (yet)."""
    for reply in session.get(f"{prefix}/sim/srv/world", timeout=timeout_s):
        if reply.ok is None:
            log.warning("world service: %s", reply.err.payload.to_bytes().decode("utf-8", "replace"))
            return None
        try:
            world = json.loads(reply.ok.payload.to_bytes(), parse_constant=lambda c: float("nan"))
            if world.get("v") != SCHEMA_VERSION:
                raise ValueError(f"schema version {world.get('v')!r}")
            robots = world.get("robots", [])
            world = {k: world[k] for k in ("name", "bounds", "obstacles", "safety_radius", "start")}
            world["robots"] = robots if isinstance(robots, list) else []
            start = (float(world["start"]["x"]), float(world["start"]["y"]))
            line_clearance(world, start, start)  # every obstacle is one this planner can read
        except (ValueError, AttributeError, KeyError, TypeError, IndexError) as exc:
            log.warning("world service sent an unusable world: %s", exc)
            return None
        log.info(
            "world %r: %d obstacles, R = %.3f m",
            world["name"],
            len(world["obstacles"]),
            world["safety_radius"],
        )
        return world
    return None


if __name__ == "__main__":
    raise SystemExit(main())
