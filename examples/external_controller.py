#!/usr/bin/env python3
"""A small pure-pursuit controller that takes the controller's role on the turnpath-hil bus.

Uses only the standard library and ``zenoh`` (no turnpath_hil import): everything it knows about
the bus comes from docs/protocol.md. It follows the planner's path (its parts on
``P/N/path/part/*`` joined, the line/arc segments sampled into a polyline) with pure pursuit,
turns on the spot when the path is behind it, slows down to stop on the goal, and answers every
odometry sample with one ``cmd/wheels`` carrying the same tick, which is what the simulator's
lockstep mode waits for; in realtime mode the simulator applies whichever command is newest, so
the same code works there too. Every message it reads or sends fits 3 KiB (docs/protocol.md,
"Embedded clients").

    turnpath-hil run scenarios/paper/fig9a.yaml --controller external
    # it prints: waiting for external controller of 'robot': connect to ENDPOINT, prefix 'P' ...
    python examples/external_controller.py --connect ENDPOINT --prefix P

The robot's wheel radius, separation and limits come from the simulator's robot service
``P/N/srv/robot`` (docs/protocol.md, "Minimal controller"), unless ``--urdf`` or the ``--wheel-*``
flags say otherwise. Flags to see how ``run`` judges a controller that misbehaves (the verdict
comes from ground truth, whatever the controller says): ``--stop-after TICK`` stops driving at
that tick, ``--claim-done`` then says "done" anyway, ``--no-status`` publishes no ControllerStatus
at all, ``--no-token`` never declares the liveliness token, ``--connect-delay S`` waits before
connecting. ``--max-message-bytes 4096 --report`` makes it a constrained client: it refuses any
message over 4096 bytes (zenoh-pico's default reassembly buffer), prints the largest message per
key at exit and exits 3 if it refused one (tests/bus/test_constrained_client.py).

Pure pursuit (Coulter 1992): steer on the circle through the robot, tangent to its heading, that
meets the path one lookahead distance ``L`` ahead: curvature ``κ = 2 y / L²`` with ``y`` the lateral
offset of that point in the robot frame. ``(v, w = v κ)`` becomes wheel speeds by the seed paper's
§2 kinematics: ``φ̇_L = (v − w a) / r``, ``φ̇_R = (v + w a) / r`` (``2a`` the wheel separation).
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import queue
import signal
import threading
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import zenoh

log = logging.getLogger("external_controller")

SCHEMA_VERSION = 1
ODOM_FIELDS = ("tick", "t", "x", "y", "yaw", "v_m_s", "w_rad_s", "left_rad_s", "right_rad_s")
TRUTH_FIELDS = ("tick", "t", "x", "y", "yaw", "vx", "vy", "w_rad_s")


# ---- bus ---------------------------------------------------------------------------------------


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


def parse_message(payload: bytes, fields: tuple[str, ...]) -> dict | None:
    """A version-1 object with exactly ``fields`` (and ``v``): ``tick`` an int, the rest finite numbers."""
    try:
        msg = json.loads(payload, parse_constant=lambda c: float("nan"))
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(msg, dict) or msg.get("v") != SCHEMA_VERSION or set(msg) != {"v", *fields}:
        return None
    if type(msg["tick"]) is not int or not 0 <= msg["tick"] <= 2**53:
        return None
    if not all(_number(msg[k]) for k in fields if k != "tick"):
        return None
    return msg


# ---- the path as a polyline --------------------------------------------------------------------


@dataclass(frozen=True)
class Polyline:
    """The path sampled every few millimetres: points, arc length at each, and the segment they came from."""

    seq: int
    points: list[tuple[float, float]]
    s: list[float]  # [m] arc length from the path's start
    segment: list[int]  # index of the path segment each point lies on
    kinds: list[str]  # "line" or "arc", per path segment

    @property
    def length(self) -> float:
        return self.s[-1]

    @property
    def goal(self) -> tuple[float, float]:
        return self.points[-1]


def _point(value: object) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2 or not all(_number(c) for c in value):
        raise ValueError(f"not a point: {value!r}")
    return (float(value[0]), float(value[1]))


def sample_path(msg: dict, step_m: float = 0.005) -> Polyline | None:
    """The polyline of a PathMessage's ``segments`` (lines and arcs), or None when it has none."""
    points: list[tuple[float, float]] = []
    segment: list[int] = []
    kinds: list[str] = []
    for i, seg in enumerate(msg["segments"]):
        if seg.get("kind") == "line":
            a, b = _point(seg["start"]), _point(seg["end"])
            n = max(1, math.ceil(math.dist(a, b) / step_m))
            piece = [(a[0] + (b[0] - a[0]) * j / n, a[1] + (b[1] - a[1]) * j / n) for j in range(n + 1)]
        elif seg.get("kind") == "arc":
            (cx, cy), r = _point(seg["center"]), float(seg["radius"])
            a0, sweep = float(seg["start_angle"]), float(seg["sweep"])
            n = max(1, math.ceil(abs(sweep) * r / step_m))
            piece = [
                (cx + r * math.cos(a0 + sweep * j / n), cy + r * math.sin(a0 + sweep * j / n))
                for j in range(n + 1)
            ]
        else:
            raise ValueError(f"segment {i}: unknown kind {seg.get('kind')!r}")
        kinds.append(seg["kind"])
        if points and math.dist(points[-1], piece[0]) < 1e-9:
            piece = piece[1:]  # segments are chained: do not repeat the joint
        points.extend(piece)
        segment.extend([i] * len(piece))
    if not points:
        return None
    s = [0.0]
    for a, b in itertools.pairwise(points):
        s.append(s[-1] + math.dist(a, b))
    return Polyline(int(msg["seq"]), points, s, segment, kinds)


