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
* collided (**collision**) at the tick of its first contact: a contact message, the judged
  pose's footprint (a circle of the robot's footprint radius) within ``CONTACT_TOLERANCE_M`` of
  an obstacle or wall of the world (:class:`Footprint`), or within ``CONTACT_TOLERANCE_M`` of
  another robot's footprint at the same tick, whichever comes first. Two robots that touch both
  end as *collision*, each with the other named in its reason (``robot:<name>``);
* **timeout** when the drive's sim time passes the time limit (:func:`time_limit`);
* **no_path** when the planner answered its goal with a typed refusal (the drive never starts).

Every path that arrives is measured too (:mod:`turnpath_hil.path_check`): the planner under test
fails the run with a path that does not start at the robot, end at the goal, hang together or keep
the clearance R.

Every sample is judged on the samples up to it only, so the tick at which the verdict falls, and
so every metric measured up to it, is a function of the ground-truth stream: the same stream
gives the same verdict, whatever the wall clock did. One :class:`Referee` applies these rules to
every robot of a run, the same for ``run``, ``simulate()`` and ``report``.

>>> judge = RobotJudge(goal=(1.0, 0.0), tolerance_m=0.05, limit_s=60.0)
>>> for k in range(20):
...     judge.feed(k, k * 0.02, 1.0, 0.01, 0.0, 0.0, 0.0)
>>> judge.outcome, judge.tick
(<Outcome.REACHED: 'reached'>, 10)
"""

from __future__ import annotations

import enum
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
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
    "Outcome",
    "Referee",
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
    "robot_separation",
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


class Outcome(str, enum.Enum):
    """How a robot's drive (or a whole run) ended. A ``str``: it compares equal to its value and
    is its value in JSON, ``str()`` and f-strings (``run --json`` prints the same text as ever).

    >>> Outcome("collision") is Outcome.COLLISION, f"{Outcome.REACHED}", Outcome.NO_PATH == "no_path"
    (True, 'reached', True)
    """

    REACHED = "reached"
    STOPPED_SHORT = "stopped_short"
    COLLISION = "collision"
    TIMEOUT = "timeout"
    NO_PATH = "no_path"
    FAILED = "failed"  # the run ended early: a part did not come up or died
    INTERRUPTED = "interrupted"  # the run ended early: a signal, or stop()

    __str__ = str.__str__  # the value (f-strings too: Enum.__format__ uses str() from 3.12)


#: The prefix of a ContactEvent's ``other`` (and a collision's reason) naming another robot.
ROBOT_CONTACT = "robot:"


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
    min_robot_separation_m: float | None = None  # [m] between any two robots' footprints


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
            self.decide(Outcome.REACHED, "", tick)
        elif (
            self._rest_since is not None
            and not near
            and t - max(self._rest_since, self.t0) >= self.stall_s - eps
        ):
            what = "stopped" if self._moved else "never moved"
            self.decide(
                Outcome.STOPPED_SHORT,
                f"{what} {error:.3f} m from the goal (tolerance {self.tolerance_m:g} m): at rest for"
                f" {STALL_S:g} s of sim time",
                tick,
            )
        elif t - self.t0 > self.limit_s + eps:
            self.decide(Outcome.TIMEOUT, f"goal not reached after {self.limit_s:.1f} s of sim time", tick)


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
    *,
    robots_touched: Sequence[str] = (),
    robot_separation_m: float = math.nan,
) -> list[Check]:
    """Every expectation of ``expect`` checked against one robot's outcome and metrics, and every
    path it was sent (``paths``, measured by :func:`turnpath_hil.path_check.path_facts`) against
    the rules of a valid path (each check holds the worst of them). ``robots_touched``: the other
    robots it collided with (a failed ``robot_contact`` check naming them);
    ``robot_separation_m``: its closest approach to any other robot (:func:`robot_separation`),
    checked against ``expect.min_robot_separation_m`` when that is set.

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
    if robots_touched:
        out.append(Check("robot_contact", "none", ", ".join(robots_touched), False, robot))
    if expect.min_robot_separation_m is not None:
        sep, floor = robot_separation_m, expect.min_robot_separation_m
        out.append(
            Check("min_robot_separation_m", floor, sep, math.isfinite(sep) and sep >= floor - 1e-12, robot)
        )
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


