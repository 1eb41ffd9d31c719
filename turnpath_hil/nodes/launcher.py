"""The main job: ``turnpath-hil run SCENARIO`` starts simulator, planner and controller as OS
processes on a private loopback Zenoh network, sends the goal, and judges the run from the
simulator's ground truth (:mod:`turnpath_hil.verdict`). Lockstep by default.

The handshake, in order (docs/protocol.md, "Under run"):

1. The simulator listens on ``tcp/127.0.0.1:0`` (the OS picks a free port, so no other process
   can take it between choosing and binding), starts paused, and writes the endpoint it got to a
   pipe the launcher reads. A run uses a key prefix of its own (``turnpath-<8 hex>``).
2. The launcher opens a plain Zenoh client session to that endpoint; only then does it print the
   endpoint and start the planner(s) and controller(s), which connect to the same endpoint.
3. It waits for every liveliness token (sim, planner, each robot's controller) within
   ``--start-timeout``; a child that exits meanwhile ends the run at once with its last log lines.
4. It sends each robot's goal while the simulator is still paused, waits for the path, and for
   each controller to say (ControllerStatus ``path_seq``) that it holds it (an outside controller
   that publishes no status gets ``path_grace_s`` of wall time); then it resumes the simulator.
   So no tick passes while a goal, a plan or its delivery is in flight: runs repeat bit for bit.
5. It judges every robot from ground truth until each has a verdict, pauses the simulator, and
   stops every child (SIGTERM, then SIGKILL; the children also die with the launcher).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import secrets
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zenoh

from turnpath_hil.argtypes import finite_float, non_negative_int, output_problem, port_number, positive_float
from turnpath_hil.bus import BusConfig, Keys, RejectCounter, decode, encode, open_session
from turnpath_hil.bus.convert import planned_path, run_info
from turnpath_hil.bus.keys import DEFAULT_ROBOT
from turnpath_hil.bus.messages import (
    ContactEvent,
    ControllerStatus,
    GoalRequest,
    GroundTruth,
    PathMessage,
    RunEnd,
    SimStatus,
    WatchdogEvent,
)
from turnpath_hil.bus.session import listening_endpoints
from turnpath_hil.cli import PARENT_ENV, log_level
from turnpath_hil.errors import Interrupted, MessageError, NodeError, TurnpathError
from turnpath_hil.nodes.common import ServiceError, call_service, declare_publisher, install_stop_signals
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.text import printable
from turnpath_hil.verdict import (
    RobotJudge,
    RobotRecord,
    RobotSummary,
    RunFacts,
    RunSummary,
    drive_limit,
    feed,
    summarise,
    summary_json,
    summary_text,
)

__all__ = [
    "Launch",
    "RobotSummary",
    "RunConfig",
    "RunSummary",
    "add_parser",
    "launch",
    "run_closed_loop",
    "run_run",
]

log = logging.getLogger(__name__)

STOP_GRACE_S = 1.5  # SIGTERM, then SIGKILL after this: all children are gone within 2 s
GOAL_RESEND_S = 1.0  # a goal nobody answered is sent again after this much wall time
TAIL_LINES = 6  # a dead child's last log lines in the reason
RECORDER_FINISH_S = 60.0  # wall seconds the recorder may take to catch up and close its file


@dataclass(frozen=True)
class RunConfig:
    """Everything ``run`` can be told, validated on construction; the CLI's defaults come from here."""

    speed_m_s: float = 0.25  # cruise speed of our controller [m/s]; also the time limit's speed
    goal: tuple[float, float] | None = None  # overrides the scenario's goal [m]
    timeout_s: float | None = None  # [sim s] of the drive; None: expect.max_time, else from the plan
    wall_timeout_s: float = 300.0  # [wall s] for the whole run
    start_timeout_s: float = 30.0  # [wall s] for every part to come up
    path_grace_s: float = 1.0  # [wall s] for a controller that publishes no status to take its path
    tick_deadline_s: float = 2.0  # [wall s] lockstep wait for a tick's command (the sim's --tick-deadline)
    port: int | None = None  # hub port on 127.0.0.1; None: the OS picks one as it binds
    prefix: str | None = None  # key prefix; None: a fresh one for this run
    robot: str = DEFAULT_ROBOT  # robot namespace of a one-robot scenario
    realtime: bool = False
    gui: bool = False
    sim: Literal["internal", "external"] = "internal"
    planner: Literal["internal", "external"] = "internal"
    controller: Literal["internal", "external"] = "internal"
    external_controllers: tuple[str, ...] = ()  # robots whose controller is outside code
    log_dir: Path | None = None  # each child's log as DIR/<role>.log (else a private temp dir)
    record: Path | None = None  # write the run to this MCAP file (turnpath-hil record as a child)
    view_port: int | None = None  # serve the run live over the Foxglove WebSocket protocol on 127.0.0.1
    child_log_level: str = "WARNING"
    progress: bool = False  # a progress line on stderr
    seed: int = 0  # the simulator's encoder-noise seed (turnpath-hil sim --seed)

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "wall_timeout_s", "start_timeout_s", "path_grace_s", "tick_deadline_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"RunConfig.{name} must be a positive finite number, got {value!r}")
        if self.timeout_s is not None and not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"RunConfig.timeout_s must be positive and finite, got {self.timeout_s!r}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**63):
            raise ValueError(f"RunConfig.seed must be an integer in 0..2**63-1, got {self.seed!r}")
        if self.view_port is not None and not 1 <= self.view_port <= 65535:
            raise ValueError(f"RunConfig.view_port must be in 1..65535, got {self.view_port!r}")
        if self.port is not None and not 1 <= self.port <= 65535:
            raise ValueError(f"RunConfig.port must be in 1..65535, got {self.port!r}")
        if self.goal is not None and not all(math.isfinite(v) for v in self.goal):
            raise ValueError(f"RunConfig.goal must be finite, got {self.goal!r}")
        for name in ("sim", "planner", "controller"):
            if getattr(self, name) not in ("internal", "external"):
                raise ValueError(
                    f"RunConfig.{name} must be internal or external, got {getattr(self, name)!r}"
                )
        Keys(self.prefix or "p", self.robot)  # raises ValueError for a bad prefix or robot name


