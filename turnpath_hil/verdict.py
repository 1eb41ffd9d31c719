"""The verdict of a closed-loop run, from the judged pose alone (pure: no network).

The judged pose is the robot's ground truth, or its odometry when nothing publishes ground truth
(a real robot without motion capture): ``judged_from`` in the summary says which. Nothing a part
under test says decides the outcome: the controller's ``done`` is reported, never trusted. A
robot has

* **reached** its goal at the first tick at which its ground-truth position has been within the
  goal tolerance *and* it has been at rest (``|v| < 1 cm/s`` and ``|ω| < 0.05 rad/s``) for every
  sample of the last ``REST_HOLD_S`` = 0.2 s of sim time;
* **stopped_short** when it has been at rest, away from the goal, for ``STALL_S`` = 5 s of sim
  time (after the drive started; a robot that never moved stops short too); not under
  ``coordination: priority``, where a robot at rest may be waiting its turn (:func:`stall_limit`);
* collided (**collision**) at the tick of its first contact: a contact message, or the judged
  pose's footprint (a circle of the robot's footprint radius) within ``CONTACT_TOLERANCE_M`` of
  an obstacle or wall of the world (:class:`Footprint`), whichever comes first;
* **timeout** when the drive's sim time passes the time limit (:func:`time_limit`);
* **no_path** when the planner answered its goal with a typed refusal (the drive never starts).

Every path that arrives is measured too (:mod:`turnpath_hil.path_check`): the planner under test
fails the run with a path that does not start at the robot, end at the goal, hang together or keep
the clearance R.

Every sample is judged on the samples up to it only, so the tick at which the verdict falls, and
so every metric measured up to it, is a function of the ground-truth stream: the same stream
gives the same verdict, whatever the wall clock did.

>>> judge = RobotJudge(goal=(1.0, 0.0), tolerance_m=0.05, limit_s=60.0)
>>> for k in range(20):
...     judge.feed(k, k * 0.02, 1.0, 0.01, 0.0, 0.0, 0.0)
>>> judge.outcome, judge.tick
('reached', 10)
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from turnpath_hil.disturbances import DISTURBANCE_COUNTS
from turnpath_hil.geometry.clearance import ClearanceField
from turnpath_hil.path_check import (
    PATH_START_TOLERANCE_M,
    PATH_TOLERANCE_M,
    PathFacts,
    clearance_field,
    path_facts,
)
from turnpath_hil.planner.path import Segment
from turnpath_hil.text import printable
from turnpath_hil.world import CircleObstacle, World

__all__ = [
    "CONTACT_TOLERANCE_M",
    "DEFAULT_GOAL_TOLERANCE_M",
    "ODOMETRY_AFTER_S",
    "REST_HOLD_S",
    "REST_SPEED_M_S",
    "REST_TURN_RAD_S",
    "STALL_S",
    "Check",
    "Expect",
    "Footprint",
    "JudgedFrom",
    "Metrics",
    "RobotJudge",
    "RobotRecord",
    "RobotSummary",
    "RunFacts",
    "RunSummary",
    "checks_for",
    "drive_limit",
    "feed",
    "finite_or_null",
    "judged_source",
    "measure",
    "odometry_as_pose",
    "path_checks",
    "stall_limit",
    "summarise",
    "summary_json",
    "summary_text",
    "time_limit",
]

DEFAULT_GOAL_TOLERANCE_M = 0.05
REST_SPEED_M_S = 0.01  # |v| below this ...
REST_TURN_RAD_S = 0.05  # ... and |ω| below this ...
REST_HOLD_S = 0.2  # ... for this long of sim time: at rest
STALL_S = 5.0  # at rest away from the goal this long: stopped short


def stall_limit(coordination: str) -> float:
    """[s] of rest away from the goal that end a robot's run as ``stopped_short``: ``STALL_S``,
    or never under ``coordination: priority`` (a robot waits its turn at rest; its time limit
    still ends a wait that lasts for ever, as ``timeout``).

    >>> stall_limit("none"), stall_limit("priority")
    (5.0, inf)
    """
    return math.inf if coordination == "priority" else STALL_S


#: A footprint this near an obstacle or wall [m] is in contact: a kinematic simulator's robot
#: that stops touching an obstacle sits at clearance 0 up to float rounding, and PyBullet's
#: contacts begin within its collision margin of the same order.
CONTACT_TOLERANCE_M = 1e-3
#: The time limit without ``max_time``: TIME_BASE_S + TIME_FACTOR x planned length / cruise speed.
TIME_BASE_S = 20.0
TIME_FACTOR = 3.0

JudgedFrom = Literal["ground_truth", "odometry"]
Outcome = Literal["reached", "stopped_short", "collision", "timeout", "no_path", "failed", "interrupted"]


@dataclass(frozen=True)
class Expect:
    """A scenario's ``expect:`` block in SI units; the defaults are what a run expects without one."""

    outcome: Literal["reached", "no_path"] = "reached"
    goal_tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M
    max_time_s: float | None = None  # [s] sim time of the drive; None: from the plan (time_limit)
    min_clearance_m: float | None = None  # [m] robot centre to the raw obstacles and walls
    max_cross_track_m: float | None = None  # [m] ground truth to the planned path
    path_g1: bool | None = None  # True: every path must be G1 (tangent continuous at its joints)
    max_path_curvature_per_m: float | None = None  # [1/m] the largest curvature a path may have


