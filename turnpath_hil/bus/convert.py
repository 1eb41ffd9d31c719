"""Between wire messages and the pure core's types (World, planner results)."""

from __future__ import annotations

from turnpath_hil.bus.messages import (
    ArcSegmentMsg,
    CircleMsg,
    LineSegmentMsg,
    PathMessage,
    PolygonMsg,
    PoseMsg,
    WorldMessage,
)
from turnpath_hil.planner.path import ArcSegment, LineSegment, NoPath, PlannedPath
from turnpath_hil.scenario import Scenario
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

__all__ = ["path_message", "segments_of", "world_message", "world_of"]


def world_message(scenario: Scenario) -> WorldMessage:
    """The world service's answer for ``scenario``: bounds, obstacles, R, start and goal (with
    several robots, the first robot's start and goal)."""
    b = scenario.world.bounds
    obstacles: list[PolygonMsg | CircleMsg] = []
    for obs in scenario.world.obstacles:
        if isinstance(obs, CircleObstacle):
            obstacles.append(CircleMsg(obs.center, obs.radius, obs.height))
        else:
            obstacles.append(PolygonMsg(obs.points, obs.height))
    s = scenario.start
    return WorldMessage(
        scenario.name,
        (b.xmin, b.ymin, b.xmax, b.ymax),
        tuple(obstacles),
        scenario.safety_radius,
        PoseMsg(s.x, s.y, s.yaw),
        scenario.goal,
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
