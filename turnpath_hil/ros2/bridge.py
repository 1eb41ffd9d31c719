"""The bridge's decisions, apart from Zenoh: what it announces, which twist answers a tick, and when.

The bridge is one ROS 2 node (default ``turnpath_bridge``) with these endpoints; names without a
leading slash resolve in ``--ros-namespace``:

=============  ==============================  ====  ===========================================
topic          type                            dir   from / to our bus
=============  ==============================  ====  ===========================================
``/clock``     rosgraph_msgs/msg/Clock         pub   ``P/sim/clock``
``odom``       nav_msgs/msg/Odometry           pub   ``P/N/odom``
``tf``         tf2_msgs/msg/TFMessage          pub   odom -> base_link (odom), map -> odom (truth)
``scan``       sensor_msgs/msg/LaserScan       pub   ``P/N/scan``
``plan``       nav_msgs/msg/Path               pub   ``P/N/path``
``map``        nav_msgs/msg/OccupancyGrid      pub   ``P/sim/srv/world``, transient local
``cmd_vel``    geometry_msgs/msg/Twist         sub   -> ``P/N/cmd/twist``
``cmd_vel``    geometry_msgs/msg/TwistStamped  sub   -> ``P/N/cmd/twist``
=============  ==============================  ====  ===========================================

Controller role (lockstep): every odometry tick ``k`` is answered with one TwistCommand carrying
``k`` and the latest ``/cmd_vel`` (zero before the first one, and once the latest is older than
``cmd_vel_timeout_s`` of *sim* time: a ROS stack that stops talking stops the robot). The answer
for tick ``k`` at sim time ``t`` is held until wall time ``wall₀ + (t − t₀) / rtf``: with
``rtf = 1`` the simulation runs at real time, so a ROS stack on ``use_sim_time`` that reacts in wall
time (timers, executors) keeps up; ``rtf = 0`` answers at once (as fast as the slowest peer).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from turnpath_hil.ros2.attachment import Attachment
from turnpath_hil.ros2.frames import Frames
from turnpath_hil.ros2.graph import QoS, check_namespace, check_node_name, fully_qualified_name, topic_key
from turnpath_hil.ros2.hashes import Distro, type_hash

__all__ = ["BridgeConfig", "CommandSlot", "Endpoint", "Pacer", "accept_cmd_vel", "endpoints"]

CmdVelType = Literal["twist", "stamped"]


@dataclass(frozen=True)
class BridgeConfig:
    """Everything ``turnpath-hil ros2`` is told, validated once (``ValueError`` names the field)."""

    distro: Distro = "jazzy"
    domain_id: int = 0
    namespace: str = "/"
    node_name: str = "turnpath_bridge"
    frames: Frames = field(default_factory=Frames)
    cmd_vel_types: tuple[CmdVelType, ...] = ("twist", "stamped")
    cmd_vel_timeout_s: float = 0.5  # [s] of sim time after which a silent /cmd_vel means stop
    rtf: float = 1.0  # wall pacing of lockstep answers; 0 = none
    map_resolution_m: float = 0.05  # [m]
    path_step_m: float = 0.05  # [m] between poses of /plan

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= 232:  # ROS_DOMAIN_ID's documented range
            raise ValueError(f"domain_id must be 0..232, got {self.domain_id}")
        object.__setattr__(self, "namespace", check_namespace(self.namespace))
        check_node_name(self.node_name)
        if not self.cmd_vel_types or any(t not in ("twist", "stamped") for t in self.cmd_vel_types):
            raise ValueError(f"cmd_vel_types must be twist and/or stamped, got {self.cmd_vel_types}")
        for name in ("cmd_vel_timeout_s", "map_resolution_m", "path_step_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not (math.isfinite(self.rtf) and self.rtf >= 0):
            raise ValueError(f"rtf must be >= 0, got {self.rtf}")


@dataclass(frozen=True)
class Endpoint:
    """One publisher or subscription of the bridge's node, with its key and QoS."""

    role: str  # what the shell calls it: clock, odom, tf, scan, plan, map, cmd_vel_twist, ...
    kind: Literal["MP", "MS"]
    entity_id: int
    topic: str  # fully qualified
    ros_type: str
    type_hash: str
    qos: QoS
    domain_id: int

    @property
    def key(self) -> str:
        return topic_key(self.domain_id, self.topic, self.ros_type, self.type_hash)

    @property
    def any_hash_key(self) -> str:
        """The key with ``*`` for the hash: what we subscribe to, so a Humble publisher (placeholder
        hash) and a Jazzy one (RIHS01) both reach us; rmw_zenoh itself matches the exact hash."""
        return self.key.rsplit("/", 1)[0] + "/*"