def feed(
    judge: RobotJudge,
    samples: Sequence[Any],
    contacts: Sequence[Any],
    robots_touching: Sequence[str | None] | None = None,
) -> int:
    """Feed ``samples`` (judged poses: ``tick, t, x, y, vx, vy, w_rad_s``) in order. A contact
    (``tick, other``) with a tick at or before a sample's decides *collision* first, then the
    sample's own footprint touching the world (``judge.footprint``; None: contact messages only),
    then ``robots_touching[i]``: the other robot sample ``i``'s footprint touches at its tick
    (``robot:<name>``, from :class:`Referee`; None: no robot). Returns how many samples were fed
    (it stops at the verdict)."""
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
            judge.decide(Outcome.COLLISION, hit.other, hit.tick)
        elif touching is not None and touching[i] is not None:
            judge.decide(Outcome.COLLISION, str(touching[i]), g.tick)
        elif robots_touching is not None and robots_touching[i] is not None:
            judge.decide(Outcome.COLLISION, str(robots_touching[i]), g.tick)
        judge.feed(g.tick, g.t, g.x, g.y, g.vx, g.vy, g.w_rad_s)
        fed += 1
    return fed


class Referee:
    """The one referee of a run: every robot's :class:`RobotJudge`, fed by one rule wherever the
    samples come from (the launcher's drive live, ``simulate()`` tick by tick, ``report`` from a
    recording).

    Callers :meth:`offer` each robot's judged poses (ground truth, or odometry as poses) and
    contact events as they arrive, every sample once and in tick order, and call :meth:`judge`.
    A sample is judged once the robot's stream holds the next one: one publisher sends every
    message of tick k (every robot's, contacts included) before any of tick k + 1, so by then
    the tick is complete. ``judge(complete=True)`` judges the last sample too (a recording of a
    run that ended with every verdict in). Besides each judge's own rules, a sample whose
    footprint (``radii``, default each judge's footprint radius) is within
    ``CONTACT_TOLERANCE_M`` of another robot's at the same tick ends it as *collision* with
    ``robot:<that robot>``; the other robot, judged on its own sample of that tick, ends the same
    way. A robot keeps being offered after its verdict: the others still judge against where it is.

    >>> a = RobotJudge(goal=(5.0, 0.0), tolerance_m=0.05, limit_s=60.0)
    >>> b = RobotJudge(goal=(0.0, 0.0), tolerance_m=0.05, limit_s=60.0)
    >>> ref = Referee({"a": a, "b": b}, radii={"a": 0.35, "b": 0.35})
    >>> from types import SimpleNamespace as P
    >>> def at(k, x):
    ...     return P(tick=k, t=k * 0.02, x=x, y=0.0, vx=1.0, vy=0.0, w_rad_s=0.0)
    >>> for k in range(4):
    ...     ref.offer("a", [at(k, 1.0 + 0.1 * k)])
    ...     ref.offer("b", [at(k, 2.0 - 0.1 * k)])
    ...     ref.judge()
    >>> [(str(j.outcome), j.reason, j.tick) for j in (a, b)]
    [('collision', 'robot:b', 2), ('collision', 'robot:a', 2)]
    """

    def __init__(self, judges: Mapping[str, RobotJudge], radii: Mapping[str, float] | None = None) -> None:
        self.judges = dict(judges)
        given = radii or {}
        #: footprint radius [m] of each robot for robot-robot contact (None: not checked for it)
        self.radii: dict[str, float | None] = {
            name: given.get(name, j.footprint.radius_m if j.footprint is not None else None)
            for name, j in self.judges.items()
        }
        self.offered = dict.fromkeys(self.judges, 0)  # samples offered per robot
        self.judged = dict.fromkeys(self.judges, 0)  # samples fed to each judge (behind its verdict)
        self._pending: dict[str, list[Any]] = {name: [] for name in self.judges}
        self._contacts: dict[str, list[Any]] = {name: [] for name in self.judges}
        self._at: dict[str, dict[int, tuple[float, float]]] = {name: {} for name in self.judges}

    def offer(self, robot: str, samples: Sequence[Any] = (), contacts: Sequence[Any] = ()) -> None:
        """The next judged poses (in tick order) and contact events of ``robot``."""
        self.offered[robot] += len(samples)
        self._contacts[robot].extend(contacts)
        at = self._at[robot]
        for g in samples:
            at[g.tick] = (g.x, g.y)
        if self.judges[robot].outcome is None:
            self._pending[robot].extend(samples)

    @property
    def done(self) -> bool:
        """Every robot has its verdict."""
        return all(j.outcome is not None for j in self.judges.values())

    def count(self, robot: str) -> int:
        """The samples behind ``robot``'s summary: those up to its verdict, else every one offered."""
        return self.judged[robot] if self.judges[robot].outcome is not None else self.offered[robot]

    def judge(self, complete: bool = False) -> None:
        """Judge every sample whose tick is complete (``complete``: every sample offered)."""
        for name, judge in self.judges.items():
            pending = self._pending[name]
            ready = pending if complete else pending[:-1]
            if judge.outcome is not None or not ready:
                continue
            fed = feed(judge, ready, self._contacts[name], self._robots_touching(name, ready))
            self.judged[name] += fed
            del pending[: len(pending) if judge.outcome is not None else fed]
        self._forget()

    def _robots_touching(self, name: str, samples: Sequence[Any]) -> list[str | None] | None:
        mine = self.radii[name]
        others = [(o, r) for o, r in self.radii.items() if o != name and r is not None]
        if mine is None or not others:
            return None
        out: list[str | None] = []
        for g in samples:
            hit = None
            for other, radius in others:
                xy = self._at[other].get(g.tick)
                if (
                    xy is not None
                    and math.hypot(g.x - xy[0], g.y - xy[1]) <= mine + radius + CONTACT_TOLERANCE_M
                ):
                    hit = f"{ROBOT_CONTACT}{other}"
                    break
            out.append(hit)
        return out

    def _forget(self) -> None:
        """Drop the positions no undecided robot can be judged against any more: those before the
        next tick each undecided robot will be judged on."""
        needed = []
        for name, judge in self.judges.items():
            if judge.outcome is not None:
                continue
            pending, at = self._pending[name], self._at[name]
            if pending:
                needed.append(pending[0].tick)
            elif at:
                needed.append(max(at) + 1)
            else:
                return  # nothing of it yet: it may begin at any tick
        oldest = min(needed, default=None)
        for at in self._at.values():
            for tick in [t for t in at if oldest is None or t < oldest]:
                del at[tick]


