"""Bus messages as ROS 2 messages (plain dicts shaped like the ROS types; pure: no zenoh, no rosbags).

Frames (REP 105 with a namespace per robot): ``map`` is the world frame of the scenario;
``<N>/odom`` is robot N's odometry frame and ``<N>/base_link`` its body (wheel-axle midpoint).
Our odometry is dead reckoning that starts at the true start pose, so ``map -> <N>/odom`` is the
odometry's drift: ground truth composed with the inverse of the odometry pose of the same tick.

Topics, for robot N (``-`` in names becomes ``_``, which ROS names cannot hold):

=====================  ===============================  =======================================
topic                  type                             from
=====================  ===============================  =======================================
``/clock``             rosgraph_msgs/msg/Clock          ``P/sim/clock``
``/tf``                tf2_msgs/msg/TFMessage           odometry + ground truth of each tick
``/N/odom``            nav_msgs/msg/Odometry            ``P/N/odom`` (frame ``N/odom``)
``/N/ground_truth``    nav_msgs/msg/Odometry            ``P/N/ground_truth`` (frame ``map``)
``/N/scan``            sensor_msgs/msg/LaserScan        ``P/N/scan`` (frame ``N/base_link``)
``/N/plan``            nav_msgs/msg/Path                ``P/N/path`` (arcs sampled)
``/N/trajectory``      nav_msgs/msg/Path                ground truth, decimated, at 2 Hz sim time
``/N/contacts``        visualization_msgs/MarkerArray   ``P/N/contacts`` (one sphere each)
``/world``             visualization_msgs/MarkerArray   the world service ``P/sim/srv/world``
``/goals``             visualization_msgs/MarkerArray   ``P/run/info`` (each robot's goal)
=====================  ===============================  =======================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from turnpath_hil.bus.codec import decode
from turnpath_hil.bus.messages import (
    ArcSegmentMsg,
    CircleMsg,
    Clock,
    ContactEvent,
    GroundTruth,
    LaserScan,
    Odometry,
    PathMessage,
    RunInfo,
    WorldMessage,
)
from turnpath_hil.errors import MessageError

__all__ = [
    "CLOCK",
    "MARKER_ARRAY",
    "ODOMETRY",
    "PATH",
    "SCAN",
    "TF",
    "RosMessage",
    "Translator",
    "kind_of",
    "stamp",
    "world_markers",
]

ODOMETRY = "nav_msgs/msg/Odometry"
PATH = "nav_msgs/msg/Path"
SCAN = "sensor_msgs/msg/LaserScan"
TF = "tf2_msgs/msg/TFMessage"
CLOCK = "rosgraph_msgs/msg/Clock"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"

# visualization_msgs/Marker constants
_CYLINDER, _SPHERE, _ARROW, _LINE_LIST, _TRIANGLE_LIST = 3, 2, 0, 5, 11

TRAJECTORY_PERIOD_S = 0.5  # [s] of sim time between two /N/trajectory messages
TRAJECTORY_STEP_M = 0.01  # a ground-truth pose joins the trajectory when it moved this far ...
TRAJECTORY_TURN_RAD = 0.05  # ... or turned this much since the last one kept
ARC_STEP_RAD = math.radians(3.0)  # planned arcs are drawn as chords of at most this angle
CIRCLE_SEGMENTS = 48  # chords of a drawn circle


@dataclass(frozen=True)
class RosMessage:
    """One ROS message: its topic, its type (``pkg/msg/Type``) and its fields as nested dicts."""

    topic: str
    schema: str
    message: dict[str, Any]
    latched: bool = False  # a late joiner needs it (transient-local QoS in the recording)


def kind_of(prefix: str, key: str) -> tuple[str, str] | None:
    """``(robot, leaf)`` of a robot key, ``("", leaf)`` of a shared one, None outside ``prefix``.

    >>> kind_of("p", "p/r1/odom"), kind_of("p", "p/sim/clock"), kind_of("p", "q/sim/clock")
    (('r1', 'odom'), ('', 'sim/clock'), None)
    """
    if not key.startswith(prefix + "/"):
        return None
    rel = key[len(prefix) + 1 :]
    if rel.startswith(("sim/", "run/", "planner/", "alive/")):
        return "", rel
    for leaf in ("controller/status", "cmd/wheels", "cmd/twist", "alive/controller"):
        if rel.endswith("/" + leaf):
            return rel[: -len(leaf) - 1], leaf
    robot, _, leaf = rel.rpartition("/")
    return (robot, leaf) if robot else ("", rel)


def ros_name(text: str) -> str:
    """A ROS-legal name part: ``-`` becomes ``_``."""
    return text.replace("-", "_")


def stamp(t: float) -> dict[str, int]:
    """builtin_interfaces/Time of sim time ``t`` [s] (nanoseconds rounded, never negative).

    >>> stamp(1.25)
    {'sec': 1, 'nanosec': 250000000}
    """
    ns = max(round(t * 1e9), 0)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header(t: float, frame: str) -> dict[str, Any]:
    return {"stamp": stamp(t), "frame_id": frame}


def _quat(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _pose(x: float, y: float, yaw: float, z: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": _quat(yaw)}


def _point(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _marker(ns: str, ident: int, kind: int, frame: str, t: float, **fields: Any) -> dict[str, Any]:
    m: dict[str, Any] = {
        "header": _header(t, frame),
        "ns": ns,
        "id": ident,
        "type": kind,
        "action": 0,
        "pose": _pose(0.0, 0.0, 0.0),
        "scale": {"x": 1.0, "y": 1.0, "z": 1.0},
        "color": _color(1.0, 1.0, 1.0),
        "frame_locked": False,
    }
    m.update(fields)
    return m


def _circle_segments(cx: float, cy: float, r: float, z: float) -> list[dict[str, float]]:
    """A circle as LINE_LIST point pairs."""
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_SEGMENTS + 1)
    xs, ys = cx + r * np.cos(a), cy + r * np.sin(a)
    out = []
    for i in range(CIRCLE_SEGMENTS):
        out += [_point(xs[i], ys[i], z), _point(xs[i + 1], ys[i + 1], z)]
    return out


def _ring_segments(points: Any, z: float) -> list[dict[str, float]]:
    pts = list(points)
    out = []
    for a, b in zip(pts, pts[1:] + pts[:1], strict=True):
        out += [_point(a[0], a[1], z), _point(b[0], b[1], z)]
    return out


def _triangles(points: tuple[tuple[float, float], ...], z: float) -> list[dict[str, float]]:
    """The polygon's top face as TRIANGLE_LIST points (empty where GEOS cannot triangulate it)."""
    triangulate = getattr(shapely, "constrained_delaunay_triangles", None)
    poly = shapely.Polygon(points)
    if triangulate is None or not poly.is_valid:
        return []
    out = []
    for tri in shapely.get_parts(triangulate(poly)):
        for x, y in list(tri.exterior.coords)[:3]:
            out.append(_point(x, y, z))
    return out


