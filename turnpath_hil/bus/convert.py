"""Between wire messages and the pure core's types (World, planner results, poses and twists).

Imports neither the planners nor the scenario loader (both load shapely): the controller and the
launcher read paths and worlds through this module, and start faster without them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.messages import (
    ArcSegmentMsg,
    CircleMsg,
    GroundTruth,
    LineSegmentMsg,
    Odometry,
    PathMessage,
    PolygonMsg,
    PoseMsg,
    RobotGoal,
    RobotStart,
    RunInfo,
    WorldMessage,
)
from turnpath_hil.errors import ScenarioError
from turnpath_hil.kinematics import PlanarPose, Twist
from turnpath_hil.limits import MAX_ITEMS, MAX_STR
from turnpath_hil.planner.path import ArcSegment, LineSegment, NoPath, PlannedPath
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

if TYPE_CHECKING:
    from turnpath_hil.scenario import Scenario

__all__ = [
    "check_world_message",
    "ground_truth_message",
    "odometry_message",
    "path_message",
    "planned_path",
    "pose_msg",
    "pose_of",
    "run_info",
    "segments_of",
    "twist_of",
    "world_message",
    "world_of",
    "world_payload",
]

#: Bytes a float takes in the compact JSON at most (``-1.2345678901234567e-100``), an upper bound
#: that lets :func:`check_world_message` skip the encoding for every world far from the limit.
_FLOAT_BYTES = 24


def world_message(scenario: Scenario) -> WorldMessage:
    """The world service's answer for ``scenario``: bounds, obstacles, R, every robot's name, start
    and goal, and the message's top-level ``start`` and ``goal``, which docs/protocol.md defines as
    the first robot's."""
    b = scenario.world.bounds
    obstacles: list[PolygonMsg | CircleMsg] = []
    for obs in scenario.world.obstacles:
        if isinstance(obs, CircleObstacle):
            obstacles.append(CircleMsg(obs.center, obs.radius, obs.height))
        else:
            obstacles.append(PolygonMsg(obs.points, obs.height))
    first = scenario.robots[0]  # the top-level start and goal of the wire message (docs/protocol.md)
    robots = tuple(
        RobotStart(r.name, PoseMsg(r.start.x, r.start.y, r.start.yaw), r.goal) for r in scenario.robots
    )
    return WorldMessage(
        scenario.name,
        (b.xmin, b.ymin, b.xmax, b.ymax),
        tuple(obstacles),
        scenario.safety_radius,
        PoseMsg(first.start.x, first.start.y, first.start.yaw),
        first.goal,
        robots,
        scenario.coordination,
    )


def world_payload(scenario: Scenario) -> bytes:
    """The encoded world message of ``scenario`` (what the world service sends), or a
    :class:`~turnpath_hil.errors.ScenarioError` naming the file when it would not fit on the bus."""
    payload = encode(world_message(scenario))
    _check_size(scenario, len(payload))
    return payload


def check_world_message(scenario: Scenario) -> None:
    """Raise :class:`~turnpath_hil.errors.ScenarioError` if the world message of ``scenario`` is
    larger than the bus carries (``WorldMessage.MAX_BYTES``) or has more obstacles than a list
    on the wire holds (``MAX_ITEMS``). Encodes only a world whose upper bound is near the limit.

    The loader takes any world within the file limits; every process that sends the world on the
    bus (the simulator, ``run``'s launcher, ``simulate(record=...)``, the planner service with a
    file) asks this first, so a world too big for the bus is refused up front, in one line.
    """
    obstacles = scenario.world.obstacles
    label = scenario.label
    if len(obstacles) > MAX_ITEMS:
        raise ScenarioError(
            f"{label}: obstacles: the bus's world message holds at most {MAX_ITEMS} obstacles, "
            f"got {len(obstacles)} (turnpath-hil plan takes up to the file limits)"
        )
    f = _FLOAT_BYTES
    bound = 240 + 12 * MAX_STR + 6 * f  # version, name (escaped), bounds, R, start, goal, coordination
    bound += len(scenario.robots) * (60 + 12 * MAX_STR + 5 * f)  # each robot's name, start, goal
    for obs in obstacles:
        bound += 50 + 3 * f if isinstance(obs, CircleObstacle) else 45 + f + len(obs.points) * (3 + 2 * f)
    if bound > WorldMessage.MAX_BYTES:
        _check_size(scenario, len(encode(world_message(scenario))))


def _check_size(scenario: Scenario, size: int) -> None:
    if size > WorldMessage.MAX_BYTES:
        raise ScenarioError(
            f"{scenario.label}: obstacles: the world message would be {size} bytes, over the bus's limit of "
            f"{WorldMessage.MAX_BYTES} (turnpath-hil plan takes up to the file limits)"
        )


def world_of(msg: WorldMessage) -> World:
    obstacles = tuple(
        CircleObstacle(o.center, o.radius, o.height)
        if isinstance(o, CircleMsg)
        else PolygonObstacle(o.points, o.height)
        for o in msg.obstacles
    )
    return World(Bounds(*msg.bounds), obstacles)


