"""Every payload on the wire: frozen typed structs, SI units, one strict codec (:mod:`.codec`).

Frames: the world frame is right-handed, x east, y north, yaw counter-clockwise from +x. Times
are simulation seconds unless a field says wall. ``tick`` counts control ticks since the last
reset. Documented field by field, with examples, in ``docs/protocol.md``; a test decodes every
documented example through these types so the two cannot drift.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

from turnpath_hil.limits import (
    CONSTRAINED_MESSAGE_BYTES,
    MAX_ITEMS,
    MAX_NAME_CHARS,
    PATH_MESSAGE_BYTES,
    SCAN_MESSAGE_BYTES,
    WORLD_MESSAGE_BYTES,
)

__all__ = [
    "ArcSegmentMsg",
    "CircleMsg",
    "Clock",
    "ContactEvent",
    "ControllerStatus",
    "DisturbanceEvent",
    "GoalRequest",
    "GroundTruth",
    "LaserScan",
    "LineSegmentMsg",
    "LoadRequest",
    "Odometry",
    "PathMessage",
    "PathPart",
    "PlanRequest",
    "PlannerStatus",
    "PolygonMsg",
    "PoseMsg",
    "ResetRequest",
    "RobotDescription",
    "RobotGoal",
    "RobotUrdf",
    "RunEnd",
    "RunInfo",
    "ServiceReply",
    "SimStatus",
    "StepRequest",
    "TeleportRequest",
    "TwistCommand",
    "WatchdogEvent",
    "WheelCommand",
    "WorldMessage",
]

_SPEED = {"range": (-1.0e3, 1.0e3)}  # any wheel speed [rad/s] or body rate beyond this is garbage
_NAME = {"max_len": MAX_NAME_CHARS}  # a robot's name: its key namespace
_REASON = {"max_len": 256}  # a path's no-path reason (one of four tags in our planner)


# ---- commands: controller -> simulator -------------------------------------------------------


@dataclass(frozen=True)
class WheelCommand:
    """Wheel angular velocity set-points; saturated by the simulator at the motor limits."""

    tick: int  # the odometry tick this command answers (lockstep); any value in realtime mode
    left_rad_s: float = field(metadata=_SPEED)  # [rad/s], positive drives forward
    right_rad_s: float = field(metadata=_SPEED)  # [rad/s]


@dataclass(frozen=True)
class TwistCommand:
    """Body velocity set-point, turned into wheel speeds by the kinematics of §2 (eq. 8-12)."""

    tick: int
    v_m_s: float = field(metadata=_SPEED)  # [m/s] forward
    w_rad_s: float = field(metadata=_SPEED)  # [rad/s] counter-clockwise


# ---- simulator -> everyone ---------------------------------------------------------------------


@dataclass(frozen=True)
class Odometry:
    """Dead reckoning from the wheel encoders (what a real robot reports), plus wheel speeds."""

    tick: int
    t: float  # [s] simulation time
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    v_m_s: float  # [m/s] forward speed from the encoders
    w_rad_s: float  # [rad/s] yaw rate from the encoders
    left_rad_s: float  # [rad/s] measured wheel speed
    right_rad_s: float  # [rad/s]


@dataclass(frozen=True)
class GroundTruth:
    """The simulator's true pose and twist of base_link (not available on a real robot)."""

    tick: int
    t: float  # [s]
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    vx: float  # [m/s] world frame
    vy: float  # [m/s] world frame
    w_rad_s: float  # [rad/s]


@dataclass(frozen=True)
class Clock:
    tick: int
    t: float  # [s] simulation time
    wall: float = field(metadata={"range": (0.0, 1.0e11)})  # [s] wall-clock time of the simulator host (Unix)


@dataclass(frozen=True)
class ContactEvent:
    """The robot touched something; published once per tick while touching."""

    tick: int
    t: float  # [s]
    x: float  # [m] contact point, world frame
    y: float  # [m]
    other: str  # "wall" or "obstacle:<index in the scenario>"
    normal_force_n: float  # [N]


@dataclass(frozen=True)
class LaserScan:
    """A planar scan from the robot's lidar, counter-clockwise from ``angle_min`` (robot frame)."""

    MAX_BYTES: ClassVar[int] = SCAN_MESSAGE_BYTES
    tick: int
    t: float  # [s]
    angle_min: float  # [rad] relative to the robot's heading
    angle_increment: float  # [rad]
    range_max: float  # [m]; a ray that hits nothing reports range_max
    ranges: tuple[float, ...]  # [m]


