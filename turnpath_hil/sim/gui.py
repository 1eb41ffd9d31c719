"""What ``--gui`` shows beyond the bodies: the world framed, PyBullet's panels hidden, the danger
circles, each robot's planned path and its driven trail drawn on the ground.

Only called when the engine has a GUI client; nothing here touches the physics, so a run with
``--gui`` steps exactly as one without.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pybullet as p

__all__ = ["Plan", "Trail", "camera_distance_m", "draw_circles", "frame_world"]

CAMERA_FOV_DEG = 80.0  # what the debug visualizer's default window shows, measured under Xvfb
FRAME_MARGIN = 1.15  # the world's larger side fills this fraction less of the view
DANGER_RGB = (1.0, 0.45, 0.1)
TRAIL_RGB = (0.0, 0.7, 0.25)
PLAN_RGB = (0.1, 0.3, 1.0)
TRAIL_STEP_M = 0.02  # a trail segment is drawn once the robot moved this far
LINE_Z_M = 0.01  # lines float just above the ground plane
CIRCLE_SEGMENTS = 36


def camera_distance_m(bounds: tuple[float, float, float, float]) -> float:
    """How far the camera stands from the world's centre to show all of it.

    >>> round(camera_distance_m((0.0, 0.0, 5.0, 5.0)), 2)
    3.43
    """
    xmin, ymin, xmax, ymax = bounds
    side = max(xmax - xmin, ymax - ymin, 0.1)
    return FRAME_MARGIN * side / (2 * math.tan(math.radians(CAMERA_FOV_DEG) / 2))


def frame_world(cid: int, bounds: tuple[float, float, float, float]) -> None:
    """Camera straight over the world's centre at :func:`camera_distance_m`; the side panels and
    the synthetic-camera previews off."""
    for flag in (p.COV_ENABLE_GUI, p.COV_ENABLE_RGB_BUFFER_PREVIEW, p.COV_ENABLE_DEPTH_BUFFER_PREVIEW,
                 p.COV_ENABLE_SEGMENTATION_MARK_PREVIEW):  # fmt: skip
        p.configureDebugVisualizer(flag, 0, physicsClientId=cid)
    xmin, ymin, xmax, ymax = bounds
    p.resetDebugVisualizerCamera(
        cameraDistance=camera_distance_m(bounds),
        cameraYaw=0.0,
        cameraPitch=-89.9,  # from above (-90 exactly is degenerate for the view matrix)
        cameraTargetPosition=[(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0],
        physicsClientId=cid,
    )


def draw_circles(cid: int, circles: Sequence[tuple[float, float, float]]) -> None:
    """Every (cx, cy, r) as a ring of dots on the ground (the danger circles, §4.2), in one call:
    a debug line each would be one round trip to the GUI thread per segment."""
    pts = []
    for cx, cy, r in circles:
        n = max(CIRCLE_SEGMENTS, math.ceil(2 * math.pi * r / 0.01))  # a dot every 1 cm at most
        pts += [[cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n), LINE_Z_M]
                for k in range(n)]  # fmt: skip
    if pts:
        p.addUserDebugPoints(pts, [list(DANGER_RGB)] * len(pts), pointSize=3, physicsClientId=cid)


class Trail:
    """A robot's driven path, drawn a segment at a time as it moves."""

    def __init__(self, cid: int) -> None:
        self.cid = cid
        self.last: tuple[float, float] | None = None

    def add(self, x: float, y: float) -> None:
        if self.last is None:
            self.last = (x, y)
        elif math.hypot(x - self.last[0], y - self.last[1]) >= TRAIL_STEP_M:
            p.addUserDebugLine(
                [*self.last, LINE_Z_M], [x, y, LINE_Z_M], TRAIL_RGB, 3.0, physicsClientId=self.cid
            )
            self.last = (x, y)


class Plan:
    """A robot's planned path as dots on the ground, one call per plan; a new plan replaces the
    one drawn before."""

    def __init__(self, cid: int) -> None:
        self.cid = cid
        self.item: int | None = None

    def show(self, points: Sequence[tuple[float, float]]) -> None:
        if self.item is not None:
            p.removeUserDebugItem(self.item, physicsClientId=self.cid)
            self.item = None
        if points:
            pts = [[x, y, LINE_Z_M] for x, y in points]
            self.item = p.addUserDebugPoints(
                pts, [list(PLAN_RGB)] * len(pts), pointSize=4, physicsClientId=self.cid
            )