def path_message(
    result: PlannedPath | NoPath,
    *,
    seq: int,
    goal_seq: int,
    start: tuple[float, float],
    goal: tuple[float, float],
    safety_radius: float,
) -> PathMessage:
    if isinstance(result, NoPath):
        return PathMessage(
            seq,
            goal_seq,
            "no_path",
            result.reason,
            start,
            goal,
            safety_radius,
            0.0,
            0.0,
            result.planning_ms,
            (),
            (),
        )
    segments = tuple(
        LineSegmentMsg(s.start, s.end)
        if isinstance(s, LineSegment)
        else ArcSegmentMsg(s.center, s.radius, s.start_angle, s.sweep)
        for s in result.segments
    )
    return PathMessage(
        seq,
        goal_seq,
        "ok",
        "",
        start,
        goal,
        safety_radius,
        result.length,
        result.min_clearance,
        result.planning_ms,
        result.turning_points,
        segments,
    )


def segments_of(msg: PathMessage) -> tuple[LineSegment | ArcSegment, ...]:
    return tuple(
        LineSegment(s.start, s.end)
        if isinstance(s, LineSegmentMsg)
        else ArcSegment(s.center, s.radius, s.start_angle, s.sweep)
        for s in msg.segments
    )


def planned_path(msg: PathMessage | None) -> PlannedPath | None:
    """The planned path a PathMessage carries; None for a refusal, an empty path or no message."""
    if msg is None or msg.status != "ok" or not msg.segments:
        return None
    return PlannedPath(
        segments_of(msg),
        msg.turning_points,
        msg.length,
        msg.min_clearance,
        msg.planning_ms,
        msg.safety_radius,
        msg.start,
        msg.goal,
    )


def run_info(
    scenario: Scenario,
    robots: Sequence[tuple[str, tuple[float, float], float]],
    *,
    mode: Literal["lockstep", "realtime"] = "lockstep",
    tick_deadline_s: float,
    on_miss: Literal["hold", "zero"] = "hold",
    seed: int = 0,
) -> RunInfo:
    """What ``run`` (and ``simulate(record=...)``) announce before the clock starts: the scenario's
    ``expect:``, each robot's ``(name, goal, time limit)`` (one per robot of the scenario, in its
    order; the name is the bus namespace) and footprint, and what the simulator is to do (mode,
    tick deadline, miss policy, seed)."""
    e = scenario.expect
    return RunInfo(
        scenario=scenario.name,
        source=str(scenario.source),
        expect_outcome=e.outcome,
        goal_tolerance_m=e.goal_tolerance_m,
        max_time_s=e.max_time_s,
        min_clearance_m=e.min_clearance_m,
        max_cross_track_m=e.max_cross_track_m,
        path_g1=e.path_g1,
        max_path_curvature_per_m=e.max_path_curvature_per_m,
        robots=tuple(
            RobotGoal(name, goal, limit, spec.model.footprint_radius_m)
            for (name, goal, limit), spec in zip(robots, scenario.robots, strict=True)
        ),
        mode=mode,
        tick_deadline_s=tick_deadline_s,
        on_miss=on_miss,
        seed=seed,
        min_robot_separation_m=e.min_robot_separation_m,
    )


# -- poses and twists: the core's PlanarPose and Twist, the wire's flat fields ----------------------
def pose_of(msg: PoseMsg | Odometry | GroundTruth) -> PlanarPose:
    """The pose a wire message carries (a request's pose, odometry, ground truth).

    >>> pose_of(PoseMsg(1.0, 2.0, 0.5))
    PlanarPose(x=1.0, y=2.0, yaw=0.5)
    """
    return PlanarPose(msg.x, msg.y, msg.yaw)


def pose_msg(pose: PlanarPose) -> PoseMsg:
    """A pose as the wire carries it inside other messages."""
    return PoseMsg(pose.x, pose.y, pose.yaw)


def twist_of(msg: Odometry) -> Twist:
    """The encoders' twist an odometry message carries."""
    return Twist(msg.v_m_s, msg.w_rad_s)


def odometry_message(
    tick: int, t: float, pose: PlanarPose, twist: Twist, left_rad_s: float, right_rad_s: float
) -> Odometry:
    """The simulator's odometry of tick ``tick`` (sim time ``t``), with the measured wheel speeds."""
    return Odometry(tick, t, pose.x, pose.y, pose.yaw, twist.v, twist.w, left_rad_s, right_rad_s)


def ground_truth_message(
    tick: int, t: float, pose: PlanarPose, vx: float, vy: float, w: float
) -> GroundTruth:
    """The simulator's ground truth of tick ``tick``: the pose, the world-frame velocity, the yaw rate."""
    return GroundTruth(tick, t, pose.x, pose.y, pose.yaw, vx, vy, w)
