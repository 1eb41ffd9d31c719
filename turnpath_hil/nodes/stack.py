"""A run as two steps that can be taken apart: **start a stack** (the processes and the
launcher's session: steps 1-3 of the handshake in docs/protocol.md, "Under run") and **drive one
scenario over it** (step 4-5: goal, path, every controller holding it, resume, judge, pause).

- :class:`Stack` / :func:`start_stack`: spawn the simulator, planner(s), controller(s) (and the
  recorder or viewer), read the simulator's endpoint from its ready pipe, open the launcher's
  client session, watch every robot (:class:`~turnpath_hil.nodes.monitor.Monitor`) and wait for
  every liveliness token. :meth:`Stack.end` publishes ``run/end``; :meth:`Stack.close` stops every
  child (also as a context manager).
- :class:`ScenarioRun` / :func:`drive_scenario`: one scenario over a started stack, judged from
  ground truth by :mod:`turnpath_hil.verdict` into a :class:`~turnpath_hil.verdict.RunSummary`.
  It never raises for what happens to the drive (a dead child, a timeout, a signal): those are
  the summary's outcome. It can be called again on the same stack (after the simulator was loaded
  and reset, with the next ``goal_seq``) for a sweep that keeps its processes.

:func:`turnpath_hil.nodes.launcher.run_closed_loop` is the two in a row, as ``turnpath-hil run``.
"""

from __future__ import annotations

import functools
import logging
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass

import zenoh

from turnpath_hil.bus import BusConfig, Keys, decode, encode, open_session
from turnpath_hil.bus.convert import planned_path, run_info, segments_of, world_payload
from turnpath_hil.bus.messages import GoalRequest, RunEnd, SimStatus
from turnpath_hil.bus.session import listening_endpoints
from turnpath_hil.errors import Interrupted, MessageError, NodeError, TurnpathError
from turnpath_hil.nodes.children import (
    Children,
    RunEnded,
    SimStart,
    child_argv,
    log_dir,
    wait_exit,
    wait_until,
)
from turnpath_hil.nodes.common import ServiceError, call_service, declare_publisher
from turnpath_hil.nodes.monitor import Monitor, Tokens
from turnpath_hil.path_check import clearance_field
from turnpath_hil.robot_model import RobotModel
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario
from turnpath_hil.verdict import (
    Footprint,
    JudgedFrom,
    RobotJudge,
    RobotRecord,
    RunFacts,
    RunSummary,
    drive_limit,
    feed,
    judged_source,
    odometry_as_pose,
    stall_limit,
    summarise,
)

__all__ = ["ScenarioRun", "Stack", "drive_scenario", "start_stack"]

log = logging.getLogger(__name__)

GOAL_RESEND_S = 1.0  # a goal nobody answered is sent again after this much wall time
RECORDER_FINISH_S = 60.0  # wall seconds the recorder may take to catch up and close its file


@dataclass
class StackRobot:
    """One robot of a stack: its keys, whether its controller is outside code, its monitor."""

    keys: Keys
    external: bool
    tag: str  # suffix of its children's names: "" for one robot, "-<name>" for several
    monitor: Monitor | None = None


