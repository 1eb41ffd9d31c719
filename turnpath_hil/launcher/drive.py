"""One scenario driven over a started :class:`~turnpath_hil.launcher.stack.Stack` (handshake
steps 4-5 of docs/protocol.md, "Under run": goal, path, every controller holding it, resume, judge,
pause), and :func:`run_closed_loop`, a stack and one scenario over it in a row (``turnpath-hil run``).

:class:`ScenarioRun` judges every robot from ground truth through :mod:`turnpath_hil.verdict`
into a :class:`~turnpath_hil.verdict.RunSummary`. It never raises for what happens to the drive
(a dead child, a timeout, a signal): those are the summary's outcome. :func:`drive_scenario` can
be called again on the same stack (after the simulator was loaded and reset, with the next
``goal_seq``) for a sweep that keeps its processes.
"""

from __future__ import annotations

import functools
import logging
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh
from numpy.typing import NDArray

from turnpath_hil.bus import Keys, decode, encode
from turnpath_hil.bus.convert import planned_path, run_info, segments_of
from turnpath_hil.bus.messages import GoalRequest, PathMessage, SimStatus
from turnpath_hil.errors import Interrupted, MessageError, NodeError, RunEnded, TurnpathError
from turnpath_hil.launcher.children import SimStart, wait_until
from turnpath_hil.launcher.monitor import Monitor
from turnpath_hil.launcher.stack import Stack, StackRobot
from turnpath_hil.nodes.common import ServiceError, call_service, declare_publisher
from turnpath_hil.path_check import clearance_field
from turnpath_hil.robot_model import RobotModel
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario
from turnpath_hil.verdict import (
    Footprint,
    JudgedFrom,
    Outcome,
    Referee,
    RobotJudge,
    RobotRecord,
    RunFacts,
    RunSummary,
    drive_limit,
    judged_source,
    odometry_as_pose,
    stall_limit,
    summarise,
)

__all__ = ["EarlyEnd", "RobotTrack", "ScenarioRun", "drive_scenario", "run_closed_loop"]

log = logging.getLogger(__name__)

GOAL_RESEND_S = 1.0  # a goal nobody answered is sent again after this much wall time


@dataclass(frozen=True)
class EarlyEnd:
    """How a run ended before every robot had its verdict: the outcome of the whole run
    (``failed``, ``interrupted`` or ``timeout``) and why."""

    outcome: Outcome
    reason: str


@dataclass(frozen=True)
class RobotTrack:
    """What a drawing of one robot's drive needs, as data: where it drove and what it was sent."""

    robot: str
    start: tuple[float, float]  # [m] its first judged position (its start before any pose)
    goal: tuple[float, float]  # [m] the goal of its latest path (the scenario's before any)
    trajectory: NDArray[np.float64] | None  # (N, 2) [m] ground truth as received; None: none came
    path: PathMessage | None  # the latest path for the goal


@dataclass
class _Robot:
    part: StackRobot
    model: RobotModel
    goal: tuple[float, float]
    start: tuple[float, float]  # [m] where the scenario puts it (its position before any pose)
    judge: RobotJudge | None = None
    skip: int = 0  # judged samples from before the drive (an outside simulator ticks early)
    odom_skip: int = 0  # the same for odometry (``skip`` becomes it when odometry is judged)
    source: JudgedFrom | None = None  # what is judged, once known (judged_source)
    contacts_offered: int = 0  # contact events handed to the referee
    limit_s: float = math.nan

    @property
    def keys(self) -> Keys:
        return self.part.keys

    @property
    def monitor(self) -> Monitor | None:
        return self.part.monitor