@dataclass(frozen=True)
class WatchdogEvent:
    """No valid command arrived for ``idle_s`` of sim time: the wheels were commanded to zero."""

    tick: int
    t: float  # [s]
    idle_s: float  # [s] sim time since the last valid command
    reason: str


@dataclass(frozen=True)
class DisturbanceEvent:
    """What the scenario's ``disturbances:`` did to the robot since the previous event, published
    with tick k (counts since tick k-1's messages: commands that arrived at k-1, its physics steps,
    tick k's odometry). Only ticks where something happened have one; a run's counts are the sums."""

    tick: int
    t: float  # [s]
    commands_delayed: int  # commands that arrived and take effect at a later tick
    commands_lost: int  # commands that arrived and are never applied
    odometry_lost: int  # 1: this tick's odometry is not published
    pushes: int  # pushes that began
    floor_patch_ticks: int  # 1: a wheel stood on a floor patch during the tick


@dataclass(frozen=True)
class SimStatus:
    mode: Literal["lockstep", "realtime"]
    paused: bool
    tick: int
    t: float  # [s]
    scenario: str
    counters: dict[str, int]  # commands, missed_deadlines, watchdog_events, contacts, rejected:<key>:<reason>


@dataclass(frozen=True)
class RobotDescription:
    """Reply of ``P/N/srv/robot``: the robot as the simulator drives it, so a controller needs
    neither our docs nor our URDF. Small enough for any client (the URDF text is
    :class:`RobotUrdf`, on its own key)."""

    MAX_BYTES: ClassVar[int] = CONSTRAINED_MESSAGE_BYTES
    name: str = field(metadata=_NAME)  # the robot's namespace N
    wheel_radius_m: float  # [m] r of the seed paper
    wheel_separation_m: float  # [m] 2a: distance between the wheels' contact points
    max_wheel_speed_rad_s: float  # [rad/s] wheel speed limit; commands beyond it are saturated
    max_wheel_accel_rad_s2: float  # [rad/s²] motor acceleration limit; 0 = unlimited
    max_wheel_torque_nm: float  # [N m] motor torque limit
    footprint_radius_m: float  # [m] smallest base_link-centred circle holding the robot
    control_hz: int  # control ticks per sim second (lockstep: one command per tick)


@dataclass(frozen=True)
class RobotUrdf:
    """Reply of ``P/N/srv/robot/urdf``: the robot's URDF text as the simulator loaded it."""

    MAX_BYTES: ClassVar[int] = 1024 * 1024
    name: str = field(metadata=_NAME)  # the robot's namespace N
    urdf: str = field(metadata={"max_len": 512 * 1024})


# ---- world description (the simulator's world service) -----------------------------------------


@dataclass(frozen=True)
class PolygonMsg:
    KIND: ClassVar[str] = "polygon"
    points: tuple[tuple[float, float], ...]  # [m]
    height: float  # [m]


@dataclass(frozen=True)
class CircleMsg:
    KIND: ClassVar[str] = "circle"
    center: tuple[float, float]  # [m]
    radius: float  # [m]
    height: float  # [m]


@dataclass(frozen=True)
class PoseMsg:
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]


@dataclass(frozen=True)
class RobotStart:
    """One robot of a world: its namespace N, where it starts and its goal."""

    name: str
    start: PoseMsg
    goal: tuple[float, float] | None  # [m]


@dataclass(frozen=True)
class WorldMessage:
    """Everything a planner needs, so it needs no file: bounds, obstacles, R, every robot's
    namespace, start and goal (``robots``, in file order; ``start``/``goal`` serve one-robot
    clients), and the scenario's coordination mode (docs/controller.md, "Coordination")."""

    MAX_BYTES: ClassVar[int] = WORLD_MESSAGE_BYTES
    name: str
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax [m]
    obstacles: tuple[PolygonMsg | CircleMsg, ...]
    safety_radius: float  # [m]
    start: PoseMsg
    goal: tuple[float, float] | None  # [m]
    robots: tuple[RobotStart, ...] = ()  # every robot of the scenario (may be left out)
    coordination: Literal["none", "priority"] = "none"  # the scenario's ``coordination:`` (may be left out)


# ---- planning ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GoalRequest:
    """Ask the planner for a path from the robot's current pose to (x, y)."""

    x: float  # [m]
    y: float  # [m]
    seq: int = 0  # echoed in the path that answers it