def robot_separation(a: Sequence[Any], b: Sequence[Any], radius_a_m: float, radius_b_m: float) -> float:
    """The closest approach [m] of two robots' footprints over the ticks both were judged at:
    centre distance minus both radii (0: touching, negative: overlapping); NaN without a common
    tick. ``a`` and ``b`` are judged poses (``tick, x, y``).

    >>> from types import SimpleNamespace as P
    >>> a = [P(tick=k, x=0.1 * k, y=0.0) for k in range(5)]
    >>> b = [P(tick=k, x=2.0 - 0.1 * k, y=0.0) for k in range(3)]
    >>> round(robot_separation(a, b, 0.2, 0.2), 3)
    1.2
    """
    where = {g.tick: (g.x, g.y) for g in b}
    pairs = [(g.x, g.y, *where[g.tick]) for g in a if g.tick in where]
    if not pairs:
        return math.nan
    d = np.asarray(pairs, dtype=float)
    return float(np.min(np.hypot(d[:, 0] - d[:, 2], d[:, 1] - d[:, 3]))) - radius_a_m - radius_b_m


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

    outcome: Outcome | None = None  # None when every robot got a verdict; else failed | interrupted | timeout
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
    outcome: Outcome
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
    #: [m] closest approach of its footprint to another robot's (robot_separation; None: alone)
    min_robot_separation_m: float | None = None


@dataclass
class RunSummary:
    """What ``run --json`` prints. The top-level metrics are the worst (or the total) over the
    robots, and ``robots`` lists each one. ``passed`` is the exit code's
    basis: every entry of ``checks`` held."""

    scenario: str
    passed: bool
    reached: bool
    outcome: Outcome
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
    #: [m] closest approach between any two robots' footprints (None with one robot)
    min_robot_separation_m: float | None = None