def world_markers(
    world: WorldMessage,
    t: float = 0.0,
    robots: list[tuple[str, tuple[float, float, float], tuple[float, float]]] | None = None,
) -> dict[str, Any]:
    """The world as a MarkerArray in ``map``: walls, obstacles (filled prisms' tops and outlines),
    danger circles of radius R (§4.2: every convex corner; r + R around circle obstacles), the
    inner wall line at R, and the start and goal: the world's, or with ``robots`` (name, start
    x/y/yaw, goal) each robot's (marker ids in that order, ``text`` the robot's name)."""
    from turnpath_hil.bus.convert import world_of
    from turnpath_hil.geometry.obstacles import danger_circles, raw_polygons
    from turnpath_hil.world import CircleObstacle

    R = world.safety_radius
    xmin, ymin, xmax, ymax = world.bounds
    grey, obstacle, danger = _color(0.6, 0.6, 0.6), _color(0.45, 0.3, 0.2), _color(1.0, 0.35, 0.1, 0.8)
    walls = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
    markers = [
        _marker("walls", 0, _LINE_LIST, "map", t, points=_ring_segments(walls, 0.0),
                scale={"x": 0.03, "y": 0.0, "z": 0.0}, color=grey),
    ]  # fmt: skip
    if xmax - xmin > 2 * R and ymax - ymin > 2 * R:
        inner = [(xmin + R, ymin + R), (xmax - R, ymin + R), (xmax - R, ymax - R), (xmin + R, ymax - R)]
        markers.append(
            _marker("walls", 1, _LINE_LIST, "map", t, points=_ring_segments(inner, 0.0),
                    scale={"x": 0.01, "y": 0.0, "z": 0.0}, color=danger)
        )  # fmt: skip
    outlines: list[dict[str, float]] = []
    tops: list[dict[str, float]] = []
    for i, o in enumerate(world.obstacles):
        if isinstance(o, CircleMsg):
            cx, cy, d = o.center[0], o.center[1], 2 * o.radius
            markers.append(
                _marker("obstacles", i, _CYLINDER, "map", t, pose=_pose(cx, cy, 0.0, o.height / 2),
                        scale={"x": d, "y": d, "z": o.height}, color=obstacle)
            )  # fmt: skip
        else:
            outlines += _ring_segments(o.points, 0.0) + _ring_segments(o.points, o.height)
            tops += _triangles(o.points, o.height)
    if outlines:
        markers.append(
            _marker("obstacle_outlines", 0, _LINE_LIST, "map", t, points=outlines,
                    scale={"x": 0.01, "y": 0.0, "z": 0.0}, color=_color(0.2, 0.15, 0.1))
        )  # fmt: skip
    if tops:
        markers.append(_marker("obstacle_tops", 0, _TRIANGLE_LIST, "map", t, points=tops, color=obstacle))
    w = world_of(world)
    circles = tuple(o for o in w.obstacles if isinstance(o, CircleObstacle))
    dc = danger_circles(raw_polygons(w), circles, R)
    ring: list[dict[str, float]] = []
    for (cx, cy), r in zip(dc.centers.tolist(), dc.radii.tolist(), strict=True):
        ring += _circle_segments(cx, cy, r, 0.0)
    if ring:
        markers.append(
            _marker("danger_circles", 0, _LINE_LIST, "map", t, points=ring,
                    scale={"x": 0.005, "y": 0.0, "z": 0.0}, color=danger)
        )  # fmt: skip
    if robots is None:
        s = world.start
        robots = [("", (s.x, s.y, s.yaw), world.goal)] if world.goal is not None else []
        if world.goal is None:
            markers.append(_start_marker(0, (s.x, s.y, s.yaw), t, ""))
    for i, (name, start, goal) in enumerate(robots):
        markers.append(_start_marker(i, start, t, name))
        markers.append(_goal_marker("goal", i, goal, t) | ({"text": name} if name else {}))
    return {"markers": markers}