class ScenarioRun:
    """One scenario driven over a :class:`Stack`: the per-robot judges and how the run ended."""

    def __init__(self, stack: Stack, sc: Scenario, goal_seq: int = 1) -> None:
        cfg = stack.cfg
        names = [cfg.bus_name(r.name) for r in sc.robots]
        if names != [r.keys.robot for r in stack.robots]:
            raise TurnpathError(f"{sc.source}: robots {names} are not the stack's")
        self.robots = []
        for part, spec in zip(stack.robots, sc.robots, strict=True):
            goal = cfg.goal_of(spec.name, spec.goal)
            if goal is None:
                raise TurnpathError(
                    f"{sc.source}: goal: no goal for robot {part.keys.robot!r}; pass --goal X Y"
                )
            start = (spec.start.x, spec.start.y)
            self.robots.append(_Robot(part, spec.model, (float(goal[0]), float(goal[1])), start))
        self.stack = stack
        self.scenario = sc
        self.goal_seq = goal_seq
        self.ended: EarlyEnd | None = None  # set when the run ended before every verdict
        self.referee: Referee | None = None  # once every path is in
        self.drive: tuple[float, float] | None = None  # (wall, sim) when the drive started
        self.ended_wall = 0.0
        self.missed_deadlines = 0

    def end_early(self, exc: BaseException) -> None:
        """Record what ended the run early (from :meth:`Stack.start` or the drive)."""
        if isinstance(exc, RunEnded):
            self.ended = EarlyEnd(Outcome(exc.outcome), exc.reason)
        elif isinstance(exc, Interrupted):
            self.ended = EarlyEnd(Outcome.INTERRUPTED, "stopped by a signal")
        else:
            self.ended = EarlyEnd(Outcome.FAILED, str(exc))
        if not self.ended_wall:
            self.ended_wall = time.monotonic()

    def run(self, t0: float | None = None) -> None:
        """Goal, path, every controller holding it, resume, judge until every robot has its
        verdict, pause. ``wall_timeout_s`` counts from ``t0`` (default: now). Never raises for
        what happens to the drive: it ends in :attr:`ended`."""
        t0 = time.monotonic() if t0 is None else t0
        try:
            self._drive(t0)
        except NodeError as exc:  # Interrupted, a part that failed
            self.end_early(exc)
        if not self.ended_wall:
            self.ended_wall = time.monotonic()

    def _drive(self, t0: float) -> None:
        stack, sc, cfg, robots = self.stack, self.scenario, self.stack.cfg, self.robots
        session, children, tokens, changed, stop = (
            stack.session,
            stack.children,
            stack.tokens,
            stack.changed,
            stack.stop,
        )
        if session is None or children is None or tokens is None:
            raise NodeError("the stack is not started")
        for r in robots:
            assert r.monitor is not None
            r.monitor.begin(self.goal_seq)
        wall_deadline = t0 + cfg.wall_timeout_s
        put_goal = {r.keys.robot: declare_publisher(session, r.keys.goal) for r in robots}
        sent = 0.0

        def paths_in() -> bool:
            nonlocal sent
            if time.monotonic() - sent > GOAL_RESEND_S:  # resent until a path answers (idempotent)
                for r in robots:
                    if r.monitor is not None and r.monitor.path is None:
                        put_goal[r.keys.robot](encode(GoalRequest(r.goal[0], r.goal[1], seq=self.goal_seq)))
                sent = time.monotonic()
            return all(r.monitor is not None and r.monitor.path is not None for r in robots)

        if not wait_until("paths", paths_in, children, stop, wall_deadline, changed):
            ignored = "; ".join(r.monitor.ignored_paths() for r in robots if r.monitor is not None)
            reason = f"no path within the wall timeout of {cfg.wall_timeout_s:g} s"
            raise RunEnded("timeout", f"{reason}: {ignored}" if ignored else reason)
        driving = []
        judges: dict[str, RobotJudge] = {}
        field = clearance_field(sc.world)
        for r in robots:
            assert r.monitor is not None and r.monitor.path is not None
            path = r.monitor.path
            model = r.model
            limit = drive_limit(sc.expect, cfg.timeout_s, path.length, cfg.speed_m_s, model.max_speed_m_s)
            r.limit_s = limit
            footprint = Footprint(sc.world, model.footprint_radius_m, field)
            # t0: that of the first sample
            judge = RobotJudge(
                r.goal,
                sc.expect.goal_tolerance_m,
                limit_s=limit,
                footprint=footprint,
                stall_s=stall_limit(sc.coordination),
            )
            r.judge = judges[r.keys.robot] = judge
            if path.status == "no_path":
                judge.decide(Outcome.NO_PATH, path.reason, 0)
            else:
                driving.append(r)
        self.referee = referee = Referee(judges)
        info = run_info(
            sc,
            [(r.keys.robot, r.goal, r.limit_s) for r in robots],
            mode="realtime" if cfg.realtime else "lockstep",
            tick_deadline_s=cfg.tick_deadline_s,
            on_miss=cfg.on_miss,
            seed=cfg.seed,
        )
        declare_publisher(session, stack.base.run_info)(encode(info))
        if not driving:
            self.ended_wall = time.monotonic()
            return
        # Hold the clock until every controller has its path (an outside one that says nothing gets a grace).
        grace_deadline = time.monotonic() + cfg.path_grace_s
        for r in driving:
            # ignore: every driving robot has its monitor, and its path (the wait above ends on that)
            seq = r.monitor.path.seq  # type: ignore[union-attr]
            holds = r.monitor.controller_holds  # type: ignore[union-attr]  # its monitor, as above
            external = r.part.external
            limit_at = grace_deadline if external else time.monotonic() + cfg.start_timeout_s
            if (
                not wait_until(
                    "controller path",
                    functools.partial(holds, seq),
                    children,
                    stop,
                    limit_at,
                    changed,
                    allowed_dead=("planner",),  # the path is out: the drive does not need it any more
                )
                and not external
            ):
                raise RunEnded(
                    "failed", f"the controller of {r.keys.robot!r} never reported holding path {seq}"
                )
        try:
            reply = call_service(session, stack.base.sim_service("resume"), timeout_s=5.0)
        except ServiceError as exc:
            raise RunEnded("failed", f"the simulator refused to resume: {exc}") from None
        if reply is None and cfg.sim == "internal":
            raise RunEnded("failed", "the simulator did not answer the resume service")
        if reply is None:  # docs/protocol.md: an outside simulator that serves no resume runs already
            log.info(
                "the outside simulator serves no %s: judged from its next tick",
                stack.base.sim_service("resume"),
            )
        self.drive = (time.monotonic(), 0.0)
        for r in robots:  # judged from here: what an outside simulator published before is not the drive
            assert r.monitor is not None
            with r.monitor.lock:
                outside = cfg.sim == "external"
                r.skip = len(r.monitor.truth) if outside else 0
                r.odom_skip = len(r.monitor.odom) if outside else 0
        own_controllers = {f"controller{r.part.tag}" for r in robots}
        outside_tokens = {r.keys.alive_controller for r in robots if r.part.external}
        while True:
            changed.clear()  # before judging: a sample that comes after it ends the wait at once
            _offer_new_samples(robots, referee)
            referee.judge()
            if referee.done:
                break
            if stop.is_set():
                raise RunEnded("interrupted", "stopped by a signal")
            for name in children.dead():
                if name.startswith("planner"):  # the path is out: the drive can go on without it
                    if name not in stack.lost:
                        stack.lost.append(name)
                        log.warning("%s", children.death_reason(name))
                elif name in own_controllers or name == "sim":
                    raise RunEnded("failed", children.death_reason(name))
            with tokens.lock:
                gone = [k for k in tokens.lost if k in outside_tokens]
            if gone:
                raise RunEnded("failed", f"the outside controller's liveliness token {gone[0]} went away")
            if time.monotonic() > wall_deadline:
                reason = f"no verdict within the wall timeout of {cfg.wall_timeout_s:g} s"
                blind = [
                    r.keys.robot for r in robots if r.source is None and r.judge and r.judge.outcome is None
                ]
                if blind:
                    reason += f": neither ground truth nor odometry of {', '.join(map(repr, blind))} arrived"
                raise RunEnded("timeout", reason)
            if cfg.progress:
                _progress(robots)
            changed.wait(0.05)
        self.ended_wall = time.monotonic()
        self._finish_sim(session)

    def _finish_sim(self, session: zenoh.Session) -> None:
        """Stop the clock and read the simulator's counters, ours or an outside one's (best effort:
        the verdict is already in; a simulator that serves no status leaves ``missed_deadlines`` 0)."""
        base = self.stack.base
        try:
            call_service(session, base.sim_service("pause"), timeout_s=2.0)
        except ServiceError as exc:
            log.warning("simulator pause at the end: %s", exc)
        try:
            raw = call_service(session, base.sim_service("status"), timeout_s=2.0)
            if raw is not None:
                self.missed_deadlines = int(decode(SimStatus, raw).counters.get("missed_deadlines", 0))
            else:
                log.warning(
                    "the simulator serves no %s: missed_deadlines unknown, 0", base.sim_service("status")
                )
        except (ServiceError, MessageError) as exc:
            log.warning("simulator status at the end: %s", exc)

    def publish_end(self) -> None:
        """``run/end`` for this drive (:meth:`Stack.end`): how it ended and the missed deadlines."""
        ended = self.ended
        outcome, reason = (ended.outcome, ended.reason) if ended is not None else ("", "")
        self.stack.end(outcome, reason, self.missed_deadlines)

    def summary(self, wall_time_s: float) -> RunSummary:
        """The verdict and metrics (:func:`turnpath_hil.verdict.summarise`) of what the monitors saw."""
        sc, ended = self.scenario, self.ended
        return summarise(
            sc.name,
            sc.world,
            sc.expect,
            sc.safety_radius,
            _records(self.robots, self.referee),
            RunFacts(
                outcome=ended.outcome if ended is not None else None,
                reason=ended.reason if ended is not None else "",
                lost=tuple(self.stack.lost),
                missed_deadlines=self.missed_deadlines,
                wall_time_s=wall_time_s,
                drive_wall_s=(self.ended_wall - self.drive[0]) if self.drive else 0.0,
                endpoint=self.stack.endpoint,
                prefix=self.stack.prefix,
            ),
        )