#: Fields every part of one path repeats (docs/protocol.md, "Path parts").
PART_HEADER = ("goal_seq", "status", "reason", "start", "goal", "parts", "segment_count")


def parse_part(payload: bytes) -> dict | None:
    """Enough of a PathPart to assemble it: version 1, int ``seq``/``part``/``parts``/``first_segment``/
    ``segment_count`` with ``0 <= part < parts``, ``status`` and a ``segments`` list."""
    try:
        msg = json.loads(payload, parse_constant=lambda c: float("nan"))
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(msg, dict) or msg.get("v") != SCHEMA_VERSION:
        return None
    counts = ("seq", "part", "parts", "first_segment", "segment_count")
    if not all(type(msg.get(k)) is int and 0 <= msg[k] <= 2**53 for k in counts):
        return None
    if msg["part"] >= msg["parts"] or msg.get("status") not in ("ok", "no_path"):
        return None
    if not isinstance(msg.get("segments"), list) or not all(k in msg for k in PART_HEADER):
        return None
    return msg


class PathParts:
    """Joins path parts into a path, by the rule of docs/protocol.md, "Path parts": parts of a seq
    at or below the one held are old; a higher seq starts a new assembly (dropping the older
    one); the path is complete when parts ``0 .. parts-1`` are in and their segment runs tile
    ``0 .. segment_count-1``."""

    def __init__(self) -> None:
        self.held_seq = -1
        self.seq = -1  # being assembled; -1: none
        self.parts: dict[int, dict] = {}

    def offer(self, part: dict) -> dict | None:
        """The whole path (``seq``, ``status``, ``segments``) when ``part`` completes it, else None;
        ValueError for a part that does not fit the others."""
        seq = part["seq"]
        if seq <= self.held_seq or seq < self.seq:
            return None
        if seq > self.seq:
            self.seq, self.parts = seq, {}
        first = next(iter(self.parts.values()), part)
        if any(part[k] != first[k] for k in PART_HEADER):
            raise ValueError(f"path seq {seq}: part {part['part']} disagrees with the others")
        self.parts.setdefault(part["part"], part)
        if len(self.parts) < part["parts"]:
            return None
        ordered = [self.parts[k] for k in range(part["parts"])]
        self.seq, self.parts = -1, {}
        segments: list = []
        for p in ordered:
            if p["first_segment"] != len(segments):
                raise ValueError(f"path seq {seq}: part {p['part']} leaves a gap or overlaps")
            segments.extend(p["segments"])
        if len(segments) != first["segment_count"]:
            raise ValueError(f"path seq {seq}: {len(segments)} segments, not {first['segment_count']}")
        self.held_seq = seq
        return {"seq": seq, "status": first["status"], "segments": segments}