def time_limit(planned_length_m: float, cruise_speed_m_s: float) -> float:
    """Sim seconds a drive may take: ``20 s + 3 x length / cruise speed``.

    The factor 3 covers braking, turning on the spot at the start and the arcs' lower speed; the
    20 s the approach to rest at the goal. The limit grows with the path, so no path a controller
    can drive at its cruise speed times out.

    >>> time_limit(10.0, 0.25)
    140.0
    """
    if not (cruise_speed_m_s > 0 and math.isfinite(planned_length_m)):
        return TIME_BASE_S
    return TIME_BASE_S + TIME_FACTOR * max(planned_length_m, 0.0) / cruise_speed_m_s


def drive_limit(
    expect: Expect, timeout_s: float | None, planned_length_m: float, speed_m_s: float, top_speed_m_s: float
) -> float:
    """The drive's time limit: ``timeout_s`` (``--timeout``), else ``expect.max_time``, else
    :func:`time_limit` at the cruise speed the robot can reach (90 % of its top speed at most)."""
    if timeout_s is not None:
        return timeout_s
    if expect.max_time_s is not None:
        return expect.max_time_s
    return time_limit(planned_length_m, min(speed_m_s, 0.9 * top_speed_m_s))


class Footprint:
    """The robot's footprint (a circle of ``radius_m`` about the judged position) against the
    world's raw obstacles and walls: which one it touches, if any.

    >>> from turnpath_hil.world import Bounds, PolygonObstacle
    >>> box = PolygonObstacle(((1.0, 1.0), (2.0, 1.0), (2.0, 2.0), (1.0, 2.0)))
    >>> fp = Footprint(World(Bounds(0, 0, 4, 4), (box,)), 0.1)
    >>> fp.touching([(0.9, 1.5), (0.85, 1.5), (3.95, 3.0)])
    ['obstacle:0', None, 'wall']
    """

    def __init__(self, world: World, radius_m: float, field: ClearanceField | None = None) -> None:
        self.world = world
        self.radius_m = radius_m
        self.field = field if field is not None else clearance_field(world)  # shared between robots

    def touching(self, xy: NDArray[np.float64] | Sequence[tuple[float, float]]) -> list[str | None]:
        """For each position, what the footprint touches (``obstacle:<index>``, ``wall``) or None."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        if not len(pts):
            return []
        near = self.field.point_clearance(pts) <= self.radius_m + CONTACT_TOLERANCE_M
        return [self._which(p) if hit else None for p, hit in zip(pts, near, strict=True)]

    def _which(self, p: NDArray[np.float64]) -> str:
        """The nearest of the walls and obstacles to ``p`` (named as a ContactEvent's ``other``)."""
        b = self.world.bounds
        best, name = min(p[0] - b.xmin, b.xmax - p[0], p[1] - b.ymin, b.ymax - p[1]), "wall"
        point = shapely.Point(p)
        for i, o in enumerate(self.world.obstacles):
            if isinstance(o, CircleObstacle):
                d = max(math.hypot(p[0] - o.center[0], p[1] - o.center[1]) - o.radius, 0.0)
            else:
                d = float(shapely.Polygon(o.points).distance(point))
            if d < best:
                best, name = d, f"obstacle:{i}"
        return name


@dataclass
class RobotJudge:
    """Judges one robot from its ground-truth samples, fed in tick order (:meth:`feed`)."""

    goal: tuple[float, float]
    tolerance_m: float
    limit_s: float  # [s] of sim time from t0
    t0: float | None = None  # [s] sim time the drive started; None: that of the first sample
    footprint: Footprint | None = None  # contact from geometry too (see :func:`feed`)
    stall_s: float = STALL_S  # [s] at rest away from the goal: stopped short (:func:`stall_limit`)
    outcome: Outcome | None = None
    reason: str = ""
    tick: int = -1  # the tick the verdict fell on (-1 while undecided)
    _rest_since: float | None = None  # sim time the current rest began (any position)
    _near_rest_since: float | None = None  # ... the current rest within tolerance began
    _moved: bool = False

    def decide(self, outcome: Outcome, reason: str, tick: int) -> None:
        """Settle the verdict (the first decision stands)."""
        if self.outcome is None:
            self.outcome, self.reason, self.tick = outcome, reason, tick

    def feed(self, tick: int, t: float, x: float, y: float, vx: float, vy: float, w: float) -> None:
        """One ground-truth sample; settles the verdict once the rules above say so."""
        if self.outcome is not None:
            return
        if self.t0 is None:
            self.t0 = t
        at_rest = math.hypot(vx, vy) < REST_SPEED_M_S and abs(w) < REST_TURN_RAD_S
        error = math.hypot(x - self.goal[0], y - self.goal[1])
        near = error <= self.tolerance_m
        if not at_rest:
            self._moved = True
            self._rest_since = self._near_rest_since = None
        else:
            if self._rest_since is None:
                self._rest_since = t
            if not near:
                self._near_rest_since = None
            elif self._near_rest_since is None:
                self._near_rest_since = t
        eps = 1e-9
        if self._near_rest_since is not None and t - self._near_rest_since >= REST_HOLD_S - eps:
            self.decide("reached", "", tick)
        elif (
            self._rest_since is not None
            and not near
            and t - max(self._rest_since, self.t0) >= self.stall_s - eps
        ):
            what = "stopped" if self._moved else "never moved"
            self.decide(
                "stopped_short",
                f"{what} {error:.3f} m from the goal (tolerance {self.tolerance_m:g} m): at rest for"
                f" {STALL_S:g} s of sim time",
                tick,
            )
        elif t - self.t0 > self.limit_s + eps:
            self.decide("timeout", f"goal not reached after {self.limit_s:.1f} s of sim time", tick)


@dataclass(frozen=True)
class Metrics:
    """What a drive measured, from ground truth (NaN where it could not be measured)."""

    driven_length_m: float = 0.0
    min_clearance_m: float = math.nan
    max_cross_track_m: float = math.nan
    goal_error_m: float = math.nan


def measure(
    world: World,
    xy: NDArray[np.float64] | Sequence[tuple[float, float]],
    goal: tuple[float, float],
    path_points: NDArray[np.float64] | None = None,
) -> Metrics:
    """Metrics of the ground-truth track ``xy`` (n x 2): vectorised, one STRtree query per point.

    ``path_points`` is the planned path sampled densely (5 mm), for the cross-track error.

    >>> from turnpath_hil.world import Bounds
    >>> m = measure(World(Bounds(0, 0, 4, 4), ()), [(1.0, 1.0), (2.0, 1.0)], (2.0, 1.02))
    >>> round(m.driven_length_m, 3), round(m.min_clearance_m, 3), round(m.goal_error_m, 3)
    (1.0, 1.0, 0.02)
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return Metrics()
    driven = float(np.sum(np.hypot(*np.diff(pts, axis=0).T))) if len(pts) > 1 else 0.0
    clearance = float(np.min(clearance_field(world).point_clearance(pts)))
    cross = math.nan
    if path_points is not None and len(path_points) > 1:
        # Distance to the nearest of the path's short segments, found through an STRtree: the
        # same number as the distance to the whole polyline, in O(n log m) instead of O(n m).
        pp = np.asarray(path_points, dtype=float)
        segments = shapely.linestrings(np.stack([pp[:-1], pp[1:]], axis=1))
        _, dist = shapely.STRtree(segments).query_nearest(
            shapely.points(pts), return_distance=True, all_matches=False
        )
        cross = float(np.max(dist))
    error = float(math.hypot(pts[-1, 0] - goal[0], pts[-1, 1] - goal[1]))
    return Metrics(driven, clearance, cross, error)


@dataclass(frozen=True)
class Check:
    """One expectation: its limit, what was measured, and whether it held."""

    check: str  # outcome | goal_error_m | sim_time_s | min_clearance_m | max_cross_track_m | contacts | ...
    limit: float | str
    value: float | str | None
    passed: bool
    robot: str = ""


def _le(value: float, limit: float) -> bool:
    return math.isfinite(value) and value <= limit + 1e-12


def checks_for(
    expect: Expect,
    robot: str,
    outcome: str,
    metrics: Metrics,
    drive_s: float,
    limit_s: float,
    contacts: int,
    paths: Sequence[PathFacts] = (),
    safety_radius_m: float = math.nan,
) -> list[Check]:
    """Every expectation of ``expect`` checked against one robot's outcome and metrics, and every
    path it was sent (``paths``, measured by :func:`turnpath_hil.path_check.path_facts`) against
    the rules of a valid path (each check holds the worst of them).

    >>> cs = checks_for(Expect(), "r", "reached", Metrics(1.0, 0.3, 0.01, 0.004), 9.0, 30.0, 0)
    >>> [(c.check, c.passed) for c in cs]
    [('outcome', True), ('goal_error_m', True), ('sim_time_s', True), ('contacts', True)]
    """
    out = [Check("outcome", expect.outcome, outcome, outcome == expect.outcome, robot)]
    if expect.outcome == "no_path":
        moved = metrics.driven_length_m
        out.append(Check("driven_length_m", 0.01, moved, moved < 0.01, robot))
    else:
        out.append(
            Check(
                "goal_error_m",
                expect.goal_tolerance_m,
                metrics.goal_error_m,
                _le(metrics.goal_error_m, expect.goal_tolerance_m),
                robot,
            )
        )
        out.append(Check("sim_time_s", limit_s, drive_s, drive_s <= limit_s + 1e-9, robot))
        if expect.min_clearance_m is not None:
            c = metrics.min_clearance_m
            out.append(
                Check(
                    "min_clearance_m",
                    expect.min_clearance_m,
                    c,
                    math.isfinite(c) and c >= expect.min_clearance_m,
                    robot,
                )
            )
        if expect.max_cross_track_m is not None:
            out.append(
                Check(
                    "max_cross_track_m",
                    expect.max_cross_track_m,
                    metrics.max_cross_track_m,
                    _le(metrics.max_cross_track_m, expect.max_cross_track_m),
                    robot,
                )
            )
    out.append(Check("contacts", 0, contacts, contacts == 0, robot))
    if paths:
        out += path_checks(expect, robot, paths, safety_radius_m)
    return out


def path_checks(
    expect: Expect, robot: str, paths: Sequence[PathFacts], safety_radius_m: float
) -> list[Check]:
    """``path_start``, ``path_goal``, ``path_connected``, ``path_clearance`` over every path of a
    robot (the worst value of each), then ``path_g1`` and ``max_path_curvature_per_m`` where
    ``expect`` asks for them.

    >>> f = PathFacts(0.0, 0.0, 0.0, 0.25, 1.2, 0.0)
    >>> [c.check for c in path_checks(Expect(path_g1=True), "r", [f], 0.22) if not c.passed]
    ['path_g1']
    """
    start = max(f.start_error_m for f in paths)
    goal = max(f.goal_error_m for f in paths)
    gap = max(f.max_gap_m for f in paths)
    clearance = min(f.min_clearance_m for f in paths)
    floor = safety_radius_m - PATH_TOLERANCE_M
    out = [
        Check("path_start", PATH_START_TOLERANCE_M, start, _le(start, PATH_START_TOLERANCE_M), robot),
        Check("path_goal", PATH_TOLERANCE_M, goal, _le(goal, PATH_TOLERANCE_M), robot),
        Check("path_connected", PATH_TOLERANCE_M, gap, _le(gap, PATH_TOLERANCE_M), robot),
        Check("path_clearance", floor, clearance, math.isfinite(clearance) and clearance >= floor, robot),
    ]
    if expect.path_g1 is not None:
        g1 = all(f.g1 for f in paths)
        out.append(
            Check("path_g1", str(expect.path_g1).lower(), str(g1).lower(), g1 or not expect.path_g1, robot)
        )
    if expect.max_path_curvature_per_m is not None:
        k = max(f.max_curvature_per_m for f in paths)
        out.append(
            Check(
                "max_path_curvature_per_m",
                expect.max_path_curvature_per_m,
                k,
                _le(k, expect.max_path_curvature_per_m),
                robot,
            )
        )
    return out


def feed(judge: RobotJudge, samples: Sequence[Any], contacts: Sequence[Any]) -> int:
    """Feed ``samples`` (judged poses: ``tick, t, x, y, vx, vy, w_rad_s``) in order. A contact
    (``tick, other``) with a tick at or before a sample's decides *collision* first, then the
    sample's own footprint touching the world (``judge.footprint``; None: contact messages only).
    Returns how many samples were fed (it stops at the verdict)."""
    if judge.outcome is not None or not samples:
        return 0
    fp = judge.footprint
    touching = fp.touching([(g.x, g.y) for g in samples]) if fp is not None else None
    fed = 0
    for i, g in enumerate(samples):
        if judge.outcome is not None:
            break
        hit = next((c for c in contacts if c.tick <= g.tick), None)
        if hit is not None:
            judge.decide("collision", hit.other, hit.tick)
        elif touching is not None and touching[i] is not None:
            judge.decide("collision", str(touching[i]), g.tick)
        judge.feed(g.tick, g.t, g.x, g.y, g.vx, g.vy, g.w_rad_s)
        fed += 1
    return fed


#: Sim time [s] of odometry, with no ground truth at all, after which a robot is judged from its
#: odometry. Both come each tick from one publisher, ground truth right after odometry, so a
#: simulator that publishes ground truth has done so long before.
ODOMETRY_AFTER_S = 0.1


def judged_source(truth_samples: int, odom_times: Sequence[float]) -> JudgedFrom | None:
    """What a robot is judged from: ``ground_truth`` once any has arrived, ``odometry`` once its
    odometry (sample times ``odom_times``, in order) spans :data:`ODOMETRY_AFTER_S` of sim time
    without any ground truth, None while it cannot tell yet.

    >>> judged_source(1, []), judged_source(0, [0.0, 0.02]), judged_source(0, [0.0, 0.06, 0.1])
    ('ground_truth', None, 'odometry')
    """
    if truth_samples > 0:
        return "ground_truth"
    if len(odom_times) >= 2 and odom_times[-1] - odom_times[0] >= ODOMETRY_AFTER_S - 1e-9:
        return "odometry"
    return None


def odometry_as_pose(odom: Any) -> Any:
    """An Odometry sample as the judge takes a pose (``vx``, ``vy`` from its speed and heading)."""
    return _Pose(
        odom.tick,
        odom.t,
        odom.x,
        odom.y,
        odom.yaw,
        odom.v_m_s * math.cos(odom.yaw),
        odom.v_m_s * math.sin(odom.yaw),
        odom.w_rad_s,
    )


@dataclass(frozen=True)
class _Pose:
    tick: int
    t: float  # [s]
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    vx: float  # [m/s]
    vy: float  # [m/s]
    w_rad_s: float


@dataclass
class RobotRecord:
    """Everything seen of one robot, ground truth cut at its verdict, for :func:`summarise`."""

    robot: str
    goal: tuple[float, float]
    truth: Sequence[Any] = ()  # judged samples (tick, t, x, y, vx, vy, w_rad_s) in tick order
    truth_raw: Sequence[bytes] = ()  # the same samples as received (the run's fingerprint)
    judged_from: JudgedFrom = "ground_truth"  # what ``truth`` is
    contacts: Sequence[Any] = ()  # (tick, other)
    watchdogs: Sequence[Any] = ()  # (tick, ...)
    disturbances: Sequence[Any] = ()  # DisturbanceEvents (tick, one count per DISTURBANCE_COUNTS name)
    planned_length_m: float = 0.0
    planned_points: NDArray[np.float64] | None = None  # the planned path sampled every 5 mm
    controller_done: bool = False
    limit_s: float = math.nan
    judge: RobotJudge | None = None
    #: every path that arrived for the goal: its segments and the robot's position then [m]
    paths: Sequence[tuple[Sequence[Segment], tuple[float, float]]] = ()


@dataclass(frozen=True)
class RunFacts:
    """What the process around the run knows: how it ended if it ended early, wall times, where."""

    outcome: str = ""  # "" when every robot got a verdict; else failed | interrupted | timeout
    reason: str = ""
    lost: tuple[str, ...] = ()
    missed_deadlines: int = 0
    wall_time_s: float = 0.0
    drive_wall_s: float = 0.0
    endpoint: str = ""
    prefix: str = ""


@dataclass
class RobotSummary:
    """One robot's outcome and metrics, measured on the simulator's ground truth."""

    robot: str
    reached: bool
    outcome: str  # reached | stopped_short | no_path | collision | timeout | interrupted | failed
    reason: str
    controller_done: bool  # the controller said "done" (reported, decides nothing)
    planned_length_m: float
    driven_length_m: float
    min_clearance_m: float  # robot centre vs the raw obstacles and walls
    max_cross_track_m: float  # ground truth vs the planned path
    goal_error_m: float  # ground truth vs the scenario's goal
    time_limit_s: float  # [sim s] of the drive
    drive_sim_s: float  # [sim s] from the start of the drive to the verdict
    contacts: int
    watchdog_events: int
    ticks: int  # the tick the verdict fell on
    judged_from: str = "ground_truth"  # ground_truth | odometry: the pose the verdict was judged on
    paths_checked: int = 0  # paths that arrived for the goal (each one measured)
    path_min_clearance_m: float = math.nan  # [m] the least clearance of those paths
    path_g1: bool | None = None  # every path G1 (None: no path)
    max_path_curvature_per_m: float = math.nan  # [1/m] over those paths (0: lines only)
    # what the scenario's disturbances applied up to the verdict (DISTURBANCE_COUNTS, 0 without)
    disturbances: dict[str, int] = field(default_factory=dict)


@dataclass
class RunSummary:
    """What ``run --json`` prints. With several robots the top-level metrics are the worst (or
    the total) over the robots, and ``robots`` lists each one. ``passed`` is the exit code's
    basis: every entry of ``checks`` held."""

    scenario: str
    passed: bool
    reached: bool
    outcome: str
    reason: str
    checks: list[dict[str, Any]]
    sim_time_s: float
    wall_time_s: float
    planned_length_m: float
    driven_length_m: float
    min_clearance_m: float
    max_cross_track_m: float
    goal_error_m: float
    contacts: int
    watchdog_events: int
    missed_deadlines: int  # lockstep ticks whose command came late (a run with misses may not repeat)
    safety_radius_m: float
    ticks: int
    drive_sim_s: float  # sim time from the start of the drive to the last verdict
    drive_wall_s: float  # wall time of the same span (the lockstep loop's own speed)
    controller_done: bool
    truth_sha256: str  # over the ground-truth payloads up to each robot's verdict, in order
    endpoint: str
    prefix: str
    lost: list[str]  # parts that went away during the drive (e.g. "planner")
    robots: list[RobotSummary]
    judged_from: str = "ground_truth"  # odometry when any robot was judged from odometry
    path_g1: bool | None = None  # every robot's every path G1 (None: no path)
    max_path_curvature_per_m: float = math.nan  # [1/m] the largest over every robot's paths
    disturbances: dict[str, int] = field(default_factory=dict)  # summed over the robots


def _robot_summary(
    world: World,
    expect: Expect,
    rec: RobotRecord,
    run: RunFacts,
    digest: Any,
    safety_radius_m: float,
    field: ClearanceField | None,
) -> tuple[RobotSummary, list[Check]]:
    judge, truth = rec.judge, list(rec.truth)
    last_tick = truth[-1].tick if truth else 0
    n_contacts = sum(1 for c in rec.contacts if c.tick <= last_tick)
    n_watchdog = sum(1 for w in rec.watchdogs if w.tick <= last_tick)
    for payload in rec.truth_raw:
        digest.update(payload + b"\n")
    if judge is not None and judge.outcome is not None:
        outcome, reason = str(judge.outcome), judge.reason
    else:
        outcome, reason = run.outcome or "failed", run.reason
    xy = np.array([(g.x, g.y) for g in truth], dtype=float).reshape(-1, 2)
    metrics = measure(world, xy, rec.goal, rec.planned_points) if truth else Metrics()
    t0 = judge.t0 if judge is not None and judge.t0 is not None else (truth[0].t if truth else 0.0)
    drive_s = truth[-1].t - t0 if truth else 0.0
    facts = [path_facts(world, segs, xy0, rec.goal, field) for segs, xy0 in rec.paths] if rec.paths else []
    checks = checks_for(
        expect, rec.robot, outcome, metrics, drive_s, rec.limit_s, n_contacts, facts, safety_radius_m
    )
    summary = RobotSummary(
        robot=rec.robot,
        reached=outcome == "reached",
        outcome=outcome,
        reason=reason,
        controller_done=rec.controller_done,
        planned_length_m=rec.planned_length_m,
        driven_length_m=metrics.driven_length_m,
        min_clearance_m=metrics.min_clearance_m,
        max_cross_track_m=metrics.max_cross_track_m,
        goal_error_m=metrics.goal_error_m,
        time_limit_s=rec.limit_s,
        drive_sim_s=drive_s,
        contacts=n_contacts,
        watchdog_events=n_watchdog,
        ticks=last_tick,
        judged_from=rec.judged_from,
        paths_checked=len(facts),
        path_min_clearance_m=min((f.min_clearance_m for f in facts), default=math.nan),
        path_g1=all(f.g1 for f in facts) if facts else None,
        max_path_curvature_per_m=max((f.max_curvature_per_m for f in facts), default=math.nan),
        disturbances=disturbance_counts(rec.disturbances, last_tick),
    )
    return summary, checks


def disturbance_counts(events: Sequence[Any], last_tick: int) -> dict[str, int]:
    """The counts of the DisturbanceEvents up to tick ``last_tick`` (the verdict's), summed.

    >>> from types import SimpleNamespace as E
    >>> counts = dict.fromkeys(DISTURBANCE_COUNTS, 0)
    >>> disturbance_counts([E(tick=3, **{**counts, "commands_lost": 1})] * 2, 3)["commands_lost"]
    2
    """
    out = dict.fromkeys(DISTURBANCE_COUNTS, 0)
    for event in events:
        if event.tick <= last_tick:
            for name in DISTURBANCE_COUNTS:
                out[name] += getattr(event, name)
    return out


def summarise(
    name: str,
    world: World,
    expect: Expect,
    safety_radius_m: float,
    records: Sequence[RobotRecord],
    facts: RunFacts = RunFacts(),
) -> RunSummary:
    """The run's summary from what was recorded: the one implementation behind ``run``,
    ``launch`` and ``simulate``. A function of its inputs only (wall times come in ``facts``)."""
    digest = hashlib.sha256()
    per_robot: list[RobotSummary] = []
    checks: list[Check] = []
    field = clearance_field(world) if any(rec.paths for rec in records) else None
    for rec in records:
        s, c = _robot_summary(world, expect, rec, facts, digest, safety_radius_m, field)
        per_robot.append(s)
        checks.extend(c)
    if facts.outcome:  # the whole run ended early
        outcome, reason = facts.outcome, facts.reason
        checks.append(Check("run", "complete", facts.outcome, False))
    else:
        worst = next((s for s in per_robot if s.outcome != expect.outcome), per_robot[0])
        outcome, reason = worst.outcome, worst.reason
    if facts.lost:
        reason = (reason + "; " if reason else "") + ", ".join(facts.lost) + " exited during the drive"
    sim_time = max(s.drive_sim_s for s in per_robot)
    return RunSummary(
        scenario=name,
        passed=all(c.passed for c in checks),
        reached=all(s.reached for s in per_robot),
        outcome=outcome,
        reason=reason,
        checks=[asdict(c) for c in checks],
        sim_time_s=sim_time,
        wall_time_s=facts.wall_time_s,
        planned_length_m=sum(s.planned_length_m for s in per_robot),
        driven_length_m=sum(s.driven_length_m for s in per_robot),
        min_clearance_m=min(s.min_clearance_m for s in per_robot),
        max_cross_track_m=max(s.max_cross_track_m for s in per_robot),
        goal_error_m=max(s.goal_error_m for s in per_robot),
        contacts=sum(s.contacts for s in per_robot),
        watchdog_events=sum(s.watchdog_events for s in per_robot),
        missed_deadlines=facts.missed_deadlines,
        safety_radius_m=safety_radius_m,
        ticks=max(s.ticks for s in per_robot),
        drive_sim_s=sim_time,
        drive_wall_s=facts.drive_wall_s,
        controller_done=all(s.controller_done for s in per_robot),
        truth_sha256=digest.hexdigest(),
        endpoint=facts.endpoint,
        prefix=facts.prefix,
        lost=list(facts.lost),
        robots=per_robot,
        judged_from="odometry" if any(s.judged_from == "odometry" for s in per_robot) else "ground_truth",
        path_g1=None
        if all(s.path_g1 is None for s in per_robot)
        else all(s.path_g1 is not False for s in per_robot),
        max_path_curvature_per_m=max(
            (s.max_path_curvature_per_m for s in per_robot if s.paths_checked), default=math.nan
        ),
        disturbances={name: sum(s.disturbances[name] for s in per_robot) for name in DISTURBANCE_COUNTS},
    )


def finite_or_null(value: object) -> object:
    """Strict JSON: a metric that could not be measured (no path, no motion: NaN) is null.

    >>> finite_or_null({"a": [1.0, float("nan")]})
    {'a': [1.0, None]}
    """
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_null(v) for v in value]
    return value


def summary_json(s: RunSummary) -> str:
    """What ``run --json`` and ``report --json`` print: one strict JSON object."""
    return json.dumps(finite_or_null(asdict(s)), allow_nan=False)


def summary_text(s: RunSummary) -> str:
    """What ``run`` and ``report`` print for a person: outcome, speed, metrics, failed checks."""
    rt = s.drive_sim_s / s.drive_wall_s if s.drive_wall_s > 0 else math.nan
    lines = [
        f"{printable(s.scenario)}: {s.outcome.upper()}"
        + (f" ({printable(s.reason)})" if s.reason else "")
        + ("" if s.passed else "  [FAILED]"),
        f"  drove {s.drive_sim_s:.2f} s of sim time in {s.drive_wall_s:.2f} s ({rt:.1f}x real time),"
        f" {s.ticks} ticks; {s.wall_time_s:.2f} s wall with start-up",
        f"  planned {s.planned_length_m:.3f} m, driven {s.driven_length_m:.3f} m",
        f"  min clearance {s.min_clearance_m:.3f} m (R = {s.safety_radius_m:.3f} m),"
        f" max cross-track {s.max_cross_track_m:.4f} m",
        f"  goal error {s.goal_error_m:.4f} m, contacts {s.contacts}, watchdog events {s.watchdog_events}",
    ]
    if s.judged_from != "ground_truth":
        lines.append(f"  judged from {s.judged_from} (no ground truth)")
    for c in s.checks:
        if not c["passed"]:
            who = f"{printable(c['robot'])}: " if c["robot"] else ""
            lines.append(f"  check failed: {who}{c['check']} = {c['value']} (limit {c['limit']})")
    if len(s.robots) > 1:
        for r in s.robots:
            lines.append(
                f"  {printable(r.robot)}: {r.outcome}"
                + (f" ({printable(r.reason)})" if r.reason else "")
                + f", driven {r.driven_length_m:.3f} m, cross-track {r.max_cross_track_m:.4f} m,"
                f" goal error {r.goal_error_m:.4f} m, contacts {r.contacts}"
            )
    return "\n".join(lines)