def drive_scenario(stack: Stack, sc: Scenario, goal_seq: int = 1) -> RunSummary:
    """Drive ``sc`` over the started ``stack`` and judge it (see :meth:`ScenarioRun.run`): the
    summary of this scenario alone; the stack's children keep running. ``sc`` has the stack's
    robots; the simulator holds ``sc`` (started with it, or loaded and reset) and is paused."""
    t0 = time.monotonic()
    run = ScenarioRun(stack, sc, goal_seq)
    run.run(t0)
    return run.summary(time.monotonic() - t0)


def _judged(m: Monitor, r: _Robot) -> tuple[list, list[bytes]]:
    """The samples judged for ``r`` (under ``m.lock``): ground truth, or its odometry as poses."""
    if r.source == "odometry":
        return [odometry_as_pose(o) for o in m.odom], m.odom_raw
    return m.truth, m.truth_raw


def _offer_new_samples(robots: list[_Robot], referee: Referee) -> None:
    """Hand the referee every robot's samples and contacts that arrived since the last call (it
    judges a sample once the next one is in: :class:`~turnpath_hil.verdict.Referee`)."""
    for r in robots:
        m, name = r.monitor, r.keys.robot
        if m is None:
            continue
        with m.lock:
            if r.source is None:
                r.source = judged_source(
                    len(m.truth) - r.skip, [o.t for o in m.odom[r.odom_skip : r.odom_skip + 64]]
                )
                if r.source is None:
                    continue
                if r.source == "odometry":
                    r.skip = r.odom_skip
            stream = m.odom if r.source == "odometry" else m.truth
            new = stream[r.skip + referee.offered[name] :]
            if r.source == "odometry":
                new = [odometry_as_pose(o) for o in new]
            contacts = m.contacts[r.contacts_offered :]
        r.contacts_offered += len(contacts)
        referee.offer(name, new, contacts)


