"""What ``view``'s own page draws, as small JSON messages on ``/page/...`` channels (pure: no zenoh).

Built from the same inputs as the ROS channels (the world service's reply, the Translator's
``/N/plan``, ``/N/trajectory`` and ``/N/ground_truth``, RunInfo, and at RunEnd the run's summary
recomputed as ``report`` does), so the page and a ROS viewer show one run alike:

==================  =======  ==============================================================
topic               latched  body
==================  =======  ==============================================================
``/page/world``     yes      ``bounds`` [xmin, ymin, xmax, ymax], ``R``, ``polygons`` [[[x, y]..]],
                             ``circles`` [[cx, cy, r]], ``danger`` [[cx, cy, r]] (§4.2),
                             ``start`` [x, y, yaw], ``goal`` [x, y] or null
``/page/robots``    yes      ``robots`` [{``name``, ``goal`` [x, y]}] (RunInfo)
``/page/plan/N``    yes      ``robot``, ``points`` [[x, y]..] (the plan, arcs as chords)
``/page/trail/N``   yes      ``robot``, ``points`` [[x, y]..] (the driven trajectory, 2 Hz)
``/page/pose/N``    yes      ``robot``, ``t`` [s], ``x``, ``y`` [m], ``yaw`` [rad] (ground truth, each tick)
``/page/end``       yes      the run's summary as ``run --json`` prints it (cleared by the next RunInfo)
==================  =======  ==============================================================

Lengths in metres in the world frame ``map``; N is the robot's ROS name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from turnpath_hil.bus.codec import decode
from turnpath_hil.bus.messages import CircleMsg, RunInfo, WorldMessage
from turnpath_hil.errors import MessageError
from turnpath_hil.record.ros import RosMessage, ros_name

__all__ = ["PageMessage", "page_world", "scene_of"]


@dataclass(frozen=True)
class PageMessage:
    topic: str
    body: dict[str, Any]
    latched: bool = True


def page_world(payload: bytes) -> PageMessage | None:
    """The world service's reply as ``/page/world`` (None for one that fails strict decoding)."""
    from turnpath_hil.bus.convert import world_of
    from turnpath_hil.geometry.obstacles import danger_circles, raw_polygons
    from turnpath_hil.world import CircleObstacle

    try:
        world = decode(WorldMessage, payload)
    except MessageError:
        return None
    w = world_of(world)
    circles = tuple(o for o in w.obstacles if isinstance(o, CircleObstacle))
    dc = danger_circles(raw_polygons(w), circles, world.safety_radius)
    s, obstacles = world.start, world.obstacles
    body = {
        "bounds": list(world.bounds),
        "R": world.safety_radius,
        "polygons": [[list(p) for p in o.points] for o in obstacles if not isinstance(o, CircleMsg)],
        "circles": [[o.center[0], o.center[1], o.radius] for o in obstacles if isinstance(o, CircleMsg)],
        "danger": [[c[0], c[1], r] for c, r in zip(dc.centers.tolist(), dc.radii.tolist(), strict=True)],
        "start": [s.x, s.y, s.yaw],
        "goal": list(world.goal) if world.goal is not None else None,
    }
    return PageMessage("/page/world", body)


def page_robots(payload: bytes) -> PageMessage | None:
    """RunInfo as ``/page/robots`` (None when it fails strict decoding)."""
    try:
        info = decode(RunInfo, payload)
    except MessageError:
        return None
    robots = [{"name": ros_name(g.robot), "goal": list(g.goal)} for g in info.robots]
    return PageMessage("/page/robots", {"robots": robots})


def _xy(poses: list[dict[str, Any]]) -> list[list[float]]:
    return [[p["pose"]["position"]["x"], p["pose"]["position"]["y"]] for p in poses]


def scene_of(msg: RosMessage) -> PageMessage | None:
    """The page's view of one ROS message, None for the topics the page does not draw."""
    parts = msg.topic.split("/")
    if len(parts) != 3:
        return None
    robot, leaf = parts[1], parts[2]
    if leaf == "plan":
        return PageMessage(f"/page/plan/{robot}", {"robot": robot, "points": _xy(msg.message["poses"])})
    if leaf == "trajectory":
        return PageMessage(f"/page/trail/{robot}", {"robot": robot, "points": _xy(msg.message["poses"])})
    if leaf == "ground_truth":
        pose = msg.message["pose"]["pose"]
        q, st = pose["orientation"], msg.message["header"]["stamp"]
        body = {"robot": robot, "t": st["sec"] + st["nanosec"] * 1e-9, "x": pose["position"]["x"],
                "y": pose["position"]["y"], "yaw": 2 * math.atan2(q["z"], q["w"])}  # fmt: skip
        return PageMessage(f"/page/pose/{robot}", body)
    return None