# ---- children -------------------------------------------------------------------------------------


class Children:
    """The child processes of one run; :meth:`stop` ends them all within 2 s, on every path.

    Each child's stdout and stderr go to ``<log_dir>/<name>.log``; :meth:`tail` reads its last lines
    for the reason of a run that a dying child ended.
    """

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str], pass_fds: tuple[int, ...] = ()) -> None:
        env = dict(os.environ)
        env[PARENT_ENV] = str(os.getpid())  # the child asks the kernel to end it with us
        with open(self.log_dir / f"{name}.log", "wb") as out:
            self.procs[name] = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out, env=env, pass_fds=pass_fds
            )

    def dead(self) -> list[str]:
        return [name for name, p in self.procs.items() if p.poll() is not None]

    def tail(self, name: str) -> str:
        try:
            lines = (self.log_dir / f"{name}.log").read_text("utf-8", "replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(line.strip() for line in lines[-TAIL_LINES:])

    def death_reason(self, name: str) -> str:
        code = self.procs[name].returncode
        tail = self.tail(name)
        return f"{name} exited with code {code}" + (f": {tail}" if tail else " (no output)")

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for p in self.procs.values():
            try:
                p.wait(max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(1.0)


class _End(Exception):
    """Ends a run early with an outcome of the whole run (failed, interrupted, timeout)."""

    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


# ---- what the launcher watches ----------------------------------------------------------------------


class Monitor:
    """One robot's traffic as the launcher sees it; callbacks only append under a lock."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, changed: threading.Event, goal_seq: int = 1
    ) -> None:
        self.keys = keys
        self.goal_seq = goal_seq  # paths answering another goal (an earlier run's) are not this run's
        self.lock = threading.Lock()
        self.rejects = RejectCounter("launcher")
        self.truth: list[GroundTruth] = []
        self.truth_raw: list[bytes] = []
        self.contacts: list[ContactEvent] = []
        self.watchdogs: list[WatchdogEvent] = []
        self.status: ControllerStatus | None = None
        self.statuses_done: set[int] = set()  # path seqs the controller said "done" on
        self.path: PathMessage | None = None
        self.changed = changed
        decode_truth = self.rejects.decoder(GroundTruth, keys.ground_truth)

        def on_truth(sample: zenoh.Sample) -> None:
            raw = sample.payload.to_bytes()
            msg = decode_truth(raw)
            if msg is not None:
                with self.lock:
                    self.truth.append(msg)
                    self.truth_raw.append(raw)
                changed.set()

        decoders = {
            keys.contacts: (ContactEvent, self.contacts.append),
            keys.watchdog: (WatchdogEvent, self.watchdogs.append),
            keys.controller_status: (ControllerStatus, self._on_status),
            keys.path: (PathMessage, self._on_path),
        }
        self.subs = [session.declare_subscriber(keys.ground_truth, on_truth)]
        self.subs += [
            session.declare_subscriber(key, self._handler(key, cls, sink))
            for key, (cls, sink) in decoders.items()
        ]

    def _on_status(self, msg: ControllerStatus) -> None:
        self.status = msg
        if msg.mode == "done":
            self.statuses_done.add(msg.path_seq)

    def _on_path(self, msg: PathMessage) -> None:
        if msg.goal_seq == self.goal_seq and (self.path is None or msg.seq >= self.path.seq):
            self.path = msg

    def _handler(self, key: str, cls: type, sink: Any) -> Any:
        decode_one = self.rejects.decoder(cls, key)

        def on_sample(sample: zenoh.Sample) -> None:
            msg = decode_one(sample.payload.to_bytes())
            if msg is not None:
                with self.lock:
                    sink(msg)
                self.changed.set()

        return on_sample

    def controller_holds(self, seq: int) -> bool:
        with self.lock:
            return self.status is not None and self.status.path_seq >= seq

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


class Tokens:
    """Liveliness tokens: which are alive now, and which went away after being seen."""

    def __init__(self, session: zenoh.Session, keys: list[str], changed: threading.Event) -> None:
        self.lock = threading.Lock()
        self.alive: set[str] = set()
        self.lost: set[str] = set()
        self.subs = []
        for key in keys:

            def on_token(sample: zenoh.Sample, key: str = key) -> None:
                with self.lock:
                    if sample.kind == zenoh.SampleKind.PUT:
                        self.alive.add(key)
                    elif key in self.alive:
                        self.alive.discard(key)
                        self.lost.add(key)
                changed.set()

            self.subs.append(session.liveliness().declare_subscriber(key, on_token, history=True))

    def missing(self, keys: list[str]) -> list[str]:
        with self.lock:
            return [k for k in keys if k not in self.alive]

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


# ---- the run ----------------------------------------------------------------------------------------


@dataclass
class _Robot:
    keys: Keys
    goal: tuple[float, float]
    external: bool
    monitor: Monitor | None = None
    judge: RobotJudge | None = None
    skip: int = 0  # ground-truth samples from before the drive (an outside simulator ticks early)
    fed: int = 0  # ground-truth samples fed to the judge (from ``skip`` on)
    counted: int = 0  # samples behind the verdict (for the metrics and the hash)
    limit_s: float = math.nan


@dataclass
class _State:
    outcome: str = ""  # of the whole run when it ended early: failed | interrupted | timeout
    reason: str = ""
    endpoint: str = ""
    drive: tuple[float, float] | None = None  # (wall, sim) when the drive started
    ended_wall: float = 0.0
    lost: list[str] = field(default_factory=list)
    missed_deadlines: int = 0
    on_ready: Callable[[str, str], None] | None = None  # (endpoint, prefix) once usable


def _child_argv(role: str, cfg: RunConfig, sc: Scenario, endpoint: str, keys: Keys) -> list[str]:
    base = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", cfg.child_log_level, role]
    bus = ["--connect", endpoint, "--prefix", keys.prefix, "--robot", keys.robot]
    if role == "sim":
        argv = [*base, str(sc.source), "--listen", endpoint, "--prefix", keys.prefix, "--robot", keys.robot]
        argv += ["--mode", "realtime" if cfg.realtime else "lockstep", "--start-paused"]
        argv += ["--tick-deadline", repr(cfg.tick_deadline_s), "--seed", str(cfg.seed)]
        return [*argv, "--gui"] if cfg.gui else argv
    if role == "controller":
        argv = [*base, *bus, "--speed", repr(cfg.speed_m_s)]
        if cfg.sim == "external":  # an outside simulator may serve no robot service: the file's robot
            spec = next((r for r in sc.robots if r.name == keys.robot), sc.robots[0])
            argv += ["--urdf", str(spec.urdf)]
            if spec.wheel_joints is not None:
                argv += ["--wheel-joints", *spec.wheel_joints]
            if spec.max_wheel_speed_rad_s is not None:
                argv += ["--max-wheel-speed", repr(spec.max_wheel_speed_rad_s)]
        return argv
    if cfg.sim == "external":  # no world service to ask: the planner reads the scenario itself
        return [*base, str(sc.source), *bus]
    return [*base, *bus]


def _read_ready(fd: int, children: Children, deadline: float, stop: threading.Event) -> str:
    """The endpoint the simulator wrote to its ready pipe (it listens there by then)."""
    buf = b""
    try:
        while b"\n" not in buf:
            if stop.is_set():
                raise _End("interrupted", "stopped by a signal")
            left = deadline - time.monotonic()
            if left <= 0:
                raise _End("failed", "the simulator did not report its endpoint within the start timeout")
            ready, _, _ = select.select([fd], [], [], min(left, 0.1))
            if ready:
                chunk = os.read(fd, 65536)
                if not chunk:
                    break  # the simulator closed the pipe without a line: it is exiting
                buf += chunk
    finally:
        os.close(fd)
    if b"\n" not in buf:
        proc = children.procs["sim"]
        with suppress(subprocess.TimeoutExpired):
            proc.wait(1.0)
        raise _End(
            "failed", children.death_reason("sim") if proc.poll() is not None else "sim closed its pipe"
        )
    endpoints = json.loads(buf.split(b"\n", 1)[0])["endpoints"]
    return next((e for e in endpoints if e.startswith("tcp/127.0.0.1:")), endpoints[0])


def _check_alive(children: Children, stop: threading.Event, allowed_dead: tuple[str, ...] = ()) -> None:
    if stop.is_set():
        raise _End("interrupted", "stopped by a signal")
    for name in children.dead():
        if not name.startswith(allowed_dead):
            raise _End("failed", children.death_reason(name))


def _wait(
    what: str,
    ready: Any,
    children: Children,
    stop: threading.Event,
    deadline: float,
    changed: threading.Event,
    allowed_dead: tuple[str, ...] = (),
) -> bool:
    """Wait until ``ready()`` (True) or ``deadline`` (False); a dead child (but those named in
    ``allowed_dead``) or a signal ends the run."""
    while not ready():
        _check_alive(children, stop, allowed_dead)
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        changed.wait(min(left, 0.1))
        changed.clear()
    log.debug("ready: %s", what)
    return True


def run_closed_loop(
    sc: Scenario,
    cfg: RunConfig,
    stop: threading.Event | None = None,
    on_ready: Callable[[str, str], None] | None = None,
) -> tuple[RunSummary, list[Monitor]]:
    """Start the parts, drive every robot to its goal, judge it, stop every child.

    Never raises for what happens to the run (a part that does not come up, dies, or a signal):
    those end as outcome ``failed``/``interrupted`` in the summary. Returns the summary and the
    per-robot records.
    """
    stop = stop or threading.Event()
    t_wall = time.monotonic()
    prefix = cfg.prefix or f"turnpath-{secrets.token_hex(4)}"
    base = Keys(prefix, cfg.robot)
    several = len(sc.robots) > 1
    specs = sc.robots if several else ()
    keys = [base.for_robot(r.name) for r in specs] or [base]
    goals = [r.goal for r in specs] or [cfg.goal if cfg.goal is not None else sc.goal]
    robots = []
    for k, goal in zip(keys, goals, strict=True):
        if goal is None:
            raise TurnpathError(f"{sc.source}: goal: no goal for robot {k.robot!r}; pass --goal X Y")
        external = cfg.controller == "external" or k.robot in cfg.external_controllers
        robots.append(_Robot(k, (float(goal[0]), float(goal[1])), external))
    state = _State(on_ready=on_ready)
    changed = threading.Event()
    with ExitStack() as stack:
        if cfg.log_dir is not None:
            cfg.log_dir.mkdir(parents=True, exist_ok=True)
            log_dir = cfg.log_dir
        else:
            log_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="turnpath-run-")))
        children = Children(log_dir)
        stack.callback(children.stop)
        session = None
        try:
            session = _start(sc, cfg, base, robots, children, stack, stop, state, t_wall)
            _drive(session, sc, cfg, base, robots, children, stop, state, changed, stack, t_wall)
        except _End as end:
            state.outcome, state.reason = end.outcome, end.reason
        except Interrupted:
            state.outcome, state.reason = "interrupted", "stopped by a signal"
        except NodeError as exc:
            state.outcome, state.reason = "failed", str(exc)
        if not state.ended_wall:
            state.ended_wall = time.monotonic()
        if session is not None:
            ending = RunEnd(state.outcome, state.reason, tuple(state.lost), state.missed_deadlines)
            try:
                declare_publisher(session, base.run_end)(encode(ending))
            except Exception as exc:  # the session is going down with a signal: the summary still prints
                log.debug("run/end: %s", exc)
            recorder = children.procs.get("recorder")
            if recorder is not None:  # it finishes the file on RunEnd and exits by itself
                try:
                    recorder.wait(RECORDER_FINISH_S)
                except subprocess.TimeoutExpired:
                    log.warning("the recorder did not finish within %.0f s; stopping it", RECORDER_FINISH_S)
        # The children stop here (ExitStack), before the summary is computed.
    summary = _summarise(sc, cfg, robots, state, prefix, t_wall)
    return summary, [r.monitor for r in robots if r.monitor is not None]


def _start(
    sc: Scenario,
    cfg: RunConfig,
    base: Keys,
    robots: list[_Robot],
    children: Children,
    stack: ExitStack,
    stop: threading.Event,
    state: _State,
    t_wall: float,
) -> zenoh.Session:
    """Steps 1-2 of the handshake: the hub, the launcher's own session, the other children."""
    deadline = t_wall + cfg.start_timeout_s
    listen = f"tcp/127.0.0.1:{cfg.port or 0}"
    if cfg.sim == "internal":
        r, w = os.pipe()
        try:
            argv = [*_child_argv("sim", cfg, sc, listen, base), "--ready-fd", str(w)]
            children.start("sim", argv, pass_fds=(w,))
        finally:
            os.close(w)
        state.endpoint = _read_ready(r, children, deadline, stop)
        bus = BusConfig(connect=(state.endpoint,), connect_timeout_s=max(deadline - time.monotonic(), 0.1))
        session = stack.enter_context(open_session(bus, stop=stop))
    else:
        session = stack.enter_context(open_session(BusConfig(listen=(listen,)), stop=stop))
        state.endpoint = (
            listen if cfg.port else next(e for e in listening_endpoints(session) if e.startswith("tcp/"))
        )
    base_argv = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", cfg.child_log_level]
    bus = ["--connect", state.endpoint, "--prefix", base.prefix]
    if cfg.record is not None:  # before the clock starts: the launcher waits for its token
        children.start("recorder", [*base_argv, "record", str(cfg.record), *bus])
    if cfg.view_port is not None:
        children.start("viewer", [*base_argv, "view", "--port", str(cfg.view_port), *bus])
    for r_ in robots:
        tag = "" if len(robots) == 1 else f"-{r_.keys.robot}"
        if cfg.planner == "internal":
            children.start(f"planner{tag}", _child_argv("planner", cfg, sc, state.endpoint, r_.keys))
        if not r_.external:
            children.start(f"controller{tag}", _child_argv("controller", cfg, sc, state.endpoint, r_.keys))
    outside = [role for role in ("sim", "planner") if getattr(cfg, role) == "external"]
    outside += [f"controller of {r_.keys.robot!r}" for r_ in robots if r_.external]
    if outside:
        # Printed only now: a plain client session to the endpoint has just succeeded.
        print(
            f"waiting for external {', '.join(outside)}: connect to {state.endpoint}, prefix {base.prefix!r}"
            " (keys in docs/protocol.md)",
            file=sys.stderr,
            flush=True,
        )
    if state.on_ready is not None:
        state.on_ready(state.endpoint, base.prefix)
    return session


def _drive(
    session: zenoh.Session,
    sc: Scenario,
    cfg: RunConfig,
    base: Keys,
    robots: list[_Robot],
    children: Children,
    stop: threading.Event,
    state: _State,
    changed: threading.Event,
    stack: ExitStack,
    t_wall: float,
    goal_seq: int = 1,
) -> None:
    """Steps 3-5 of the handshake: tokens, goals, paths, the clock, the verdicts. ``goal_seq``: the
    goals' ``seq`` (a warm stack's k-th run sends k, so no earlier run's path is taken)."""
    for r in robots:
        r.monitor = Monitor(session, r.keys, changed, goal_seq)
        stack.callback(r.monitor.close)
    expected = {base.alive_sim: "simulator", base.alive_planner: "planner"}
    if cfg.record is not None:
        expected[base.alive_recorder] = "recorder"
    for r in robots:
        expected[r.keys.alive_controller] = f"controller of {r.keys.robot!r}"
    tokens = Tokens(session, list(expected), changed)
    stack.callback(tokens.close)
    start_deadline = t_wall + cfg.start_timeout_s
    if not _wait(
        "tokens", lambda: not tokens.missing(list(expected)), children, stop, start_deadline, changed
    ):
        missing = tokens.missing(list(expected))
        raise _End(
            "failed",
            "; ".join(f"no liveliness token on {k} (the {expected[k]} never declared it)" for k in missing)
            + f" within the start timeout of {cfg.start_timeout_s:g} s",
        )
    wall_deadline = t_wall + cfg.wall_timeout_s
    put_goal = {r.keys.robot: declare_publisher(session, r.keys.goal) for r in robots}
    sent = 0.0

    def paths_in() -> bool:
        nonlocal sent
        if time.monotonic() - sent > GOAL_RESEND_S:  # resent until a path answers (idempotent)
            for r in robots:
                if r.monitor is not None and r.monitor.path is None:
                    put_goal[r.keys.robot](encode(GoalRequest(r.goal[0], r.goal[1], seq=goal_seq)))
            sent = time.monotonic()
        return all(r.monitor is not None and r.monitor.path is not None for r in robots)

    if not _wait("paths", paths_in, children, stop, wall_deadline, changed):
        raise _End("timeout", f"no path within the wall timeout of {cfg.wall_timeout_s:g} s")
    driving = []
    for r in robots:
        assert r.monitor is not None and r.monitor.path is not None
        path = r.monitor.path
        limit = drive_limit(sc.expect, cfg.timeout_s, path.length, cfg.speed_m_s, _robot_top_speed(sc, r))
        r.limit_s = limit
        r.judge = RobotJudge(r.goal, sc.expect.goal_tolerance_m, limit_s=limit)  # t0: the first sample
        if path.status == "no_path":
            r.judge.decide("no_path", path.reason, 0)
        else:
            driving.append(r)
    info = run_info(sc, [(r.keys.robot, r.goal, r.limit_s) for r in robots])
    declare_publisher(session, base.run_info)(encode(info))
    if not driving:
        state.ended_wall = time.monotonic()
        return
    # Hold the clock until every controller has its path (an outside one that says nothing gets a grace).
    grace_deadline = time.monotonic() + cfg.path_grace_s
    for r in driving:
        # ignore: every driving robot has its monitor, and its path (the wait above ends on that)
        seq = r.monitor.path.seq  # type: ignore[union-attr]
        holds = r.monitor.controller_holds  # type: ignore[union-attr]  # its monitor, as above
        limit_at = grace_deadline if r.external else time.monotonic() + cfg.start_timeout_s
        if (
            not _wait(
                "controller path",
                lambda holds=holds, seq=seq: holds(seq),
                children,
                stop,
                limit_at,
                changed,
                allowed_dead=("planner",),  # the path is out: the drive does not need it any more
            )
            and not r.external
        ):
            raise _End("failed", f"the controller of {r.keys.robot!r} never reported holding path {seq}")
    if cfg.sim == "internal":
        try:
            reply = call_service(session, base.sim_service("resume"), timeout_s=5.0)
        except ServiceError as exc:
            raise _End("failed", f"the simulator refused to resume: {exc}") from None
        if reply is None:
            raise _End("failed", "the simulator did not answer the resume service")
    state.drive = (time.monotonic(), 0.0)
    for r in robots:  # judged from here: what an outside simulator published before is not the drive
        assert r.monitor is not None
        with r.monitor.lock:
            r.skip = r.fed = r.counted = len(r.monitor.truth) if cfg.sim == "external" else 0
    own_controllers = {f"controller{'' if len(robots) == 1 else '-' + r.keys.robot}": r for r in robots}
    outside_tokens = {r.keys.alive_controller: r for r in robots if r.external}
    while True:
        _judge_new_samples(robots)
        if all(r.judge is not None and r.judge.outcome is not None for r in robots):
            break
        if stop.is_set():
            raise _End("interrupted", "stopped by a signal")
        for name in children.dead():
            if name.startswith("planner"):  # the path is out: the drive can go on without it
                if name not in state.lost:
                    state.lost.append(name)
                    log.warning("%s", children.death_reason(name))
            elif name in own_controllers or name == "sim":
                raise _End("failed", children.death_reason(name))
        with tokens.lock:
            gone = [k for k in tokens.lost if k in outside_tokens]
        if gone:
            raise _End("failed", f"the outside controller's liveliness token {gone[0]} went away")
        if time.monotonic() > wall_deadline:
            raise _End("timeout", f"no verdict within the wall timeout of {cfg.wall_timeout_s:g} s")
        _progress(robots, state, cfg)
        changed.wait(0.05)
        changed.clear()
    state.ended_wall = time.monotonic()
    if cfg.sim == "internal":
        _finish_sim(session, base, state)


def _robot_top_speed(sc: Scenario, r: _Robot) -> float:
    spec = next((s for s in sc.robots if s.name == r.keys.robot), sc.robots[0] if sc.robots else None)
    model = spec.model if spec is not None else sc.robot
    return float(model.max_speed_m_s)


def _finish_sim(session: zenoh.Session, base: Keys, state: _State) -> None:
    """Stop the clock and read the simulator's counters (best effort: the verdict is already in)."""
    try:
        call_service(session, base.sim_service("pause"), timeout_s=2.0)
        raw = call_service(session, base.sim_service("status"), timeout_s=2.0)
        if raw is not None:
            state.missed_deadlines = int(decode(SimStatus, raw).counters.get("missed_deadlines", 0))
    except (ServiceError, MessageError) as exc:
        log.warning("simulator status at the end: %s", exc)


def _judge_new_samples(robots: list[_Robot]) -> None:
    """Feed every robot's judge the samples whose tick is complete: the next one has arrived, so
    every message of that tick (contacts included) has arrived too (one publisher, in order)."""
    for r in robots:
        m, judge = r.monitor, r.judge
        if m is None or judge is None or judge.outcome is not None:
            continue
        with m.lock:
            new = m.truth[r.fed : max(len(m.truth) - 1, r.fed)]
            contacts = list(m.contacts)
        r.fed += feed(judge, new, contacts)
        r.counted = r.fed


def _progress(robots: list[_Robot], state: _State, cfg: RunConfig) -> None:
    if not cfg.progress:
        return
    m = robots[0].monitor
    if m is None or not m.truth:
        return
    g = m.truth[-1]
    togo = math.hypot(g.x - robots[0].goal[0], g.y - robots[0].goal[1])
    sys.stderr.write(f"\rsim {g.t:6.2f} s  |  {togo:5.2f} m to goal".ljust(78)[:78])
    sys.stderr.flush()


# ---- the summary ------------------------------------------------------------------------------------


def _records(robots: list[_Robot]) -> list[RobotRecord]:
    """What the monitors saw, as the pure summary takes it (truth cut at each robot's verdict)."""
    out = []
    for r in robots:
        m, judge = r.monitor, r.judge
        if m is None:
            out.append(RobotRecord(r.keys.robot, r.goal, limit_s=r.limit_s, judge=judge))
            continue
        with m.lock:
            n = r.counted if judge is not None and judge.outcome is not None else len(m.truth)
            path = m.path
            planned = planned_path(path)
            out.append(
                RobotRecord(
                    robot=r.keys.robot,
                    goal=r.goal,
                    truth=m.truth[r.skip : n],
                    truth_raw=m.truth_raw[r.skip : n],
                    contacts=list(m.contacts),
                    watchdogs=list(m.watchdogs),
                    planned_length_m=path.length if path is not None else 0.0,
                    planned_points=planned.sample(0.005) if planned is not None else None,
                    controller_done=path is not None and path.seq in m.statuses_done,
                    limit_s=r.limit_s,
                    judge=judge,
                )
            )
    return out


def _summarise(
    sc: Scenario, cfg: RunConfig, robots: list[_Robot], state: _State, prefix: str, t_wall: float
) -> RunSummary:
    return summarise(
        sc.name,
        sc.world,
        sc.expect,
        sc.safety_radius,
        _records(robots),
        RunFacts(
            outcome=state.outcome,
            reason=state.reason,
            lost=tuple(state.lost),
            missed_deadlines=state.missed_deadlines,
            wall_time_s=time.monotonic() - t_wall,
            drive_wall_s=(state.ended_wall - state.drive[0]) if state.drive else 0.0,
            endpoint=state.endpoint,
            prefix=prefix,
        ),
    )


def _draw(sc: Scenario, monitor: Monitor, out: Path) -> None:
    """The first robot's planned path and driven trajectory over the scene."""
    from turnpath_hil import viz

    with monitor.lock:
        truth, path = list(monitor.truth), monitor.path
    trajectory = np.array([(g.x, g.y) for g in truth]) if truth else None
    start = (truth[0].x, truth[0].y) if truth else (sc.start.x, sc.start.y)
    viz.draw_scene(
        sc.world,
        sc.safety_radius,
        out,
        path=planned_path(path),
        trajectory=trajectory,
        start=start,
        goal=path.goal if path is not None else sc.goal,
        title=printable(f"{sc.name}: planned vs driven ({monitor.keys.robot})"),
    )


# ---- the library handle -----------------------------------------------------------------------------


class Launch:
    """A ``turnpath-hil run`` in the background of this process: :func:`launch` returns it.

    ``endpoint`` and ``prefix`` are set (and :meth:`ready` returns) once a plain client can
    connect; ``keys(robot)`` gives a robot's key names; :meth:`wait` returns the
    :class:`RunSummary`; :meth:`stop` ends the run early (outcome ``interrupted``).
    """

    def __init__(self, scenario: Scenario, config: RunConfig) -> None:
        self.scenario = scenario
        self.config = config
        self.endpoint = ""
        self.prefix = ""
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._summary: RunSummary | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="turnpath-run", daemon=True)

    def _on_ready(self, endpoint: str, prefix: str) -> None:
        self.endpoint, self.prefix = endpoint, prefix
        self._ready.set()

    def _run(self) -> None:
        try:
            self._summary, _ = run_closed_loop(self.scenario, self.config, self._stop, self._on_ready)
        except BaseException as exc:  # handed to wait()
            self._error = exc
        finally:
            self._ready.set()

    def start(self) -> Launch:
        self._thread.start()
        return self

    def ready(self, timeout: float | None = None) -> bool:
        """True once the endpoint and prefix are usable (False on a timeout or an early end)."""
        return self._ready.wait(timeout) and bool(self.endpoint)

    def keys(self, robot: str = DEFAULT_ROBOT) -> Keys:
        if not self.ready(self.config.start_timeout_s):
            raise NodeError("the run never became ready")
        return Keys(self.prefix, robot)

    def wait(self, timeout: float | None = None) -> RunSummary:
        """The summary once the run ended; ``TimeoutError`` if it has not within ``timeout``."""
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError(f"the run did not end within {timeout} s")
        if self._error is not None:
            raise self._error
        assert self._summary is not None
        return self._summary

    def stop(self) -> RunSummary:
        """End the run now (every child stopped within 2 s) and return its summary."""
        self._stop.set()
        return self.wait(30.0)

    def __enter__(self) -> Launch:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._thread.is_alive():
            self.stop()


@contextmanager
def launch(scenario: Scenario | str | os.PathLike[str], **options: Any) -> Iterator[Launch]:
    """The processes of ``turnpath-hil run`` in the background: ``with launch(sc, controller="external")
    as run: ...; run.wait()``. ``options`` are :class:`RunConfig` fields; every child is stopped on
    every way out of the ``with``."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    handle = Launch(sc, RunConfig(**options)).start()
    try:
        handle.ready(RunConfig(**options).start_timeout_s + 30.0)
        yield handle
    finally:
        if handle._thread.is_alive():
            handle.stop()


# ---- the command ------------------------------------------------------------------------------------

_DEFAULTS = {f.name: f.default for f in dataclasses.fields(RunConfig)}


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    d = _DEFAULTS
    p = subparsers.add_parser(
        "run",
        help="the closed loop: simulator + planner + controller, to the goal",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("scenario", type=Path)
    p.add_argument(
        "--goal", nargs=2, type=finite_float, metavar=("X", "Y"), help="override the scenario's goal [m]"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    p.add_argument(
        "--png", type=Path, metavar="FILE", help="draw the scene, planned path and driven trajectory"
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--realtime", action="store_true", help="pace the simulator to the wall clock")
    p.add_argument("--gui", action="store_true", help="open the PyBullet window")
    for role, what in (
        ("sim", "the simulator role to outside code (another simulator, a real robot)"),
        ("controller", "the controller role to outside code"),
        ("planner", "the planner role to outside code"),
    ):
        p.add_argument(
            f"--{role}", choices=("internal", "external"), default=d[role], help=f"external: leave {what}"
        )
    p.add_argument(
        "--external-controller",
        action="append",
        default=[],
        metavar="ROBOT",
        help="leave this robot's controller to outside code (repeatable; several-robot scenarios)",
    )
    p.add_argument(
        "--speed",
        type=positive_float,
        default=d["speed_m_s"],
        help=f"controller cruise speed [m/s] (default {d['speed_m_s']:g}); also the time limit's speed",
    )
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=None,
        help="sim seconds the drive may take (default: expect.max_time, else 20 s + 3 x length / speed)",
    )
    p.add_argument(
        "--wall-timeout",
        type=positive_float,
        default=d["wall_timeout_s"],
        help=f"give up after this much wall time [s] (default {d['wall_timeout_s']:g})",
    )
    p.add_argument(
        "--start-timeout",
        type=positive_float,
        default=d["start_timeout_s"],
        help=f"wall seconds for every part to come up (default {d['start_timeout_s']:g})",
    )
    p.add_argument(
        "--path-grace",
        type=positive_float,
        default=d["path_grace_s"],
        help="wall seconds an outside controller that publishes no status gets to take its path"
        f" before the clock starts (default {d['path_grace_s']:g})",
    )
    p.add_argument(
        "--tick-deadline",
        type=positive_float,
        default=d["tick_deadline_s"],
        help="lockstep: wall seconds the simulator waits for a tick's command"
        f" (default {d['tick_deadline_s']:g})",
    )
    p.add_argument(
        "--port", type=port_number, default=None, help="hub port on 127.0.0.1 (default: the OS picks one)"
    )
    p.add_argument("--prefix", default=None, help="key prefix (default: a fresh turnpath-<8 hex> per run)")
    p.add_argument("--robot", default=d["robot"], help="robot namespace")
    p.add_argument(
        "--seed",
        type=non_negative_int,
        default=d["seed"],
        help="the simulator's encoder-noise seed (default 0)",
    )
    p.add_argument("--log-dir", type=Path, default=None, help="write each child's log to DIR/<role>.log")
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help="record the run: every bus message plus ROS 2 topics, sim-time stamped (docs/recording.md)",
    )
    p.add_argument(
        "--view",
        type=port_number,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the run live over the Foxglove WebSocket protocol on 127.0.0.1 (default port 8765)",
    )
    p.add_argument(
        "--child-log-level",
        type=log_level,
        default=d["child_log_level"],
        help="log level of the child processes",
    )
    p.set_defaults(handler=run_run)
    return p


def config_from_args(args: argparse.Namespace) -> RunConfig:
    return RunConfig(
        speed_m_s=args.speed,
        goal=tuple(args.goal) if args.goal else None,
        timeout_s=args.timeout,
        wall_timeout_s=args.wall_timeout,
        start_timeout_s=args.start_timeout,
        path_grace_s=args.path_grace,
        tick_deadline_s=args.tick_deadline,
        port=args.port,
        prefix=args.prefix,
        robot=args.robot,
        realtime=args.realtime,
        gui=args.gui,
        sim=args.sim,
        planner=args.planner,
        controller=args.controller,
        external_controllers=tuple(args.external_controller),
        log_dir=args.log_dir,
        record=args.record,
        seed=args.seed,
        view_port=args.view,
        child_log_level=args.child_log_level,
        progress=not args.quiet and not args.json and sys.stderr.isatty(),
    )


def run_run(args: argparse.Namespace) -> int:
    """``turnpath-hil run``: 0 when every check passed, 1 when one failed, 2 for bad input, 130 on
    a signal."""
    try:
        sc = load_scenario(args.scenario)
        cfg = config_from_args(args)
    except (TurnpathError, ValueError) as exc:
        print(f"turnpath-hil run: {printable(str(exc))}", file=sys.stderr)
        return 2
    outputs = (
        ("--png", args.png, False),
        ("--log-dir", args.log_dir, True),
        ("--record", args.record, False),
    )
    for flag, target, directory in outputs:
        problem = output_problem(target, directory=directory) if target is not None else None
        if problem:
            print(f"turnpath-hil run: {flag} {printable(str(target))}: {problem}", file=sys.stderr)
            return 2
    try:
        with install_stop_signals() as stop:  # SIGINT/SIGTERM end the run; its summary still prints
            summary, monitors = run_closed_loop(sc, cfg, stop)
    except TurnpathError as exc:
        print(f"turnpath-hil run: {printable(str(exc))}", file=sys.stderr)
        return 2
    if cfg.progress:
        sys.stderr.write("\r" + " " * 78 + "\r")
    if args.json:
        print(summary_json(summary))
    else:
        print(summary_text(summary))
    if args.png is not None and monitors:
        try:
            _draw(sc, monitors[0], args.png)
        except OSError as exc:  # checked before the run; a verdict is never changed by a drawing
            print(f"turnpath-hil run: --png {printable(str(args.png))}: {exc}", file=sys.stderr)
    if summary.outcome == "interrupted":
        return 130
    return 0 if summary.passed else 1