@dataclass(frozen=True)
class PlanRequest:
    """Query to the planner's plan service."""

    start: tuple[float, float]  # [m]
    goal: tuple[float, float]  # [m]


@dataclass(frozen=True)
class LineSegmentMsg:
    KIND: ClassVar[str] = "line"
    start: tuple[float, float]  # [m]
    end: tuple[float, float]  # [m]


@dataclass(frozen=True)
class ArcSegmentMsg:
    KIND: ClassVar[str] = "arc"
    center: tuple[float, float]  # [m]
    radius: float  # [m]
    start_angle: float  # [rad] of the arc's first point as seen from the centre
    sweep: float  # [rad], positive = counter-clockwise


@dataclass(frozen=True)
class PathMessage:
    """A planned path (``status == "ok"``) or a typed refusal (``"no_path"`` with ``reason``)."""

    MAX_BYTES: ClassVar[int] = PATH_MESSAGE_BYTES
    seq: int  # increases with every plan the planner publishes
    goal_seq: int  # the GoalRequest.seq it answers
    status: Literal["ok", "no_path"]
    reason: str = field(
        metadata=_REASON
    )  # "" when ok; goal_enclosed | gap_too_narrow | start_blocked | goal_blocked
    start: tuple[float, float]  # [m]
    goal: tuple[float, float]  # [m]
    safety_radius: float  # [m]
    length: float  # [m], 0 when no path
    min_clearance: float  # [m] from the raw obstacles and walls
    planning_ms: float  # [ms]
    turning_points: tuple[tuple[float, float], ...]  # [m]
    segments: tuple[LineSegmentMsg | ArcSegmentMsg, ...]


_INDEX = {"range": (0, MAX_ITEMS)}
_COUNT = {"range": (1, MAX_ITEMS)}


@dataclass(frozen=True)
class PathPart:
    """One part of a path, on ``P/N/path/part/<part>``: the path's scalar fields in every part, and
    a run of its segments and turning points. :mod:`turnpath_hil.bus.paging` splits a
    :class:`PathMessage` into parts and assembles them again (docs/protocol.md, "Path parts")."""

    MAX_BYTES: ClassVar[int] = CONSTRAINED_MESSAGE_BYTES
    seq: int  # the path's seq, as in PathMessage
    goal_seq: int
    status: Literal["ok", "no_path"]
    reason: str = field(metadata=_REASON)
    start: tuple[float, float]  # [m]
    goal: tuple[float, float]  # [m]
    safety_radius: float  # [m]
    length: float  # [m]
    min_clearance: float  # [m]
    planning_ms: float  # [ms]
    part: int = field(metadata=_INDEX)  # this part's index, 0 .. parts - 1
    parts: int = field(metadata=_COUNT)  # how many parts the path has
    segment_count: int = field(metadata=_INDEX)  # segments of the whole path
    first_segment: int = field(metadata=_INDEX)  # index in the path of this part's first segment
    segments: tuple[LineSegmentMsg | ArcSegmentMsg, ...]
    turning_point_count: int = field(metadata=_INDEX)  # turning points of the whole path
    first_turning_point: int = field(metadata=_INDEX)
    turning_points: tuple[tuple[float, float], ...]  # [m]

    def validate(self) -> str:
        """The index rules every part keeps ("" when it does)."""
        if self.part >= self.parts:
            return f"part {self.part} of {self.parts} parts"
        if self.first_segment + len(self.segments) > self.segment_count:
            return (
                f"segments {self.first_segment}+{len(self.segments)}"
                f" beyond segment_count {self.segment_count}"
            )
        if self.first_turning_point + len(self.turning_points) > self.turning_point_count:
            return (
                f"turning points {self.first_turning_point}+{len(self.turning_points)}"
                f" beyond turning_point_count {self.turning_point_count}"
            )
        return ""


@dataclass(frozen=True)
class PlannerStatus:
    state: Literal["waiting_world", "ready", "planning"]
    world: str
    plans: int
    last_planning_ms: float
    counters: dict[str, int]


@dataclass(frozen=True)
class ControllerStatus:
    MAX_BYTES: ClassVar[int] = CONSTRAINED_MESSAGE_BYTES
    tick: int
    mode: Literal["idle", "align", "line", "arc", "done", "no_path"]
    segment_index: int = field(metadata={"range": (-1, 2**31)})
    cross_track_m: float
    heading_error_rad: float
    distance_to_goal_m: float
    path_seq: int = field(metadata={"range": (-1, 2**53)})
    counters: dict[str, int] = field(default_factory=dict)  # optional: rejected:<key>:<reason>, ...