# ---- the controller (pure: state in, command and state out) ---------------------------------


@dataclass(frozen=True)
class Params:
    wheel_radius_m: float = 0.033  # r
    wheel_separation_m: float = 0.16  # 2a
    max_wheel_speed_rad_s: float = 10.0
    cruise_speed_m_s: float = 0.25
    lookahead_m: float = 0.12
    accel_m_s2: float = 0.5  # speed ramp up and down
    max_lateral_accel_m_s2: float = 0.3  # v² κ: slows down on tight arcs
    turn_rate_rad_s: float = 1.5  # turning on the spot
    align_enter_rad: float = 1.0  # turn on the spot when the lookahead point is this far off the heading
    align_exit_rad: float = 0.15
    goal_tolerance_m: float = 0.004
    creep_speed_m_s: float = 0.01  # so the braking profile really reaches the goal


@dataclass
class Tracker:
    """Everything the controller remembers between ticks."""

    path: Polyline | None = None
    index: int = 0  # the polyline point closest to the robot (progress only moves forward)
    speed_m_s: float = 0.0
    located: bool = False  # the first search after a new path looks at all of it
    aligning: bool = False
    done: bool = False

    def follow(self, path: Polyline | None) -> None:
        self.path, self.index, self.located, self.aligning, self.done = path, 0, False, False, False


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _closest(path: Polyline, x: float, y: float, start: int, window_m: float) -> int:
    """Index of the polyline point nearest (x, y), searched forward from ``start`` over ``window_m``."""
    best, best_d = start, math.inf
    i = start
    while i < len(path.points) and path.s[i] - path.s[start] <= window_m:
        d = (path.points[i][0] - x) ** 2 + (path.points[i][1] - y) ** 2
        if d < best_d:
            best, best_d = i, d
        i += 1
    return best


def _tangent(path: Polyline, i: int) -> tuple[float, float]:
    j, k = (i, i + 1) if i + 1 < len(path.points) else (i - 1, i)
    if j < 0:
        return (1.0, 0.0)
    dx, dy = path.points[k][0] - path.points[j][0], path.points[k][1] - path.points[j][1]
    n = math.hypot(dx, dy) or 1.0
    return (dx / n, dy / n)


def _lookahead_point(path: Polyline, i: int, distance_m: float) -> tuple[float, float]:
    """The path point ``distance_m`` along the path past point ``i`` (past the goal: on its tangent)."""
    target = path.s[i] + distance_m
    j = i
    while j < len(path.points) and path.s[j] < target:
        j += 1
    if j < len(path.points):
        return path.points[j]
    tx, ty = _tangent(path, len(path.points) - 1)
    beyond = target - path.length
    return (path.goal[0] + tx * beyond, path.goal[1] + ty * beyond)