def _progress(robots: list[_Robot]) -> None:
    """The progress line: sim time, and the distance to its goal of the robot farthest from one."""
    latest = [(r, r.monitor.truth[-1]) for r in robots if r.monitor is not None and r.monitor.truth]
    if not latest:
        return
    t = max(g.t for _, g in latest)
    togo = max(math.hypot(g.x - r.goal[0], g.y - r.goal[1]) for r, g in latest)
    sys.stderr.write(f"\rsim {t:6.2f} s  |  {togo:5.2f} m to goal".ljust(78)[:78])
    sys.stderr.flush()


def _records(robots: list[_Robot], referee: Referee | None) -> list[RobotRecord]:
    """What the monitors saw, as the pure summary takes it (truth cut at each robot's verdict)."""
    out = []
    for r in robots:
        m, judge = r.monitor, r.judge
        if m is None:
            out.append(RobotRecord(r.keys.robot, r.goal, limit_s=r.limit_s, judge=judge))
            continue
        with m.lock:
            samples, raw = _judged(m, r)
            decided = referee is not None and judge is not None and judge.outcome is not None
            n = r.skip + referee.judged[r.keys.robot] if referee is not None and decided else len(samples)
            path = m.path
            planned = planned_path(path)
            # a path before any pose: the robot where the drive began (the clock was held till then)
            first = (samples[r.skip].x, samples[r.skip].y) if len(samples) > r.skip else r.start
            arrived = [
                (segments_of(p), xy if xy is not None else first) for p, xy in m.paths if p.status == "ok"
            ]
            out.append(
                RobotRecord(
                    robot=r.keys.robot,
                    goal=r.goal,
                    truth=samples[r.skip : n],
                    truth_raw=raw[r.skip : n],
                    judged_from=r.source or "ground_truth",
                    paths=arrived,
                    contacts=list(m.contacts),
                    watchdogs=list(m.watchdogs),
                    disturbances=list(m.disturbances),
                    planned_length_m=path.length if path is not None else 0.0,
                    planned_points=planned.sample(0.005) if planned is not None else None,
                    controller_done=path is not None and path.seq in m.statuses_done,
                    limit_s=r.limit_s,
                    judge=judge,
                )
            )
    return out