def _start_marker(ident: int, start: tuple[float, float, float], t: float, name: str) -> dict[str, Any]:
    m = _marker("start", ident, _ARROW, "map", t, pose=_pose(*start),
                scale={"x": 0.2, "y": 0.03, "z": 0.03}, color=_color(0.1, 0.4, 1.0))  # fmt: skip
    if name:
        m["text"] = name
    return m


def _goal_marker(ns: str, ident: int, goal: tuple[float, float], t: float) -> dict[str, Any]:
    return _marker(ns, ident, _CYLINDER, "map", t, pose=_pose(goal[0], goal[1], 0.0, 0.005),
                   scale={"x": 0.1, "y": 0.1, "z": 0.01}, color=_color(0.1, 0.8, 0.2, 0.8))  # fmt: skip


def _path_poses(msg: PathMessage, t: float) -> list[dict[str, Any]]:
    """The planned path as poses: line ends and arc chords, each facing along the path."""
    out: list[tuple[float, float, float]] = []
    for seg in msg.segments:
        if isinstance(seg, ArcSegmentMsg):
            n = max(math.ceil(abs(seg.sweep) / ARC_STEP_RAD), 1)
            turn = math.copysign(math.pi / 2, seg.sweep)
            for k in range(n + 1):
                a = seg.start_angle + seg.sweep * k / n
                x, y = seg.center[0] + seg.radius * math.cos(a), seg.center[1] + seg.radius * math.sin(a)
                out.append((x, y, a + turn))
        else:
            yaw = math.atan2(seg.end[1] - seg.start[1], seg.end[0] - seg.start[0])
            out += [(seg.start[0], seg.start[1], yaw), (seg.end[0], seg.end[1], yaw)]
    return [{"header": _header(t, "map"), "pose": _pose(x, y, yaw)} for x, y, yaw in out]


def _compose_drift(odo: Odometry, truth: GroundTruth) -> tuple[float, float, float]:
    """``map -> odom`` such that ``map -> odom -> base_link`` is the true pose: T_truth · T_odo⁻¹."""
    dyaw = truth.yaw - odo.yaw
    c, s = math.cos(dyaw), math.sin(dyaw)
    return truth.x - (c * odo.x - s * odo.y), truth.y - (s * odo.x + c * odo.y), dyaw


def _transform(t: float, parent: str, child: str, x: float, y: float, yaw: float) -> dict[str, Any]:
    return {
        "header": _header(t, parent),
        "child_frame_id": child,
        "transform": {"translation": {"x": x, "y": y, "z": 0.0}, "rotation": _quat(yaw)},
    }


def _zero_cov() -> list[float]:
    return [0.0] * 36


@dataclass
class _RobotState:
    odom: Odometry | None = None
    start: tuple[float, float, float] | None = None  # the first ground truth: x, y, yaw
    last_t: float = 0.0  # [s] the latest ground truth's t
    kept: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, yaw
    next_trajectory_t: float | None = None
    contacts: int = 0