def control(tr: Tracker, x: float, y: float, yaw: float, dt: float, p: Params) -> tuple[float, float, dict]:
    """One tick: the robot pose in, (v [m/s], w [rad/s]) and the status fields out."""
    if tr.path is None:
        tr.speed_m_s = 0.0
        return (
            0.0,
            0.0,
            {
                "mode": "idle",
                "segment_index": -1,
                "cross_track_m": 0.0,
                "heading_error_rad": 0.0,
                "distance_to_goal_m": -1.0,
            },
        )
    path = tr.path
    tr.index = _closest(path, x, y, tr.index, 4 * p.lookahead_m if tr.located else path.length)
    tr.located = True
    cx, cy = path.points[tr.index]
    tx, ty = _tangent(path, tr.index)
    cross_track = tx * (y - cy) - ty * (x - cx)  # positive left of the path
    heading_error = _wrap(yaw - math.atan2(ty, tx))  # same sign as the product controller
    dist_goal = math.dist((x, y), path.goal)
    # Along-track distance still to go: the rest of the polyline, minus how far we are past point i.
    remaining = path.length - path.s[tr.index] - (tx * (x - cx) + ty * (y - cy))
    seg = path.segment[tr.index]
    status = {
        "segment_index": seg,
        "cross_track_m": cross_track,
        "heading_error_rad": heading_error,
        "distance_to_goal_m": dist_goal,
    }
    if tr.done or remaining <= p.goal_tolerance_m or dist_goal <= p.goal_tolerance_m:
        tr.done, tr.speed_m_s = True, 0.0
        return 0.0, 0.0, {**status, "mode": "done"}

    lx, ly = _lookahead_point(path, tr.index, p.lookahead_m)
    dx, dy = lx - x, ly - y
    forward = math.cos(yaw) * dx + math.sin(yaw) * dy
    lateral = -math.sin(yaw) * dx + math.cos(yaw) * dy
    bearing = math.atan2(lateral, forward)
    if not tr.aligning and tr.speed_m_s < 0.05 and abs(bearing) > p.align_enter_rad:
        tr.aligning = True
    if tr.aligning and abs(bearing) > p.align_exit_rad:
        tr.speed_m_s = 0.0
        w = math.copysign(min(p.turn_rate_rad_s, 3.0 * abs(bearing) + 0.1), bearing)
        return 0.0, w, {**status, "mode": "align"}
    tr.aligning = False

    curvature = 2.0 * lateral / max(dx * dx + dy * dy, 1e-9)
    v_target = min(
        p.cruise_speed_m_s,
        math.sqrt(p.max_lateral_accel_m_s2 / max(abs(curvature), 1e-9)),
        max(p.creep_speed_m_s, math.sqrt(2.0 * p.accel_m_s2 * max(remaining, 0.0))),
    )
    step = p.accel_m_s2 * dt
    tr.speed_m_s = min(v_target, tr.speed_m_s + step) if v_target > tr.speed_m_s else v_target
    v = tr.speed_m_s
    return v, v * curvature, {**status, "mode": path.kinds[seg]}


def wheel_speeds(v: float, w: float, p: Params) -> tuple[float, float]:
    """§2 kinematics, scaled down together (same curvature) when a wheel would pass its limit."""
    a, r = p.wheel_separation_m / 2.0, p.wheel_radius_m
    left, right = (v - w * a) / r, (v + w * a) / r
    over = max(abs(left), abs(right)) / p.max_wheel_speed_rad_s
    if over > 1.0:
        left, right = left / over, right / over
    return left, right


# ---- robot description -------------------------------------------------------------------------


def params_from_urdf(path: str, base: Params) -> Params:
    """Wheel radius, separation and speed limit from ``left_wheel_joint``/``right_wheel_joint`` of a URDF."""
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    links = {link.get("name"): link for link in root.iter("link")}
    ys, radii, limits = [], [], []
    for name in ("left_wheel_joint", "right_wheel_joint"):
        joint = joints.get(name)
        if joint is None:
            raise ValueError(f"{path}: no joint named {name!r}")
        ys.append(float(joint.find("origin").get("xyz").split()[1]))
        child = links[joint.find("child").get("link")]
        shape = child.find("collision/geometry/sphere")  # the bundled URDF's tyres are spheres
        if shape is None:
            shape = child.find("collision/geometry/cylinder")
        radii.append(float(shape.get("radius")))
        limit = joint.find("limit")
        if limit is not None and limit.get("velocity"):
            limits.append(float(limit.get("velocity")))
    return Params(
        **{
            **base.__dict__,
            "wheel_radius_m": radii[0],
            "wheel_separation_m": abs(ys[0] - ys[1]),
            "max_wheel_speed_rad_s": min(limits) if limits else base.max_wheel_speed_rad_s,
        }
    )


