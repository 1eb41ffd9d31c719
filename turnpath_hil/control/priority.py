"""Priority coordination of several robots (``coordination: priority``), pure: no bus, no physics.

Robots are ranked in file order (the world's ``robots``): robot j yields to every robot i before
it. Each robot knows every path and every pose (the bus carries them), so each decides alone,
and in the same way (docs/controller.md, "Coordination"):

* **Shared zones.** Both paths are sampled every :data:`SAMPLE_STEP_M`. A zone is a maximal run
  of j's samples that each lie within 2R (R the world's safety radius) of some sample of i's path;
  it spans ``[own_from_m, own_to_m]`` of j's arc length and ``[other_from_m, other_to_m]`` of i's
  (the least and the greatest arc length of i's samples within 2R of the run). Computed once per
  pair of paths.
* **Progress.** A robot's progress ``s`` is the arc length of its position projected on its own
  path (:func:`~turnpath_hil.control.tracking.project` with its last segment as the hint, so the
  segment never goes back, as the controller projects). j takes its own odometry of tick k and
  i's latest odometry *before* tick k (i's start before it has any), so every participant
  decides on the same numbers whatever order the odometry of one tick arrives in.
* **Clear.** A zone is clear once i is past it (``s_i > other_to_m``: nothing of i's remaining
  path comes within 2R of it) or j is (``s_j > own_to_m``).
* **Hold.** j holds at tick k while a zone that is not clear begins ahead of it within
  :data:`HOLD_DISTANCE_M` (``0 < own_from_m - s_j <= HOLD_DISTANCE_M``): it stops short of the
  zone, at least 2R from every point of i's path, and goes on once the zone is clear. A zone j is
  already in (it started there) never holds it: standing still there would block i.
* A robot before j with no path (``no_path``, or none yet) is parked where its pose is: j holds
  before the first of its samples within 2R of that point.

Robot 0 never holds, and robot j holds only for robots before it, each of which gets past every
zone in finite time unless it stops for good (its goal within 2R of j's path): so the fleet
cannot deadlock, but a robot whose path passes within 2R of an earlier robot's goal waits for
ever (its verdict is ``timeout``). The rule is stricter than "at the same time": it orders every
shared zone, however much later the earlier robot would come, and so needs no speed model.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

from turnpath_hil.control.tracking import PathTrack, project
from turnpath_hil.control.turning_mode import ControllerState, ControlOutput, ControlParams

__all__ = [
    "HOLD_DISTANCE_M",
    "SAMPLE_STEP_M",
    "PriorityGate",
    "Zone",
    "hold_step",
    "priority_gates",
    "samples",
    "shared_zones",
]

#: [m] the paths' sampling step for the shared zones.
SAMPLE_STEP_M = 0.02
#: [m] a robot holds once a zone that is not clear begins this close ahead. Braking from 0.25 m/s
#: on the default robot's wheel ramp takes about 0.04 m, so it stops at least 0.11 m short of it.
HOLD_DISTANCE_M = 0.15

Point = tuple[float, float]


@dataclass(frozen=True)
class Zone:
    """Where two paths come within 2R: an interval of each one's arc length [m]."""

    own_from_m: float
    own_to_m: float
    other_from_m: float
    other_to_m: float


def samples(track: PathTrack, step_m: float = SAMPLE_STEP_M) -> list[tuple[float, float, float]]:
    """``(s, x, y)`` along ``track`` every ``step_m`` or less, both ends included.

    >>> from turnpath_hil.planner.path import LineSegment
    >>> [tuple(round(v, 3) for v in p) for p in samples(PathTrack.of([LineSegment((0.0, 0.0), (0.05, 0.0))]))]
    [(0.0, 0.0, 0.0), (0.017, 0.017, 0.0), (0.033, 0.033, 0.0), (0.05, 0.05, 0.0)]
    """
    out: list[tuple[float, float, float]] = []
    for offset, seg in zip(track.offsets, track.segments, strict=True):
        n = max(1, math.ceil(seg.length / step_m))
        first = 0 if not out else 1  # a segment's start is the previous segment's end
        for k in range(first, n + 1):
            s = seg.length * k / n
            x, y = seg.point_at(s)
            out.append((offset + s, x, y))
    return out


def _cells(points: Sequence[tuple[float, float, float]], size: float) -> dict[tuple[int, int], list[int]]:
    grid: dict[tuple[int, int], list[int]] = {}
    for index, (_, x, y) in enumerate(points):
        grid.setdefault((math.floor(x / size), math.floor(y / size)), []).append(index)
    return grid


def shared_zones(
    own: Sequence[tuple[float, float, float]], other: Sequence[tuple[float, float, float]], distance_m: float
) -> tuple[Zone, ...]:
    """The zones where the sampled path ``own`` comes within ``distance_m`` of ``other`` (both as
    :func:`samples` gives them), in the order ``own`` meets them.

    >>> from turnpath_hil.planner.path import LineSegment
    >>> a = samples(PathTrack.of([LineSegment((0.0, 0.0), (2.0, 0.0))]))
    >>> b = samples(PathTrack.of([LineSegment((1.0, -1.0), (1.0, 1.0))]))
    >>> [tuple(round(v, 2) for v in (z.own_from_m, z.own_to_m, z.other_from_m, z.other_to_m))
    ...  for z in shared_zones(a, b, 0.41)]
    [(0.6, 1.4, 0.6, 1.4)]
    """
    grid = _cells(other, distance_m)
    d2 = distance_m * distance_m
    zones: list[Zone] = []
    run: list[float] | None = None  # own_from, own_to, other_from, other_to of the zone being built
    for s, x, y in own:
        cx, cy = math.floor(x / distance_m), math.floor(y / distance_m)
        lo, hi = math.inf, -math.inf
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for index in grid.get((gx, gy), ()):
                    so, xo, yo = other[index]
                    if (xo - x) ** 2 + (yo - y) ** 2 < d2:
                        lo, hi = min(lo, so), max(hi, so)
        if lo <= hi:
            if run is None:
                run = [s, s, lo, hi]
            else:
                run[1], run[2], run[3] = s, min(run[2], lo), max(run[3], hi)
        elif run is not None:
            zones.append(Zone(*run))
            run = None
    if run is not None:
        zones.append(Zone(*run))
    return tuple(zones)