# ---- the launcher (`turnpath-hil run`) ---------------------------------------------------------------


@dataclass(frozen=True)
class RobotGoal:
    robot: str  # namespace N
    goal: tuple[float, float]  # [m]
    time_limit_s: float  # [s] of sim time the drive may take
    footprint_radius_m: float  # [m] the footprint judged against the world for contact


@dataclass(frozen=True)
class RunInfo:
    """Published by ``run`` on ``P/run/info`` once every path is out, before the clock starts:
    what the run will be judged against (so a recording can be judged again without the file)."""

    scenario: str  # the scenario's name
    source: str  # the scenario file as run read it
    expect_outcome: Literal["reached", "no_path"]
    goal_tolerance_m: float  # [m]
    max_time_s: float | None  # [s] as the file says (None: from the plan, see RobotGoal)
    min_clearance_m: float | None  # [m]
    max_cross_track_m: float | None  # [m]
    path_g1: bool | None  # every path must be G1 (None: not checked)
    max_path_curvature_per_m: float | None  # [1/m] (None: not checked)
    robots: tuple[RobotGoal, ...]
    # What the simulator is to do (ours is told on its command line; an outside one reads it here):
    mode: Literal["lockstep", "realtime"]
    tick_deadline_s: float  # [wall s] lockstep wait for each tick's command
    on_miss: Literal["hold", "zero"]  # a missed tick holds the last command, or zeroes it
    seed: int  # the encoder-noise seed of the run
    min_robot_separation_m: float | None = None  # [m] expect's bound on robots' closest approach


@dataclass(frozen=True)
class RunEnd:
    """Published by ``run`` on ``P/run/end`` when every verdict is in (or the run ended early),
    before the parts are stopped."""

    MAX_BYTES: ClassVar[int] = CONSTRAINED_MESSAGE_BYTES
    #: Characters of ``reason`` at most (the launcher cuts a longer one: the summary has it whole).
    REASON_CHARS: ClassVar[int] = 1024
    outcome: str = field(
        metadata={"max_len": 64}
    )  # "" when every robot got a verdict; else failed | interrupted | timeout
    reason: str = field(metadata={"max_len": 1024})
    lost: tuple[str, ...]  # parts that went away during the drive
    missed_deadlines: int

    @classmethod
    def fitting(cls, outcome: str, reason: str, lost: tuple[str, ...], missed_deadlines: int) -> RunEnd:
        """A RunEnd within its limits: ``reason`` cut to :attr:`REASON_CHARS` (ending ``...``), and
        ``lost`` to as many names as fit :attr:`MAX_BYTES` with the last one saying how many more.

        >>> RunEnd.fitting("failed", "x" * 2000, (), 0).reason[-4:]
        'x...'
        >>> from turnpath_hil.bus.codec import encode
        >>> end = RunEnd.fitting("failed", "y" * 2000, tuple(f"controller-{i:060d}" for i in range(60)), 0)
        >>> len(encode(end)) <= RunEnd.MAX_BYTES, end.lost[-1]
        (True, '... and 35 more')
        """
        if len(reason) > cls.REASON_CHARS:
            reason = reason[: cls.REASON_CHARS - 3] + "..."
        size = len(reason) + 120  # the fields' names and the numbers (at most 2^53)
        kept: list[str] = []
        for i, name in enumerate(lost):
            if size + len(name) + 3 > cls.MAX_BYTES - 40:  # 40: room for "... and N more"
                kept.append(f"... and {len(lost) - i} more")
                break
            kept.append(name)
            size += len(name) + 3
        return cls(outcome, reason, tuple(kept), missed_deadlines)


# ---- services ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResetRequest:
    pose: PoseMsg | None = None  # None: the scenario's start pose


@dataclass(frozen=True)
class StepRequest:
    n: int = field(default=1, metadata={"range": (1, 1_000_000)})  # control ticks to advance while paused


@dataclass(frozen=True)
class TeleportRequest:
    pose: PoseMsg


@dataclass(frozen=True)
class LoadRequest:
    path: str  # scenario file path on the simulator's host
    seed: int | None = None  # the seed of the new run's random disturbances; None: the simulator's --seed


@dataclass(frozen=True)
class ServiceReply:
    ok: bool
    error: str  # "" when ok
    tick: int
    t: float  # [s]
