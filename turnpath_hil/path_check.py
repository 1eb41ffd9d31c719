"""What a path is measured by when it arrives under ``run``: the planner under test is judged
(pure: no network). docs/protocol.md, "Valid paths", states the rules a planner is held to.

A valid path is a chain of ``line`` and ``arc`` segments that

* starts at the robot's position when the path arrived (within :data:`PATH_START_TOLERANCE_M`),
* ends at the goal it answers (within :data:`PATH_TOLERANCE_M`),
* is connected: each segment starts where the one before ended (within :data:`PATH_TOLERANCE_M`),
* keeps the safety radius R from every raw obstacle and wall (less :data:`PATH_TOLERANCE_M`).

The heading need not be continuous (a polyline is valid: a differential-drive robot turns on the
spot at a corner, and clearance R > footprint radius makes that turn safe), and arcs may be of any
radius. Whether the path is G1 (tangent direction continuous at every joint, within
:data:`G1_TOLERANCE_RAD`) and its largest curvature are measured and reported; a scenario's
``expect:`` can demand them (``path_g1``, ``max_path_curvature_per_m``).

>>> from turnpath_hil.planner.path import LineSegment
>>> from turnpath_hil.world import Bounds, World
>>> w = World(Bounds(0, 0, 4, 4), ())
>>> f = path_facts(w, (LineSegment((1, 1), (2, 1)), LineSegment((2, 1), (2, 2))), (1, 1), (2, 2))
>>> f.start_error_m, f.goal_error_m, f.max_gap_m, round(f.min_clearance_m, 6), f.g1
(0.0, 0.0, 0.0, 1.0, False)
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from turnpath_hil.geometry.clearance import ClearanceField
from turnpath_hil.planner.path import ArcSegment, LineSegment, Segment
from turnpath_hil.world import CircleObstacle, World

__all__ = [
    "ARC_CHORD_M",
    "G1_TOLERANCE_RAD",
    "PATH_START_TOLERANCE_M",
    "PATH_TOLERANCE_M",
    "PathFacts",
    "clearance_field",
    "path_facts",
]

#: A path's end vs its goal, the gap at a joint, and how far below R its clearance may be [m]:
#: far above the wire's float rounding, far below anything a robot could tell apart.
PATH_TOLERANCE_M = 1e-3
#: A path's first point vs the robot's judged position when it arrived [m]: a planner plans from
#: odometry, which lags the judged pose by up to a tick and drifts from ground truth; the default
#: goal tolerance.
PATH_START_TOLERANCE_M = 0.05
#: The largest heading jump at a joint that still counts as G1 [rad].
G1_TOLERANCE_RAD = 1e-3
#: Arcs are measured on their chords of at most this length [m]; the chord's sagitta is taken off
#: the clearance, so the measured clearance never exceeds the arc's own.
ARC_CHORD_M = 0.005

Point = tuple[float, float]


def clearance_field(world: World) -> ClearanceField:
    """The raw obstacles and walls of ``world`` as one :class:`ClearanceField` (no inflation)."""
    polys = tuple(shapely.Polygon(o.points) for o in world.obstacles if not isinstance(o, CircleObstacle))
    circles = [o for o in world.obstacles if isinstance(o, CircleObstacle)]
    centers = np.array([c.center for c in circles], dtype=float).reshape(-1, 2)
    radii = np.array([c.radius for c in circles], dtype=float)
    return ClearanceField(world.bounds, polys, centers, radii)


@dataclass(frozen=True)
class PathFacts:
    """One path as measured against the robot, its goal and the world."""

    start_error_m: float  # [m] first point to the robot's position when the path arrived
    goal_error_m: float  # [m] last point to the goal
    max_gap_m: float  # [m] largest gap between one segment's end and the next one's start
    min_clearance_m: float  # [m] to the raw obstacles and walls (a lower bound, exact on lines)
    max_heading_jump_rad: float  # [rad] largest change of tangent direction at a joint
    max_curvature_per_m: float  # [1/m] largest 1/radius of its arcs (0 for lines only)

    @property
    def g1(self) -> bool:
        return self.max_heading_jump_rad <= G1_TOLERANCE_RAD


def _chords(seg: ArcSegment) -> tuple[list[Point], float]:
    """Points along an arc, at most :data:`ARC_CHORD_M` apart, and the chords' sagitta [m]."""
    n = max(1, math.ceil(seg.length / ARC_CHORD_M))
    pts = [seg.point_at(seg.length * k / n) for k in range(n + 1)]
    half = abs(seg.sweep) / (2 * n)
    return pts, seg.radius * (1.0 - math.cos(half))


def path_facts(
    world: World,
    segments: Sequence[Segment],
    robot_xy: Sequence[float],
    goal: Sequence[float],
    field: ClearanceField | None = None,
) -> PathFacts:
    """Measure ``segments`` (the path's chain as published) against the robot's position when it
    arrived, the goal it answers and ``world``'s raw obstacles (``field``: the world's
    :func:`clearance_field`, when the caller has it already)."""
    rx, ry = float(robot_xy[0]), float(robot_xy[1])
    gx, gy = float(goal[0]), float(goal[1])
    if not segments:  # nothing drawn: the path is the robot's own position
        d = math.hypot(gx - rx, gy - ry)
        c = float((field or clearance_field(world)).point_clearance([(rx, ry)])[0])
        return PathFacts(0.0, d, 0.0, c, 0.0, 0.0)
    first, last = segments[0].start_point, segments[-1].end_point
    gap = jump = 0.0
    for a, b in itertools.pairwise(segments):
        pa, pb = a.end_point, b.start_point
        gap = max(gap, math.hypot(pa[0] - pb[0], pa[1] - pb[1]))
        if a.length > 0 and b.length > 0:
            d = b.heading_at(0.0) - a.heading_at(a.length)
            jump = max(jump, abs((d + math.pi) % (2 * math.pi) - math.pi))
    starts: list[Point] = []
    ends: list[Point] = []
    shortfall: list[float] = []  # per piece: how much the arc may be nearer than its chord
    curvature = 0.0
    for seg in segments:
        if isinstance(seg, LineSegment):
            starts.append(seg.start)
            ends.append(seg.end)
            shortfall.append(0.0)
        else:
            curvature = max(curvature, math.inf if seg.radius <= 0 else 1.0 / seg.radius)
            pts, sagitta = _chords(seg)
            starts += pts[:-1]
            ends += pts[1:]
            shortfall += [sagitta] * (len(pts) - 1)
    f = field if field is not None else clearance_field(world)
    clear = f.segment_clearance(np.array(starts, dtype=float), np.array(ends, dtype=float))
    clearance = float(np.min(clear - np.array(shortfall)))
    return PathFacts(
        start_error_m=math.hypot(first[0] - rx, first[1] - ry),
        goal_error_m=math.hypot(last[0] - gx, last[1] - gy),
        max_gap_m=gap,
        min_clearance_m=max(clearance, 0.0),
        max_heading_jump_rad=jump,
        max_curvature_per_m=curvature,
    )