def fetch_robot(session: zenoh.Session, ns: str, stop: threading.Event, guard: SizeGuard) -> dict | None:
    """The RobotDescription from ``<ns>/srv/robot``, asked until the simulator answers (or stop)."""
    fields = {"name", "wheel_radius_m", "wheel_separation_m", "max_wheel_speed_rad_s"}
    while not stop.is_set():
        for reply in session.get(f"{ns}/srv/robot", timeout=1.0):
            raw = guard.received(f"{ns}/srv/robot", reply.ok) if reply.ok is not None else None
            if raw is None:
                continue
            try:
                msg = json.loads(raw)
            except ValueError:
                continue
            if isinstance(msg, dict) and msg.get("v") == SCHEMA_VERSION and fields <= set(msg):
                return msg
        stop.wait(0.1)
    return None


class SizeGuard:
    """Measures every message in and out (payload plus attachment, by key). With a ``limit`` it
    refuses, as a client with a ``limit``-byte reassembly buffer would lose it, any message over
    it: counted and never used (``--max-message-bytes``: zenoh-pico's default build holds 4096)."""

    def __init__(self, limit: int | None) -> None:
        self.limit = limit
        self.largest: dict[str, int] = {}
        self.refused: dict[str, int] = {}
        self._lock = threading.Lock()  # callbacks run on Zenoh's threads

    def _count(self, key: str, size: int) -> bool:
        with self._lock:
            self.largest[key] = max(size, self.largest.get(key, 0))
            if self.limit is not None and size > self.limit:
                self.refused[key] = self.refused.get(key, 0) + 1
                return False
            return True

    def received(self, key: str, sample: zenoh.Sample) -> bytes | None:
        """The payload of ``sample`` received on ``key``, or None when it is refused."""
        raw = sample.payload.to_bytes()
        extra = sample.attachment.to_bytes() if sample.attachment is not None else b""
        if not self._count(key, len(raw) + len(extra)):
            log.error(
                "refused a message of %d bytes on %s (limit %s)", len(raw) + len(extra), key, self.limit
            )
            return None
        return raw

    def sent(self, key: str, payload: str) -> str:
        """``payload`` about to go out on ``key`` (counted; a refused one is still sent)."""
        if not self._count(key, len(payload.encode())):
            log.error("sent a message of %d bytes on %s (limit %s)", len(payload.encode()), key, self.limit)
        return payload

    def report(self) -> dict:
        with self._lock:
            return {"limit": self.limit, "largest": dict(self.largest), "refused": dict(self.refused)}


# ---- the process -------------------------------------------------------------------------------


