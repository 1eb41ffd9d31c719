"""Where the robot is relative to a line/arc path: progress, cross-track and heading error.

Sign conventions: ``cross_track_m > 0`` when the robot is left of the direction of travel;
``curvature > 0`` on counter-clockwise arcs (left turns); heading error is robot yaw minus path
heading, wrapped to [-π, π).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from turnpath_hil.kinematics import wrap_to_pi
from turnpath_hil.planner.path import ArcSegment, LineSegment

__all__ = ["PathTrack", "Projection", "project"]

Segment = LineSegment | ArcSegment


@dataclass(frozen=True)
class Projection:
    """The foot of the robot's position on one segment."""

    index: int  # segment index
    s_local: float  # [m] along that segment, clamped to [0, length]
    s: float  # [m] along the whole path
    cross_track_m: float  # signed, > 0 left of the path
    heading: float  # [rad] path heading at the foot
    curvature: float  # [1/m] signed
    distance_m: float  # |robot - foot|


@dataclass(frozen=True)
class PathTrack:
    """A path prepared for tracking: its segments and their cumulative start lengths."""

    segments: tuple[Segment, ...]
    offsets: tuple[float, ...]  # [m] arc length at the start of each segment
    length: float  # [m]

    @classmethod
    def of(cls, segments: Sequence[Segment]) -> PathTrack:
        offsets, acc = [], 0.0
        for seg in segments:
            offsets.append(acc)
            acc += seg.length
        return cls(tuple(segments), tuple(offsets), acc)

    @property
    def goal(self) -> tuple[float, float]:
        return self.segments[-1].end_point

    def curvature_at(self, s: float) -> float:
        """Signed curvature [1/m] at arc length ``s`` (clamped to the path)."""
        i = self.index_at(s)
        seg = self.segments[i]
        return 0.0 if isinstance(seg, LineSegment) else math.copysign(1.0 / seg.radius, seg.sweep)

    def index_at(self, s: float) -> int:
        for i in range(len(self.segments) - 1, -1, -1):
            if s >= self.offsets[i]:
                return i
        return 0


def _project_line(seg: LineSegment, x: float, y: float) -> tuple[float, float, float, float, float]:
    ax, ay = seg.start
    dx, dy = seg.end[0] - ax, seg.end[1] - ay
    length = math.hypot(dx, dy)
    if length == 0.0:
        return 0.0, 0.0, 0.0, 0.0, math.hypot(x - ax, y - ay)
    ux, uy = dx / length, dy / length
    t = min(max((x - ax) * ux + (y - ay) * uy, 0.0), length)
    fx, fy = ax + t * ux, ay + t * uy
    cross = ux * (y - fy) - uy * (x - fx)
    return t, cross, math.atan2(uy, ux), 0.0, math.hypot(x - fx, y - fy)


def _project_arc(seg: ArcSegment, x: float, y: float) -> tuple[float, float, float, float, float]:
    cx, cy = seg.center
    direction = 1.0 if seg.sweep >= 0 else -1.0
    rel = wrap_to_pi(math.atan2(y - cy, x - cx) - seg.start_angle)  # angle from the arc start, signed
    along = rel * direction  # positive in the direction of travel
    span = abs(seg.sweep)
    if along < 0.0 and along < -(2 * math.pi - span) / 2:
        along += 2 * math.pi  # closer to the far end than to the near one
    along = min(max(along, 0.0), span)
    angle = seg.start_angle + direction * along
    fx, fy = cx + seg.radius * math.cos(angle), cy + seg.radius * math.sin(angle)
    dist_c = math.hypot(x - cx, y - cy)
    cross = direction * (seg.radius - dist_c)  # CCW: centre on the left, nearer the centre = left
    heading = angle + direction * math.pi / 2
    return along * seg.radius, cross, heading, direction / seg.radius, math.hypot(x - fx, y - fy)


def _project_on(track: PathTrack, i: int, x: float, y: float) -> Projection:
    seg = track.segments[i]
    if isinstance(seg, LineSegment):
        s_local, cross, heading, curvature, dist = _project_line(seg, x, y)
    else:
        s_local, cross, heading, curvature, dist = _project_arc(seg, x, y)
    return Projection(i, s_local, track.offsets[i] + s_local, cross, heading, curvature, dist)


def project(track: PathTrack, x: float, y: float, hint: int = 0) -> Projection:
    """Project (x, y) onto the path, starting at segment ``hint`` and never going back.

    The segment index only advances once the robot has passed the end of the current segment,
    which keeps progress monotone where the path comes back near itself (cups, traps).

    >>> t = PathTrack.of([LineSegment((0.0, 0.0), (1.0, 0.0)), LineSegment((1.0, 0.0), (1.0, 1.0))])
    >>> p = project(t, 0.4, 0.1)
    >>> p.index, round(p.s, 3), round(p.cross_track_m, 3)
    (0, 0.4, 0.1)
    >>> p = project(t, 1.1, 0.5)
    >>> p.index, round(p.s, 3), round(p.cross_track_m, 3)
    (1, 1.5, -0.1)
    """
    i = min(max(hint, 0), len(track.segments) - 1)
    p = _project_on(track, i, x, y)
    while i < len(track.segments) - 1 and p.s_local >= track.segments[i].length - 1e-9:
        i += 1
        p = _project_on(track, i, x, y)
    return p
