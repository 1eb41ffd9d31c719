"""Planner result types: a G1 path of lines and arcs, or a typed "no path"; one JSON encoding.

Units: metres, radians, angles counter-clockwise from +x, ``sweep > 0`` is counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # numpy loads on the first sample(): a controller never needs it
    import numpy as np
    from numpy.typing import NDArray

from turnpath_hil.kinematics import wrap_to_pi

__all__ = [
    "NO_PATH_REASONS",
    "ArcSegment",
    "LineSegment",
    "NoPath",
    "PlannedPath",
    "Segment",
    "path_to_json",
]

NO_PATH_REASONS = frozenset({"goal_enclosed", "gap_too_narrow", "start_blocked", "goal_blocked"})

Point = tuple[float, float]


@dataclass(frozen=True)
class LineSegment:
    """A straight leg from ``start`` to ``end`` (a tangent line between turning points).

    >>> s = LineSegment((0.0, 0.0), (3.0, 4.0))
    >>> s.length, s.point_at(2.5)
    (5.0, (1.5, 2.0))
    """

    start: Point  # [m]
    end: Point  # [m]

    @property
    def length(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def start_point(self) -> Point:
        return self.start

    @property
    def end_point(self) -> Point:
        return self.end

    def point_at(self, s: float) -> Point:
        """Point at arc length ``s`` from the start, clamped to the segment."""
        L = self.length
        t = 0.0 if L == 0 else min(max(s / L, 0.0), 1.0)
        return (
            self.start[0] + t * (self.end[0] - self.start[0]),
            self.start[1] + t * (self.end[1] - self.start[1]),
        )

    def heading_at(self, s: float) -> float:
        """Heading [rad], constant along a line."""
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])


@dataclass(frozen=True)
class ArcSegment:
    """An arc on a danger circle: from ``start_angle`` turning by ``sweep`` (> 0 counter-clockwise).

    >>> a = ArcSegment((0.0, 0.0), 1.0, 0.0, math.pi / 2)
    >>> round(a.length, 6), tuple(round(v, 6) for v in a.end_point), round(a.heading_at(0.0), 6)
    (1.570796, (0.0, 1.0), 1.570796)
    """

    center: Point  # [m]
    radius: float  # [m]
    start_angle: float  # [rad]
    sweep: float  # [rad], signed

    @property
    def length(self) -> float:
        return abs(self.sweep) * self.radius

    def _angle_at(self, s: float) -> float:
        L = self.length
        t = 0.0 if L == 0 else min(max(s / L, 0.0), 1.0)
        return self.start_angle + t * self.sweep

    def point_at(self, s: float) -> Point:
        """Point at arc length ``s`` from the start, clamped to the arc."""
        a = self._angle_at(s)
        return (self.center[0] + self.radius * math.cos(a), self.center[1] + self.radius * math.sin(a))

    def heading_at(self, s: float) -> float:
        """Heading [rad]: the tangent direction of travel."""
        a = self._angle_at(s)
        return a + math.copysign(math.pi / 2, self.sweep if self.sweep != 0 else 1.0)

    @property
    def start_point(self) -> Point:
        return self.point_at(0.0)

    @property
    def end_point(self) -> Point:
        return self.point_at(self.length)


Segment = LineSegment | ArcSegment


@dataclass(frozen=True)
class PlannedPath:
    """A G1 path from ``start`` to ``goal`` keeping at least ``safety_radius`` from everything."""

    segments: tuple[Segment, ...]
    turning_points: tuple[Point, ...]  # §4.4.2: where the path meets a danger circle [m]
    length: float  # [m]
    min_clearance: float  # [m], vs raw obstacles and walls
    planning_ms: float  # [ms]
    safety_radius: float  # [m]
    start: Point  # [m]
    goal: Point  # [m]

    def _locate(self, s: float) -> tuple[Segment, float]:
        if not self.segments:
            return LineSegment(self.start, self.goal), 0.0
        acc = 0.0
        for seg in self.segments:
            if s <= acc + seg.length:
                return seg, s - acc
            acc += seg.length
        last = self.segments[-1]
        return last, last.length

    def point_at(self, s: float) -> Point:
        """Point at arc length ``s`` [m] along the path (clamped)."""
        seg, local = self._locate(max(s, 0.0))
        return seg.point_at(local)

    def heading_at(self, s: float) -> float:
        """Heading [rad] at arc length ``s`` along the path, wrapped to (-π, π]."""
        seg, local = self._locate(max(s, 0.0))
        return wrap_to_pi(seg.heading_at(local))

    def sample(self, step_m: float) -> NDArray[np.float64]:
        """Points every ``step_m`` along the path, both ends included, shape (N, 2)."""
        if step_m <= 0:
            raise ValueError(f"step_m must be > 0, got {step_m}")
        pts: list[Point] = [self.start]
        for seg in self.segments:
            n = max(1, math.ceil(seg.length / step_m))
            pts += [seg.point_at(seg.length * k / n) for k in range(1, n + 1)]
        if not self.segments:
            pts.append(self.goal)
        import numpy as np

        return np.asarray(pts, dtype=float)


@dataclass(frozen=True)
class NoPath:
    """No path with clearance R exists; ``reason`` is one of :data:`NO_PATH_REASONS`."""

    reason: str
    detail: str
    planning_ms: float  # [ms]

    def __post_init__(self) -> None:
        if self.reason not in NO_PATH_REASONS:
            raise ValueError(f"unknown no-path reason {self.reason!r}")


def _segment_json(seg: Segment) -> dict[str, Any]:
    if isinstance(seg, LineSegment):
        return {"kind": "line", "start": list(seg.start), "end": list(seg.end)}
    return {
        "kind": "arc",
        "center": list(seg.center),
        "radius": seg.radius,
        "start_angle": seg.start_angle,
        "sweep": seg.sweep,
    }


def path_to_json(result: PlannedPath | NoPath) -> dict[str, Any]:
    """The issue's JSON object (SI units, radians, CCW positive) for a plan result.

    >>> path_to_json(NoPath("goal_enclosed", "goal inside obstacle 3", 0.5))["status"]
    'no_path'
    """
    if isinstance(result, NoPath):
        return {
            "status": "no_path",
            "reason": result.reason,
            "length": None,
            "turning_points": [],
            "segments": [],
            "min_clearance": None,
            "planning_ms": result.planning_ms,
        }
    return {
        "status": "ok",
        "reason": None,
        "length": result.length,
        "turning_points": [list(p) for p in result.turning_points],
        "segments": [_segment_json(s) for s in result.segments],
        "min_clearance": result.min_clearance,
        "planning_ms": result.planning_ms,
    }