def _robot_summary(
    world: World,
    expect: Expect,
    rec: RobotRecord,
    run: RunFacts,
    digest: Any,
    safety_radius_m: float,
    field: ClearanceField | None,
    separation_m: float | None,
) -> tuple[RobotSummary, list[Check]]:
    judge, truth = rec.judge, list(rec.truth)
    last_tick = truth[-1].tick if truth else 0
    n_contacts = sum(1 for c in rec.contacts if c.tick <= last_tick)
    n_watchdog = sum(1 for w in rec.watchdogs if w.tick <= last_tick)
    for payload in rec.truth_raw:
        digest.update(payload + b"\n")
    if judge is not None and judge.outcome is not None:
        outcome, reason = Outcome(judge.outcome), judge.reason
    else:
        outcome, reason = run.outcome or Outcome.FAILED, run.reason
    # the other robots it touched: contact messages up to the verdict, and the verdict's own reason
    touching = [c.other for c in rec.contacts if c.tick <= last_tick]
    if outcome == Outcome.COLLISION:
        touching.append(reason)
    robots_touched = list(
        dict.fromkeys(o[len(ROBOT_CONTACT) :] for o in touching if str(o).startswith(ROBOT_CONTACT))
    )
    xy = np.array([(g.x, g.y) for g in truth], dtype=float).reshape(-1, 2)
    metrics = measure(world, xy, rec.goal, rec.planned_points) if truth else Metrics()
    t0 = judge.t0 if judge is not None and judge.t0 is not None else (truth[0].t if truth else 0.0)
    drive_s = truth[-1].t - t0 if truth else 0.0
    facts = [path_facts(world, segs, xy0, rec.goal, field) for segs, xy0 in rec.paths] if rec.paths else []
    checks = checks_for(
        expect,
        rec.robot,
        outcome,
        metrics,
        drive_s,
        rec.limit_s,
        n_contacts,
        facts,
        safety_radius_m,
        robots_touched=robots_touched,
        robot_separation_m=math.nan if separation_m is None else separation_m,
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
        min_robot_separation_m=separation_m,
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
    separation = _separations(records)
    for rec, sep in zip(records, separation, strict=True):
        s, c = _robot_summary(world, expect, rec, facts, digest, safety_radius_m, field, sep)
        per_robot.append(s)
        checks.extend(c)
    if facts.outcome:  # the whole run ended early
        outcome, reason = facts.outcome, facts.reason
        checks.append(Check("run", "complete", facts.outcome, False))
    else:  # the first robot that missed the expected outcome (min: the first of the smallest key)
        worst = min(per_robot, key=lambda s: s.outcome == expect.outcome)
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
        min_robot_separation_m=min((d for d in separation if d is not None), default=None),
    )


def _footprint_radius(rec: RobotRecord) -> float:
    """The radius [m] of a record's footprint (its judge's; 0, the centre, without one)."""
    fp = rec.judge.footprint if rec.judge is not None else None
    return fp.radius_m if fp is not None else 0.0


def _separations(records: Sequence[RobotRecord]) -> list[float | None]:
    """Each robot's closest approach to any other (:func:`robot_separation`; None: no other
    robot judged at a tick it was)."""
    out: list[float | None] = [None] * len(records)
    for (i, a), (j, b) in itertools.combinations(enumerate(records), 2):
        d = robot_separation(a.truth, b.truth, _footprint_radius(a), _footprint_radius(b))
        if math.isfinite(d):
            for k in (i, j):
                known = out[k]
                out[k] = d if known is None else min(known, d)
    return out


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
    """What ``run`` and ``report`` print for a person: the run's outcome, speed and metrics, then
    each robot's line with the checks it failed beneath it, then the run's own failed checks."""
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
    if s.min_robot_separation_m is not None:
        lines.append(f"  closest approach of two robots {s.min_robot_separation_m:.3f} m (footprints)")
    if s.judged_from != "ground_truth":
        lines.append(f"  judged from {s.judged_from} (no ground truth)")
    failed = [c for c in s.checks if not c["passed"]]
    for r in s.robots:
        lines.append(
            f"  {printable(r.robot)}: {r.outcome}"
            + (f" ({printable(r.reason)})" if r.reason else "")
            + f", driven {r.driven_length_m:.3f} m, cross-track {r.max_cross_track_m:.4f} m,"
            f" goal error {r.goal_error_m:.4f} m, contacts {r.contacts}"
        )
        lines += [f"    {_failed_check(c)}" for c in failed if c["robot"] == r.robot]
    lines += [f"  {_failed_check(c)}" for c in failed if c["robot"] not in {r.robot for r in s.robots}]
    return "\n".join(lines)


def _failed_check(c: Mapping[str, Any]) -> str:
    return printable(f"check failed: {c['check']} = {c['value']} (limit {c['limit']})")