class Stack:
    """The processes of a run and the launcher's session to them, for ``sc``'s robots.

    Nothing starts in the constructor; :meth:`start` takes handshake steps 1-3 and raises
    :class:`~turnpath_hil.nodes.children.RunEnded` (outcome ``failed``/``interrupted``),
    :class:`~turnpath_hil.errors.Interrupted` or :class:`~turnpath_hil.errors.NodeError` when a
    part does not come up. :meth:`close` (or leaving the ``with``) stops every child within 2 s.
    """

    def __init__(
        self,
        sc: Scenario,
        cfg: RunConfig,
        stop: threading.Event | None = None,
        on_ready: Callable[[str, str], None] | None = None,
        t_start: float | None = None,
        sim_start: SimStart | None = None,
    ) -> None:
        self.scenario = sc  # the simulator's (and an outside simulator's planner's) file
        self.cfg = cfg
        self.stop = stop or threading.Event()
        self.on_ready = on_ready  # (endpoint, prefix) once a plain client can connect
        # Our simulator, when it was started ahead (for sc.source, with this stack's keys); the
        # stack takes it over: start() goes on from it, close() stops it.
        self.sim_start = sim_start
        if t_start is None:
            t_start = sim_start.t_start if sim_start is not None else time.monotonic()
        self.t_start = t_start
        self.base = sim_start.keys if sim_start is not None else cfg.run_keys()
        several = len(sc.robots) > 1
        keys = [self.base.for_robot(r.name) for r in sc.robots] if several else [self.base]
        self.robots = [
            StackRobot(
                k,
                cfg.controller == "external" or k.robot in cfg.external_controllers,
                f"-{k.robot}" if several else "",
            )
            for k in keys
        ]
        self.endpoint = ""
        self.changed = threading.Event()  # set by every callback: something arrived
        self.lost: list[str] = []  # children the drive went on without (a planner, once the path was out)
        self.children: Children | None = None
        self.session: zenoh.Session | None = None
        self.tokens: Tokens | None = None
        self._exit = ExitStack()

    @property
    def prefix(self) -> str:
        return self.base.prefix

    @property
    def monitors(self) -> list[Monitor]:
        return [r.monitor for r in self.robots if r.monitor is not None]

    def start(self) -> Stack:
        """Steps 1-3 of the handshake: the hub, the launcher's session, the other children, and
        every liveliness token within ``start_timeout_s`` of ``t_start``."""
        cfg, sc, base, stack = self.cfg, self.scenario, self.base, self._exit
        deadline = self.t_start + cfg.start_timeout_s
        if cfg.sim == "internal":
            sim, self.sim_start = self.sim_start, None
            if sim is None:
                if sc.source is None:
                    raise NodeError("the scenario has no file (Scenario.source): our simulator reads one")
                sim = SimStart(cfg, sc.source, base)
            stack.callback(sim.close)
            self.children = sim.children
            if sim.client_endpoint is not None:  # they import while the simulator starts
                self._start_clients(sim.client_endpoint)
            self.endpoint = sim.endpoint(deadline, self.stop)
            ours = sim.local or self.endpoint
            bus = BusConfig(connect=(ours,), connect_timeout_s=max(deadline - time.monotonic(), 0.1))
            session = stack.enter_context(open_session(bus, stop=self.stop))
            log.debug("session open on %s", ours)
            if sim.client_endpoint is None:
                self._start_clients(self.endpoint)
        else:
            self.children = Children(log_dir(cfg, stack))
            stack.callback(self.children.stop)
            listen = f"tcp/127.0.0.1:{cfg.port or 0}"
            session = stack.enter_context(open_session(BusConfig(listen=(listen,)), stop=self.stop))
            self.endpoint = (
                listen if cfg.port else next(e for e in listening_endpoints(session) if e.startswith("tcp/"))
            )
            self._serve_world(session)
            self._start_clients(self.endpoint)
        self.session = session
        self.announce()  # only now: a plain client session to the endpoint has just succeeded
        for r in self.robots:
            r.monitor = Monitor(session, r.keys, self.changed)
            stack.callback(r.monitor.close)
        expected = {base.alive_sim: "simulator", base.alive_planner: "planner"}
        if cfg.record is not None:
            expected[base.alive_recorder] = "recorder"
        if cfg.view_port is not None:
            expected[base.alive_viewer] = "viewer"
        for r in self.robots:
            expected[r.keys.alive_controller] = f"controller of {r.keys.robot!r}"
        tokens = self.tokens = Tokens(session, list(expected), self.changed)
        stack.callback(tokens.close)
        children = self.children
        if not wait_until(
            "tokens", lambda: not tokens.missing(list(expected)), children, self.stop, deadline, self.changed
        ):
            missing = tokens.missing(list(expected))
            raise RunEnded(
                "failed",
                "; ".join(
                    f"no liveliness token on {k} (the {expected[k]} never declared it)" for k in missing
                )
                + f" within the start timeout of {cfg.start_timeout_s:g} s",
            )
        if cfg.view_port is not None:  # the live view's page, on a line of its own
            print(f"http://127.0.0.1:{cfg.view_port}/", file=sys.stderr, flush=True)
        return self

    def _serve_world(self, session: zenoh.Session) -> None:
        """With an outside simulator the launcher answers ``P/sim/srv/world`` from the scenario it
        holds, so an outside planner needs no file either. The reply is encoded once per world;
        answering in the callback is only a ``reply`` of ready bytes."""
        key = self.base.sim_service("world")
        cache: dict[int, bytes] = {}

        def on_query(query: zenoh.Query) -> None:
            sc = self.scenario
            try:
                payload = cache.get(id(sc)) or cache.setdefault(id(sc), world_payload(sc))
                query.reply(key, payload)
            except TurnpathError as exc:
                query.reply_err(f"rejected:{key}:bad_value: {exc}")
            finally:
                query.drop()

        queryable = session.declare_queryable(key, on_query)
        self._exit.callback(queryable.undeclare)

    def _start_clients(self, endpoint: str) -> None:
        """The recorder, viewer, planners and our controllers, connecting to ``endpoint``."""
        cfg, sc, children = self.cfg, self.scenario, self.children
        assert children is not None
        base_argv = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", cfg.child_log_level]
        bus_argv = ["--connect", endpoint, "--prefix", self.base.prefix]
        if cfg.record is not None:  # before the clock starts: the launcher waits for its token
            children.start("recorder", [*base_argv, "record", str(cfg.record), *bus_argv])
        if cfg.view_port is not None:
            view = ["view", "--port", str(cfg.view_port), "--until-run-end"]
            children.start("viewer", [*base_argv, *view, *bus_argv])
        for r in self.robots:
            if cfg.planner == "internal":
                children.start(f"planner{r.tag}", child_argv("planner", cfg, sc, endpoint, r.keys))
            if not r.external:
                children.start(f"controller{r.tag}", child_argv("controller", cfg, sc, endpoint, r.keys))

    def announce(self, on_ready: Callable[[str, str], None] | None = None) -> None:
        """Tell outside parts where to connect: the "waiting for external ...: connect to E, prefix
        'P'" line on stderr (when a part is outside) and ``on_ready(endpoint, prefix)`` (the
        stack's own, or ``on_ready`` when given). A warm worker repeats it for every run."""
        cfg = self.cfg
        outside = [role for role in ("sim", "planner") if getattr(cfg, role) == "external"]
        outside += [f"controller of {r.keys.robot!r}" for r in self.robots if r.external]
        if outside:
            print(
                f"waiting for external {', '.join(outside)}: connect to {self.endpoint},"
                f" prefix {self.prefix!r} (keys in docs/protocol.md)",
                file=sys.stderr,
                flush=True,
            )
        ready = on_ready if on_ready is not None else self.on_ready
        if ready is not None:
            ready(self.endpoint, self.prefix)

    def end(self, outcome: str, reason: str, missed_deadlines: int = 0) -> None:
        """Publish ``run/end`` (the recorder finishes its file on it, the viewer hands it to its
        clients) and wait for both to exit."""
        if self.session is None:
            return
        ending = RunEnd.fitting(outcome, reason, tuple(self.lost), missed_deadlines)
        try:
            declare_publisher(self.session, self.base.run_end)(encode(ending))
        except Exception as exc:  # the session is going down with a signal: the summary still prints
            log.debug("run/end: %s", exc)
        for name in ("recorder", "viewer"):  # each finishes on RunEnd (file; every client served)
            child = self.children.procs.get(name) if self.children is not None else None
            if child is None:
                continue
            try:
                wait_exit(child, RECORDER_FINISH_S)
            except subprocess.TimeoutExpired:
                log.warning("the %s did not finish within %.0f s; stopping it", name, RECORDER_FINISH_S)

    def close(self) -> None:
        """Stop watching, close the session, stop every child (within 2 s)."""
        if self.sim_start is not None:  # started ahead, never taken over by start()
            self.sim_start.close()
        self._exit.close()

    def __enter__(self) -> Stack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_stack(
    sc: Scenario,
    cfg: RunConfig,
    stop: threading.Event | None = None,
    on_ready: Callable[[str, str], None] | None = None,
) -> Stack:
    """A started :class:`Stack` for ``sc``'s robots (close it, or use it as a context manager);
    on a part that does not come up, everything started is stopped and the error raised."""
    stack = Stack(sc, cfg, stop, on_ready)
    try:
        return stack.start()
    except BaseException:
        stack.close()
        raise