_TABLE: tuple[tuple[str, Literal["MP", "MS"], str, str, QoS], ...] = (
    ("clock", "MP", "/clock", "rosgraph_msgs/msg/Clock", QoS(depth=10)),
    ("odom", "MP", "odom", "nav_msgs/msg/Odometry", QoS(depth=10)),
    ("tf", "MP", "tf", "tf2_msgs/msg/TFMessage", QoS(depth=100)),
    ("scan", "MP", "scan", "sensor_msgs/msg/LaserScan", QoS(depth=10)),
    ("plan", "MP", "plan", "nav_msgs/msg/Path", QoS(depth=10)),
    ("map", "MP", "map", "nav_msgs/msg/OccupancyGrid", QoS(durability="transient_local", depth=1)),
    ("cmd_vel_twist", "MS", "cmd_vel", "geometry_msgs/msg/Twist", QoS(depth=10)),
    ("cmd_vel_stamped", "MS", "cmd_vel", "geometry_msgs/msg/TwistStamped", QoS(depth=10)),
)


def endpoints(config: BridgeConfig) -> tuple[Endpoint, ...]:
    """The node's endpoints, entity ids from 1 (the node itself is 0).

    >>> [e.key for e in endpoints(BridgeConfig(namespace="/r1"))][1]
    '0/r1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0'
    """
    wanted = {f"cmd_vel_{t}" for t in config.cmd_vel_types}
    rows = [r for r in _TABLE if r[1] == "MP" or r[0] in wanted]
    return tuple(
        Endpoint(
            role=role,
            kind=kind,
            entity_id=i,
            topic=fully_qualified_name(config.namespace, name),
            ros_type=ros_type,
            type_hash=type_hash(ros_type, config.distro),
            qos=qos,
            domain_id=config.domain_id,
        )
        for i, (role, kind, name, ros_type, qos) in enumerate(rows, start=1)
    )


@dataclass
class CommandSlot:
    """The latest ``/cmd_vel`` and the sim time it arrived at; answers ticks with it.

    >>> slot = CommandSlot(timeout_s=0.5)
    >>> slot.answer(0.0)
    (0.0, 0.0)
    >>> slot.offer(0.2, -0.1, t=0.0); slot.answer(0.02)
    (0.2, -0.1)
    >>> slot.answer(0.8)  # 0.8 s of sim time without a new /cmd_vel: stop
    (0.0, 0.0)
    """

    timeout_s: float
    v_m_s: float = 0.0
    w_rad_s: float = 0.0
    since_t: float | None = None  # [s] sim time of the latest /cmd_vel; None before the first

    def offer(self, v_m_s: float, w_rad_s: float, t: float) -> None:
        self.v_m_s, self.w_rad_s, self.since_t = v_m_s, w_rad_s, t

    def answer(self, t: float) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) for the tick at sim time ``t``."""
        if self.since_t is not None and t < self.since_t:
            self.since_t = t  # the simulation was reset: sim time went back
        if self.since_t is None or t - self.since_t > self.timeout_s:
            return 0.0, 0.0
        return self.v_m_s, self.w_rad_s


@dataclass
class Pacer:
    """When (wall clock) the answer to a tick at sim time ``t`` is due, for a real-time factor.

    >>> p = Pacer(rtf=2.0)
    >>> p.due(t=0.0, wall=100.0), p.due(t=1.0, wall=100.1), p.due(t=0.5, wall=103.0)
    (100.0, 100.5, 103.0)

    The last call went back in sim time (a reset), so it re-anchors there.
    """

    rtf: float
    _t0: float | None = None
    _wall0: float = 0.0
    _last_t: float = -math.inf

    def due(self, t: float, wall: float) -> float:
        if self.rtf == 0:
            return wall
        if self._t0 is None or t < self._last_t:
            self._t0, self._wall0 = t, wall
        self._last_t = t
        return self._wall0 + (t - self._t0) / self.rtf


def accept_cmd_vel(
    payload: bytes, attachment: bytes | None, decode: Callable[[bytes], tuple[float, float]]
) -> tuple[float, float] | str:
    """(v, ω) of one ``/cmd_vel`` sample, or the reason it is dropped: ``no_attachment`` (as
    rmw_zenoh drops it), ``bad_attachment`` or ``bad_value`` (``decode`` raised ValueError).

    >>> accept_cmd_vel(b"", None, lambda b: (0.0, 0.0))
    'no_attachment'
    """
    if attachment is None:
        return "no_attachment"
    try:
        Attachment.decode(attachment)
    except ValueError:
        return "bad_attachment"
    try:
        return decode(payload)
    except ValueError:
        return "bad_value"