@dataclass
class _Other:
    track: PathTrack | None  # None: no path, parked where its pose is
    zones: tuple[Zone, ...]
    hint: int = 0  # its last segment: the projection never goes back to an earlier one


class PriorityGate:
    """Robot j's side of the rule: its own path, the paths of the robots before it (in order),
    and at each tick whether it holds. ``separation_m`` is 2R."""

    def __init__(self, separation_m: float, robots_before: int) -> None:
        self.separation_m = separation_m
        self._own: PathTrack | None = None
        self._own_samples: list[tuple[float, float, float]] = []
        self._own_s: list[float] = []
        self._others = [_Other(None, ()) for _ in range(robots_before)]
        self._other_samples: list[list[tuple[float, float, float]]] = [[] for _ in range(robots_before)]

    def set_own(self, track: PathTrack | None) -> None:
        """A new path for this robot (None: none): every zone is computed again."""
        self._own = track
        self._own_samples = samples(track) if track is not None else []
        self._own_s = [s for s, _, _ in self._own_samples]
        for i in range(len(self._others)):
            self._zones(i)

    def set_other(self, index: int, track: PathTrack | None) -> None:
        """A new path (None: none) for the robot ``index`` places before this one."""
        self._others[index] = _Other(track, ())
        self._other_samples[index] = samples(track) if track is not None else []
        self._zones(index)

    def _zones(self, index: int) -> None:
        other = self._others[index]
        if other.track is not None and self._own_samples:
            other.zones = shared_zones(self._own_samples, self._other_samples[index], self.separation_m)
        else:
            other.zones = ()

    def hold(self, x: float, y: float, hint: int, before: Sequence[Point]) -> int | None:
        """The robot this one yields to at position (x, y) (its last segment ``hint``), given the
        positions ``before`` of the robots before it (their latest before this tick); None: go.
        Every robot's progress is updated, so call it once per tick."""
        own = self._own
        if own is None or not own.segments:
            return None
        s_own = project(own, x, y, hint).s
        yield_to: int | None = None
        for index, (other, (xo, yo)) in enumerate(zip(self._others, before, strict=True)):
            if other.track is None:
                if yield_to is None and self._parked_ahead(s_own, x, y, xo, yo):
                    yield_to = index
                continue
            p = project(other.track, xo, yo, other.hint)
            other.hint = p.index
            if yield_to is not None:
                continue  # the progress of every robot is kept up; the first one found decides
            for zone in other.zones:
                if p.s > zone.other_to_m or s_own > zone.own_to_m:
                    continue  # clear
                if 0.0 < zone.own_from_m - s_own <= HOLD_DISTANCE_M:
                    yield_to = index
                    break
        return yield_to

    def _parked_ahead(self, s_own: float, x: float, y: float, xo: float, yo: float) -> bool:
        d2 = self.separation_m * self.separation_m
        if (x - xo) ** 2 + (y - yo) ** 2 < d2:
            return False  # already within 2R of it: standing still helps nobody
        lo = bisect.bisect_right(self._own_s, s_own)
        hi = bisect.bisect_right(self._own_s, s_own + HOLD_DISTANCE_M)
        return any((px - xo) ** 2 + (py - yo) ** 2 < d2 for _, px, py in self._own_samples[lo:hi])


def hold_step(state: ControllerState, params: ControlParams) -> tuple[ControlOutput, ControllerState]:
    """Stand still for a tick: both wheel set-points ramp to zero under the controller's wheel
    acceleration limit; the mode and segment are kept, the speed restarts from zero afterwards."""
    step = params.max_wheel_accel_rad_s2 * params.dt_s
    left = min(max(0.0, state.left_rad_s - step), state.left_rad_s + step)
    right = min(max(0.0, state.right_rad_s - step), state.right_rad_s + step)
    r, sep = params.wheel_radius_m, params.wheel_separation_m
    v, w = r * (left + right) / 2.0, r * (right - left) / sep
    out = ControlOutput(left, right, v, w, state.mode, state.segment_index, 0.0, 0.0, math.nan, math.nan)
    return out, ControllerState(state.segment_index, 0.0, state.mode, left, right)


def priority_gates(tracks: Sequence[PathTrack | None], separation_m: float) -> list[PriorityGate | None]:
    """Every robot's gate when all paths are known at once (``th.simulate``): ``tracks`` in the
    world's order (None: no path); the first robot yields to nobody and gets None."""
    gates: list[PriorityGate | None] = [None]
    for j in range(1, len(tracks)):
        gate = PriorityGate(separation_m, j)
        for i in range(j):
            gate.set_other(i, tracks[i])
        gate.set_own(tracks[j])
        gates.append(gate)
    return gates[: len(tracks)]