# ---- one scenario over a stack --------------------------------------------------------------------


@dataclass
class _Robot:
    part: StackRobot
    goal: tuple[float, float]
    start: tuple[float, float]  # [m] where the scenario puts it (its position before any pose)
    judge: RobotJudge | None = None
    skip: int = 0  # judged samples from before the drive (an outside simulator ticks early)
    odom_skip: int = 0  # the same for odometry (``skip`` becomes it when odometry is judged)
    fed: int = 0  # judged samples fed to the judge (from ``skip`` on)
    source: JudgedFrom | None = None  # what is judged, once known (judged_source)
    counted: int = 0  # samples behind the verdict (for the metrics and the hash)
    limit_s: float = math.nan

    @property
    def keys(self) -> Keys:
        return self.part.keys

    @property
    def monitor(self) -> Monitor | None:
        return self.part.monitor


class ScenarioRun:
    """One scenario driven over a :class:`Stack`: the per-robot judges and the outcome."""

    def __init__(self, stack: Stack, sc: Scenario, goal_seq: int = 1) -> None:
        several = len(sc.robots) > 1
        names = [r.name for r in sc.robots] if several else [stack.cfg.robot]
        if names != [r.keys.robot for r in stack.robots]:
            raise TurnpathError(f"{sc.source}: robots {names} are not the stack's")
        one_goal = stack.cfg.goal if stack.cfg.goal is not None else sc.goal
        goals = [r.goal for r in sc.robots] if several else [one_goal]
        starts = [(r.start.x, r.start.y) for r in sc.robots] if several else [(sc.start.x, sc.start.y)]
        self.robots = []
        for part, goal, start in zip(stack.robots, goals, starts, strict=True):
            if goal is None:
                raise TurnpathError(
                    f"{sc.source}: goal: no goal for robot {part.keys.robot!r}; pass --goal X Y"
                )
            self.robots.append(_Robot(part, (float(goal[0]), float(goal[1])), start))
        self.stack = stack
        self.scenario = sc
        self.goal_seq = goal_seq
        self.outcome = ""  # of the whole run when it ended early: failed | interrupted | timeout
        self.reason = ""
        self.drive: tuple[float, float] | None = None  # (wall, sim) when the drive started
        self.ended_wall = 0.0
        self.missed_deadlines = 0

    def end_early(self, exc: BaseException) -> None:
        """Record what ended the run early (from :meth:`Stack.start` or the drive)."""
        if isinstance(exc, RunEnded):
            self.outcome, self.reason = exc.outcome, exc.reason
        elif isinstance(exc, Interrupted):
            self.outcome, self.reason = "interrupted", "stopped by a signal"
        else:
            self.outcome, self.reason = "failed", str(exc)

    def run(self, t0: float | None = None) -> None:
        """Goal, path, every controller holding it, resume, judge until every robot has its
        verdict, pause. ``wall_timeout_s`` counts from ``t0`` (default: now). Never raises for
        what happens to the drive: it ends in :attr:`outcome`."""
        t0 = time.monotonic() if t0 is None else t0
        try:
            self._drive(t0)
        except NodeError as exc:  # RunEnded, Interrupted, a part that failed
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
        field = clearance_field(sc.world)
        for r in robots:
            assert r.monitor is not None and r.monitor.path is not None
            path = r.monitor.path
            model = _model(sc, r)
            limit = drive_limit(sc.expect, cfg.timeout_s, path.length, cfg.speed_m_s, model.max_speed_m_s)
            r.limit_s = limit
            footprint = Footprint(sc.world, model.footprint_radius_m, field)
            # t0: that of the first sample
            r.judge = RobotJudge(
                r.goal, sc.expect.goal_tolerance_m, limit_s=limit, footprint=footprint,
                stall_s=stall_limit(sc.coordination),
            )  # fmt: skip
            if path.status == "no_path":
                r.judge.decide("no_path", path.reason, 0)
            else:
                driving.append(r)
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
                r.skip = r.fed = r.counted = len(r.monitor.truth) if outside else 0
                r.odom_skip = len(r.monitor.odom) if outside else 0
        own_controllers = {f"controller{r.part.tag}" for r in robots}
        outside_tokens = {r.keys.alive_controller for r in robots if r.part.external}
        while True:
            changed.clear()  # before judging: a sample that comes after it ends the wait at once
            _judge_new_samples(robots)
            if all(r.judge is not None and r.judge.outcome is not None for r in robots):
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
                _progress(robots[0])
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

    def summary(self, wall_time_s: float) -> RunSummary:
        """The verdict and metrics (:func:`turnpath_hil.verdict.summarise`) of what the monitors saw."""
        sc = self.scenario
        return summarise(
            sc.name,
            sc.world,
            sc.expect,
            sc.safety_radius,
            _records(self.robots),
            RunFacts(
                outcome=self.outcome,
                reason=self.reason,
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


def _model(sc: Scenario, r: _Robot) -> RobotModel:
    spec = next((s for s in sc.robots if s.name == r.keys.robot), sc.robots[0] if sc.robots else None)
    return spec.model if spec is not None else sc.robot


def _judged(m: Monitor, r: _Robot) -> tuple[list, list[bytes]]:
    """The samples judged for ``r`` (under ``m.lock``): ground truth, or its odometry as poses."""
    if r.source == "odometry":
        return [odometry_as_pose(o) for o in m.odom], m.odom_raw
    return m.truth, m.truth_raw


def _judge_new_samples(robots: list[_Robot]) -> None:
    """Feed every robot's judge the samples whose tick is complete: the next one has arrived, so
    every message of that tick (contacts included) has arrived too (one publisher, in order)."""
    for r in robots:
        m, judge = r.monitor, r.judge
        if m is None or judge is None or judge.outcome is not None:
            continue
        with m.lock:
            if r.source is None:
                r.source = judged_source(
                    len(m.truth) - r.skip, [o.t for o in m.odom[r.odom_skip : r.odom_skip + 64]]
                )
                if r.source is None:
                    continue
                if r.source == "odometry":
                    r.skip = r.fed = r.counted = r.odom_skip
            stream = m.odom if r.source == "odometry" else m.truth
            new = stream[r.fed : max(len(stream) - 1, r.fed)]
            if r.source == "odometry":
                new = [odometry_as_pose(o) for o in new]
            contacts = list(m.contacts)
        r.fed += feed(judge, new, contacts)
        r.counted = r.fed


def _progress(r: _Robot) -> None:
    m = r.monitor
    if m is None or not m.truth:
        return
    g = m.truth[-1]
    togo = math.hypot(g.x - r.goal[0], g.y - r.goal[1])
    sys.stderr.write(f"\rsim {g.t:6.2f} s  |  {togo:5.2f} m to goal".ljust(78)[:78])
    sys.stderr.flush()


def _records(robots: list[_Robot]) -> list[RobotRecord]:
    """What the monitors saw, as the pure summary takes it (truth cut at each robot's verdict)."""
    out = []
    for r in robots:
        m, judge = r.monitor, r.judge
        if m is None:
            out.append(RobotRecord(r.keys.robot, r.goal, limit_s=r.limit_s, judge=judge))
            continue
        with m.lock:
            samples, raw = _judged(m, r)
            n = r.counted if judge is not None and judge.outcome is not None else len(samples)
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