class Slot:
    """The newest value handed over by a Zenoh callback; the main loop takes it (callbacks only enqueue)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._value: dict | None = None

    def put(self, value: dict) -> None:
        with self._cond:
            self._value = value
            self._cond.notify_all()

    def take(self, timeout: float) -> dict | None:
        with self._cond:
            if self._value is None:
                self._cond.wait(timeout)
            value, self._value = self._value, None
            return value


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--prefix", default="turnpath")
    ap.add_argument("--robot", default="robot")
    ap.add_argument("--urdf", default=None, help="read wheel radius, separation and limit from this URDF")
    ap.add_argument("--wheel-radius", type=float, default=None, help="[m] (default: the robot service)")
    ap.add_argument("--wheel-separation", type=float, default=None, help="[m] (2a)")
    ap.add_argument("--max-wheel-speed", type=float, default=None, help="[rad/s] motor limit")
    ap.add_argument("--speed", type=float, default=0.25, help="cruise speed [m/s]")
    ap.add_argument("--lookahead", type=float, default=0.12, help="pure-pursuit lookahead distance [m]")
    ap.add_argument("--pose-source", choices=("odom", "ground_truth"), default="odom")
    ap.add_argument(
        "--control-hz", type=float, default=50.0, help="assumed tick rate before two samples arrive"
    )
    ap.add_argument("--stop-after", type=int, default=None, metavar="TICK", help="stop driving at this tick")
    ap.add_argument("--claim-done", action="store_true", help="with --stop-after: say done when stopping")
    ap.add_argument("--no-status", action="store_true", help="publish no ControllerStatus")
    ap.add_argument("--no-token", action="store_true", help="never declare the liveliness token")
    ap.add_argument("--connect-delay", type=float, default=0.0, metavar="S", help="wait before connecting")
    ap.add_argument(
        "--max-message-bytes",
        type=int,
        default=None,
        metavar="N",
        help="refuse (count, never use) any message over N bytes, payload plus attachment, as a client"
        " with an N-byte buffer would; exit 3 if any was refused",
    )
    ap.add_argument(
        "--report",
        action="store_true",
        help="at exit print the largest message per key and the refusals (JSON)",
    )
    ap.add_argument("--log-level", default="WARNING")
    args = ap.parse_args()
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s: %(message)s"
    )
    if not args.listen and not args.connect:
        args.connect = ["tcp/127.0.0.1:7447"]
    params = Params(
        wheel_radius_m=args.wheel_radius or 0.033,
        wheel_separation_m=args.wheel_separation or 0.16,
        max_wheel_speed_rad_s=args.max_wheel_speed or 10.0,
        cruise_speed_m_s=args.speed,
        lookahead_m=args.lookahead,
    )
    if args.urdf:
        params = params_from_urdf(args.urdf, params)
    ask_robot = not args.urdf and None in (args.wheel_radius, args.wheel_separation, args.max_wheel_speed)

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    if stop.wait(args.connect_delay):
        return 0

    ns = f"{args.prefix}/{args.robot}"
    pose_key, fields = (
        (f"{ns}/odom", ODOM_FIELDS) if args.pose_source == "odom" else (f"{ns}/ground_truth", TRUTH_FIELDS)
    )
    guard = SizeGuard(args.max_message_bytes)
    parts_key = f"{ns}/path/part/*"
    poses: Slot = Slot()
    parts: queue.Queue[dict] = queue.Queue()  # every part counts: a queue, not a latest-value slot
    rejected: dict[str, int] = {}

    def count(key: str) -> None:
        rejected[key] = rejected.get(key, 0) + 1
        if rejected[key] == 1:
            log.warning("rejected a message on %s (logged once)", key)

    def offer_pose(msg: dict | None) -> None:  # callbacks only hand data over
        if msg is None:
            count(pose_key)
        else:
            poses.put(msg)

    def offer_part(sample: zenoh.Sample) -> None:
        raw = guard.received(parts_key, sample)
        msg = parse_part(raw) if raw is not None else None
        if msg is None:
            count(parts_key)
        else:
            parts.put(msg)

    def on_pose(sample: zenoh.Sample) -> None:
        raw = guard.received(pose_key, sample)
        offer_pose(parse_message(raw, fields) if raw is not None else None)

    zenoh.init_log_from_env_or("error")
    session = zenoh.open(session_config(args.listen, args.connect))
    try:
        if ask_robot:
            robot = fetch_robot(session, ns, stop, guard)
            if robot is None:
                return 0
            params = Params(
                **{
                    **params.__dict__,
                    "wheel_radius_m": args.wheel_radius or robot["wheel_radius_m"],
                    "wheel_separation_m": args.wheel_separation or robot["wheel_separation_m"],
                    "max_wheel_speed_rad_s": args.max_wheel_speed or robot["max_wheel_speed_rad_s"],
                }
            )
            args.control_hz = float(robot["control_hz"])
            log.info("robot %s: %s", robot["name"], params)
        subscribers = [  # held for the session's life
            session.declare_subscriber(pose_key, on_pose),
            session.declare_subscriber(parts_key, offer_part),
        ]
        cmd = session.declare_publisher(
            f"{ns}/cmd/wheels",
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        status_pub = session.declare_publisher(
            f"{ns}/controller/status", congestion_control=zenoh.CongestionControl.DROP
        )
        token = None if args.no_token else session.liveliness().declare_token(f"{ns}/alive/controller")

        def ask_parts() -> None:
            """The planner's latest path, one reply per part (also how a lost part is fetched again)."""
            for reply in session.get(parts_key, timeout=0.5):
                if reply.ok is not None:
                    offer_part(reply.ok)

        ask_parts()
        assembler = PathParts()
        incomplete_since: float | None = None

        tracker = Tracker()
        path_seq, path_status, last_t, ticks = -1, "none", None, 0

        def publish_status(tick: int, status: dict) -> None:
            if args.no_status:
                return
            if path_status == "no_path":
                status["mode"] = "no_path"
            payload = json.dumps(
                {"v": SCHEMA_VERSION, "tick": tick, **status, "path_seq": path_seq}, allow_nan=False
            )
            status_pub.put(guard.sent(f"{ns}/controller/status", payload))

        while not stop.is_set():
            pose = poses.take(0.02)
            new = None
            while not parts.empty():
                try:
                    new = assembler.offer(parts.get_nowait()) or new
                except ValueError as exc:
                    count(f"{ns}/path/part/*")
                    log.warning("%s", exc)
            if assembler.seq < 0:
                incomplete_since = None
            elif incomplete_since is None:
                incomplete_since = time.monotonic()
            elif time.monotonic() - incomplete_since > 1.0:  # a part was lost: ask for them all
                incomplete_since = None
                ask_parts()
            if new is not None and new["seq"] > path_seq:  # a controller follows the highest seq
                try:
                    tracker.follow(sample_path(new) if new["status"] == "ok" else None)
                except (KeyError, TypeError, ValueError) as exc:
                    log.warning("cannot follow path seq %s: %s", new["seq"], exc)
                else:
                    path_seq, path_status = new["seq"], new["status"]
                    log.info("following path seq %d (%s)", path_seq, path_status)
                    idle = {"mode": "idle", "segment_index": 0, "cross_track_m": 0.0}
                    idle |= {"heading_error_rad": 0.0, "distance_to_goal_m": -1.0}
                    publish_status(0 if pose is None else pose["tick"], idle)  # "I hold path seq"
            if pose is None:
                continue
            dt = 1.0 / args.control_hz if last_t is None else min(max(pose["t"] - last_t, 0.0), 0.1)
            last_t = pose["t"]
            v, w, status = control(tracker, pose["x"], pose["y"], pose["yaw"], dt, params)
            if args.stop_after is not None and pose["tick"] >= args.stop_after:
                v = w = 0.0
                status["mode"] = "done" if args.claim_done else "line"
            left, right = wheel_speeds(v, w, params)
            payload = json.dumps(
                {"v": SCHEMA_VERSION, "tick": pose["tick"], "left_rad_s": left, "right_rad_s": right}
            )
            cmd.put(guard.sent(f"{ns}/cmd/wheels", payload))
            ticks += 1
            if ticks % 5 == 0 or status["mode"] == "done":
                publish_status(pose["tick"], status)
        if token is not None:
            token.undeclare()
        for sub in subscribers:
            sub.undeclare()
    finally:
        session.close()
    if args.report:
        print(json.dumps(guard.report()), flush=True)
    return 3 if guard.refused else 0


if __name__ == "__main__":
    raise SystemExit(main())