class Translator:
    """Turns the bus traffic under one prefix into ROS messages (``translate``), keeping what a
    message needs from the ones before it (the odometry of the tick, the driven trajectory)."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self._robots: dict[str, _RobotState] = {}
        self._world: WorldMessage | None = None
        self._goals: dict[str, tuple[float, float]] = {}  # RunInfo's, when it names several robots
        self._drawn = False  # /world redrawn with every robot's start and goal

    def _robot(self, name: str) -> _RobotState:
        return self._robots.setdefault(name, _RobotState())

    def world(self, payload: bytes) -> list[RosMessage]:
        """The world service's reply as ``/world``."""
        msg = self._world = decode(WorldMessage, payload)
        self._drawn = False
        return [RosMessage("/world", MARKER_ARRAY, world_markers(msg), latched=True)]

    def _every_robot(self, t: float) -> list[RosMessage]:
        """``/world`` again with every robot's start and goal as the run has them (its first ground
        truth, RunInfo's goal), once RunInfo named several robots and each has its first ground
        truth. With one robot the world message's own start and goal are that robot's, and
        ``/world`` stays one latched message (a late viewer gets it once)."""
        if self._drawn or self._world is None or not self._goals:
            return []
        starts = {name: self._robots[name].start for name in self._goals if name in self._robots}
        if any(starts.get(name) is None for name in self._goals):
            return []
        self._drawn = True
        robots = [(ros_name(n), starts[n], g) for n, g in self._goals.items()]
        body = world_markers(self._world, t, robots=robots)  # type: ignore[arg-type]
        return [RosMessage("/world", MARKER_ARRAY, body, latched=True)]

    def translate(self, key: str, payload: bytes) -> list[RosMessage]:
        """The ROS messages one bus message stands for (none for a key without a ROS view, or a
        payload that fails strict decoding: the raw channel keeps it all the same)."""
        kind = kind_of(self.prefix, key)
        if kind is None:
            return []
        robot, leaf = kind
        handler = _HANDLERS.get(leaf if robot else "/" + leaf)
        if handler is None:
            return []
        cls, fn = handler
        try:
            msg: Any = decode(cls, payload)  # the handler's message type; fn takes that type
        except MessageError:
            return []
        return fn(self, robot, msg)

    def finish(self) -> list[RosMessage]:
        """The last trajectory of every robot (all poses kept), for the end of a recording."""
        out = []
        for name, st in self._robots.items():
            if st.kept:  # stamped with the latest tick: never before the last one published
                out.append(self._trajectory(name, st, max(st.last_t, st.kept[-1][0])))
        return out

    # -- one per key ----------------------------------------------------------------------------
    def _clock(self, _robot: str, msg: Clock) -> list[RosMessage]:
        return [RosMessage("/clock", CLOCK, {"clock": stamp(msg.t)})]

    def _odom(self, robot: str, msg: Odometry) -> list[RosMessage]:
        self._robot(robot).odom = msg
        n = ros_name(robot)
        body = {
            "header": _header(msg.t, f"{n}/odom"),
            "child_frame_id": f"{n}/base_link",
            "pose": {"pose": _pose(msg.x, msg.y, msg.yaw), "covariance": _zero_cov()},
            "twist": {
                "twist": {"linear": _point(msg.v_m_s, 0.0), "angular": _point(0.0, 0.0, msg.w_rad_s)},
                "covariance": _zero_cov(),
            },
        }
        return [RosMessage(f"/{n}/odom", ODOMETRY, body)]

    def _truth(self, robot: str, msg: GroundTruth) -> list[RosMessage]:
        st, n = self._robot(robot), ros_name(robot)
        st.last_t = msg.t
        first = st.start is None
        if first:
            st.start = (msg.x, msg.y, msg.yaw)
        c, s = math.cos(msg.yaw), math.sin(msg.yaw)
        body = {
            "header": _header(msg.t, "map"),
            "child_frame_id": f"{n}/base_link",
            "pose": {"pose": _pose(msg.x, msg.y, msg.yaw), "covariance": _zero_cov()},
            "twist": {  # nav_msgs/Odometry's twist is in the child (body) frame
                "twist": {
                    "linear": _point(c * msg.vx + s * msg.vy, -s * msg.vx + c * msg.vy),
                    "angular": _point(0.0, 0.0, msg.w_rad_s),
                },
                "covariance": _zero_cov(),
            },
        }
        odo = st.odom if st.odom is not None and st.odom.tick == msg.tick else None
        if odo is not None:
            dx, dy, dyaw = _compose_drift(odo, msg)
            tfs = [
                _transform(msg.t, "map", f"{n}/odom", dx, dy, dyaw),
                _transform(msg.t, f"{n}/odom", f"{n}/base_link", odo.x, odo.y, odo.yaw),
            ]
        else:  # no odometry of this tick (a robot that reports ground truth only): odom = map
            tfs = [
                _transform(msg.t, "map", f"{n}/odom", 0.0, 0.0, 0.0),
                _transform(msg.t, f"{n}/odom", f"{n}/base_link", msg.x, msg.y, msg.yaw),
            ]
        out = [RosMessage(f"/{n}/ground_truth", ODOMETRY, body), RosMessage("/tf", TF, {"transforms": tfs})]
        if st.next_trajectory_t is not None and msg.t < st.next_trajectory_t - TRAJECTORY_PERIOD_S:
            st.kept.clear()  # the simulator was reset: a new drive
            st.next_trajectory_t = None
        last = st.kept[-1] if st.kept else None
        if (
            last is None
            or math.hypot(msg.x - last[1], msg.y - last[2]) >= TRAJECTORY_STEP_M
            or abs(math.remainder(msg.yaw - last[3], 2 * math.pi)) >= TRAJECTORY_TURN_RAD
        ):
            st.kept.append((msg.t, msg.x, msg.y, msg.yaw))
        if st.next_trajectory_t is None or msg.t >= st.next_trajectory_t:
            out.append(self._trajectory(robot, st, msg.t))
            st.next_trajectory_t = (math.floor(msg.t / TRAJECTORY_PERIOD_S) + 1) * TRAJECTORY_PERIOD_S
        if first:
            out += self._every_robot(msg.t)
        return out

    def _trajectory(self, robot: str, st: _RobotState, t: float) -> RosMessage:
        n = ros_name(robot)
        poses = [{"header": _header(tt, "map"), "pose": _pose(x, y, yaw)} for tt, x, y, yaw in st.kept]
        return RosMessage(f"/{n}/trajectory", PATH, {"header": _header(t, "map"), "poses": poses})

    def _scan(self, robot: str, msg: LaserScan) -> list[RosMessage]:
        n = ros_name(robot)
        count = len(msg.ranges)
        body = {
            "header": _header(msg.t, f"{n}/base_link"),
            "angle_min": msg.angle_min,
            "angle_max": msg.angle_min + msg.angle_increment * max(count - 1, 0),
            "angle_increment": msg.angle_increment,
            "time_increment": 0.0,
            "scan_time": 0.0,
            "range_min": 0.0,
            "range_max": msg.range_max,
            "ranges": list(msg.ranges),
            "intensities": [],
        }
        return [RosMessage(f"/{n}/scan", SCAN, body)]

    def _path(self, robot: str, msg: PathMessage) -> list[RosMessage]:
        n = ros_name(robot)
        body = {"header": _header(0.0, "map"), "poses": _path_poses(msg, 0.0)}
        return [RosMessage(f"/{n}/plan", PATH, body, latched=True)]

    def _contact(self, robot: str, msg: ContactEvent) -> list[RosMessage]:
        st, n = self._robot(robot), ros_name(robot)
        marker = _marker(f"{n}/contacts", st.contacts, _SPHERE, "map", msg.t,
                         pose=_pose(msg.x, msg.y, 0.0, 0.05), scale={"x": 0.06, "y": 0.06, "z": 0.06},
                         color=_color(1.0, 0.0, 0.0), text=msg.other)  # fmt: skip
        st.contacts += 1
        return [RosMessage(f"/{n}/contacts", MARKER_ARRAY, {"markers": [marker]})]

    def _run_info(self, _robot: str, msg: RunInfo) -> list[RosMessage]:
        markers = [_goal_marker(ros_name(g.robot), i, g.goal, 0.0) for i, g in enumerate(msg.robots)]
        if len(msg.robots) > 1:
            self._goals, self._drawn = {g.robot: g.goal for g in msg.robots}, False
        out = [RosMessage("/goals", MARKER_ARRAY, {"markers": markers}, latched=True)]
        return out + self._every_robot(0.0)


_HANDLERS: dict[str, tuple[type, Any]] = {
    "/sim/clock": (Clock, Translator._clock),
    "/run/info": (RunInfo, Translator._run_info),
    "odom": (Odometry, Translator._odom),
    "ground_truth": (GroundTruth, Translator._truth),
    "scan": (LaserScan, Translator._scan),
    "path": (PathMessage, Translator._path),
    "contacts": (ContactEvent, Translator._contact),
}