def _tracks(robots: list[_Robot]) -> list[RobotTrack]:
    """Every robot's drive as a drawing takes it (ground truth as received, the latest path)."""
    out = []
    for r in robots:
        m = r.monitor
        truth: list = []
        path = None
        if m is not None:
            with m.lock:
                truth, path = list(m.truth), m.path
        out.append(
            RobotTrack(
                robot=r.keys.robot,
                start=(truth[0].x, truth[0].y) if truth else r.start,
                goal=path.goal if path is not None else r.goal,
                trajectory=np.array([(g.x, g.y) for g in truth]) if truth else None,
                path=path,
            )
        )
    return out


def run_closed_loop(
    sc: Scenario,
    cfg: RunConfig,
    stop: threading.Event | None = None,
    on_ready: Callable[[str, str], None] | None = None,
    sim_start: SimStart | None = None,
) -> tuple[RunSummary, list[RobotTrack]]:
    """Start the parts, drive every robot to its goal, judge it, stop every child.

    Never raises for what happens to the run (a part that does not come up, dies, or a signal):
    those end as outcome ``failed``/``interrupted`` in the summary. Returns the summary and every
    robot's :class:`RobotTrack` (what ``run --png`` draws). ``sim_start``: our simulator, started
    ahead for ``sc.source`` (the command line does, before its heavy imports); the run takes it
    over, and its wall time counts from it.
    """
    t_wall = sim_start.t_start if sim_start is not None else time.monotonic()
    stack = Stack(sc, cfg, stop, on_ready, t_start=t_wall, sim_start=sim_start)
    try:
        run = ScenarioRun(stack, sc)  # a missing goal raises here, before any other process starts
    except BaseException:
        stack.close()
        raise
    with stack:
        try:
            stack.start()
        except NodeError as exc:  # Interrupted, a part that failed
            run.end_early(exc)
        else:
            run.run(t_wall)
        run.publish_end()
        tracks = _tracks(run.robots)
        # The children stop here (leaving the with), before the summary is computed.
    return run.summary(time.monotonic() - t_wall), tracks
