"""The main job: ``turnpath-hil run SCENARIO`` starts simulator, planner and controller as three
OS processes on a private loopback Zenoh network, sends the goal, and ends when the goal is
reached, on a collision, or on a timeout. Lockstep by default.

The simulator is the hub: it listens on a free 127.0.0.1 port and the launcher, planner and
controller connect to it as Zenoh clients, so commands and odometry cross one hop only and nothing
else opens a listening socket. With ``--sim external`` the launcher listens instead, for the
outside simulator or robot to connect to.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path

import zenoh
from shapely.geometry import LineString, Point

from turnpath_hil.bus import BusConfig, Keys, RejectCounter, encode, open_session
from turnpath_hil.bus.convert import segments_of
from turnpath_hil.bus.keys import DEFAULT_PREFIX, DEFAULT_ROBOT
from turnpath_hil.bus.messages import (
    ContactEvent,
    ControllerStatus,
    GoalRequest,
    GroundTruth,
    PathMessage,
    WatchdogEvent,
)
from turnpath_hil.errors import TurnpathError
from turnpath_hil.nodes.common import call_service, declare_publisher, wait_for_liveliness
from turnpath_hil.planner.path import PlannedPath
from turnpath_hil.scenario import Scenario, load_scenario, world_clearance

__all__ = ["RunSummary", "add_parser", "run_run"]

log = logging.getLogger(__name__)

STOP_GRACE_S = 1.5  # SIGTERM, then SIGKILL after this: all children are gone within 2 s


@dataclass
class RobotSummary:
    """One robot's outcome and metrics, measured on the simulator's ground truth."""

    robot: str
    reached: bool
    outcome: str  # reached | no_path | collision | timeout | interrupted | failed
    reason: str
    planned_length_m: float
    driven_length_m: float
    min_clearance_m: float  # robot centre vs the raw obstacles and walls
    max_cross_track_m: float  # ground truth vs the planned path
    goal_error_m: float
    contacts: int
    watchdog_events: int


@dataclass
class RunSummary:
    """What ``run --json`` prints. With several robots the top-level metrics are the worst (or
    the total) over the robots, and ``robots`` lists each one."""

    scenario: str
    reached: bool
    outcome: str
    reason: str
    sim_time_s: float
    wall_time_s: float
    planned_length_m: float
    driven_length_m: float
    min_clearance_m: float
    max_cross_track_m: float
    goal_error_m: float
    contacts: int
    watchdog_events: int
    safety_radius_m: float
    ticks: int
    drive_sim_s: float  # sim time from the goal being sent to the end
    drive_wall_s: float  # wall time of the same span (the lockstep loop's own speed)
    robots: list[RobotSummary]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Children:
    """The child processes of one run; :meth:`stop` ends them all within 2 s, on every path."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str], log_file: Path | None) -> None:
        out = open(log_file, "wb") if log_file is not None else subprocess.DEVNULL  # noqa: SIM115
        try:
            self.procs[name] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out)
        finally:
            if log_file is not None:
                out.close()  # type: ignore[union-attr]

    def dead(self) -> list[str]:
        return [name for name, p in self.procs.items() if p.poll() is not None]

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


class Monitor:
    """Collects what the launcher watches; callbacks only append under a lock."""

    def __init__(self, session: zenoh.Session, keys: Keys, changed: threading.Event) -> None:
        self.keys = keys
        self.lock = threading.Lock()
        self.rejects = RejectCounter("launcher")
        self.truth: list[GroundTruth] = []
        self.contacts: list[ContactEvent] = []
        self.watchdogs: list[WatchdogEvent] = []
        self.status: ControllerStatus | None = None
        self.path: PathMessage | None = None
        self.changed = changed
        self.outcome: tuple[str, str] | None = None  # (outcome, reason) once this robot is finished
        decoders = {
            keys.ground_truth: (GroundTruth, self.truth.append),
            keys.contacts: (ContactEvent, self.contacts.append),
            keys.watchdog: (WatchdogEvent, self.watchdogs.append),
            keys.controller_status: (ControllerStatus, lambda m: setattr(self, "status", m)),
            keys.path: (PathMessage, lambda m: setattr(self, "path", m)),
        }
        self.subs = [
            session.declare_subscriber(key, self._handler(key, cls, sink))
            for key, (cls, sink) in decoders.items()
        ]

    def _handler(self, key: str, cls: type, sink):  # type: ignore[no-untyped-def]
        decode = self.rejects.decoder(cls, key)

        def on_sample(sample: zenoh.Sample) -> None:
            msg = decode(sample.payload.to_bytes())
            if msg is not None:
                with self.lock:
                    sink(msg)
                self.changed.set()

        return on_sample

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def _child_argv(role: str, args: argparse.Namespace, endpoint: str, keys: Keys) -> list[str]:
    """argv of one child; the planner and controller serve the robot namespace of ``keys``."""
    base = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", args.child_log_level, role]
    bus = ["--connect", endpoint, "--prefix", keys.prefix, "--robot", keys.robot]
    if role == "sim":
        bus[0] = "--listen"
        argv = [*base, str(args.scenario), *bus, "--mode", "realtime" if args.realtime else "lockstep"]
        if args.gui:
            argv.append("--gui")
        if args.start_paused:
            argv.append("--start-paused")
        return argv
    if role == "controller":
        return [*base, *bus, "--speed", str(args.speed)]
    if args.sim == "external":  # no world service to ask: the planner reads the scenario itself
        return [*base, str(args.scenario), *bus]
    return [*base, *bus]


def _measure(
    sc: Scenario, path: PathMessage | None, truth: list[GroundTruth], goal: tuple[float, float]
) -> dict[str, float]:
    out = {
        "driven_length_m": 0.0,
        "min_clearance_m": math.nan,
        "max_cross_track_m": math.nan,
        "goal_error_m": math.nan,
    }
    if not truth:
        return out
    xy = [(g.x, g.y) for g in truth]
    out["driven_length_m"] = sum(math.dist(a, b) for a, b in itertools.pairwise(xy))
    sampled = [*xy[:: max(1, len(xy) // 4000)], xy[-1]]  # at most ~4000 clearance queries
    out["min_clearance_m"] = min(world_clearance(sc.world, x, y) for x, y in sampled)
    planned = _planned(path)
    if planned is not None:
        line = LineString(planned.sample(0.005))
        out["max_cross_track_m"] = max(line.distance(Point(x, y)) for x, y in xy)
        out["goal_error_m"] = math.dist(xy[-1], planned.goal)
    else:
        out["goal_error_m"] = math.dist(xy[-1], goal)
    return out


def _progress(text: str, enabled: bool) -> None:
    if enabled:
        sys.stderr.write("\r" + text.ljust(78)[:78])
        sys.stderr.flush()


@dataclass
class _Drive:
    outcome: str = "failed"  # of the whole run: interrupted | timeout | failed, else from the robots
    reason: str = ""
    started: tuple[float, float] | None = None  # (wall, sim) when the goals first went out
    ended: float = 0.0  # wall


def _robot_outcome(m: Monitor) -> tuple[str, str] | None:
    with m.lock:
        path = m.path if m.path is not None and m.path.goal_seq == 1 else None
        status, contact = m.status, (m.contacts[0] if m.contacts else None)
    if path is not None and path.status == "no_path":
        return "no_path", path.reason
    if contact is not None:
        return "collision", contact.other
    if path is not None and status is not None and status.path_seq == path.seq and status.mode == "done":
        return "reached", ""
    return None


def _drive(
    session: zenoh.Session,
    monitors: list[Monitor],
    goals: list[tuple[float, float]],
    children: Children,
    outside: list[str],
    args: argparse.Namespace,
    stop: threading.Event,
    t_wall: float,
    show: bool,
) -> _Drive:
    """Wait for the parts, send each robot's goal (resent until a path answers it), watch to the end."""
    drive = _Drive()
    keys = monitors[0].keys
    waits = [("sim", keys.alive_sim), ("planner", keys.alive_planner)]
    waits += [(f"controller of {m.keys.robot!r}", m.keys.alive_controller) for m in monitors]
    for role, key in waits:
        limit = args.wall_timeout if role in outside else args.start_timeout  # people start those
        if not wait_for_liveliness(session, key, limit, stop):
            if stop.is_set():
                drive.outcome, drive.reason = "interrupted", "stopped by a signal"
                return drive
            dead = children.dead()
            raise TurnpathError(
                f"{role} did not come up within {limit:.0f} s"
                + (f" ({', '.join(dead)} exited)" if dead else "")
            )
    if args.start_paused and call_service(session, keys.sim_service("resume"), timeout_s=5.0) is None:
        raise TurnpathError("the simulator did not answer the resume service")
    put_goal = {m.keys.robot: declare_publisher(session, m.keys.goal) for m in monitors}
    goal_sent_wall = 0.0
    deadline_wall = t_wall + args.wall_timeout
    changed = monitors[0].changed
    while not stop.is_set():
        now = time.monotonic()
        lasts = [m.truth[-1] if m.truth else None for m in monitors]
        t_sim = max((g.t for g in lasts if g is not None), default=0.0)
        for m in monitors:
            if m.outcome is None:
                m.outcome = _robot_outcome(m)
        if now - goal_sent_wall > 1.0:
            for m, goal in zip(monitors, goals, strict=True):
                if m.path is None or m.path.goal_seq != 1:
                    put_goal[m.keys.robot](
                        encode(GoalRequest(goal[0], goal[1], seq=1))
                    )  # until a path answers
            goal_sent_wall = now
            if drive.started is None:
                drive.started = (now, t_sim)
        if all(m.outcome is not None for m in monitors):
            drive.outcome = "reached" if all(m.outcome[0] == "reached" for m in monitors) else "failed"  # type: ignore[index]
            break
        if drive.started is not None and t_sim - drive.started[1] > args.timeout:
            drive.outcome, drive.reason = "timeout", f"goal not reached after {args.timeout:g} s of sim time"
            break
        if now > deadline_wall:
            drive.outcome, drive.reason = (
                "timeout",
                f"goal not reached after {args.wall_timeout:g} s of wall time",
            )
            break
        if children.dead():
            drive.outcome, drive.reason = "failed", f"{', '.join(children.dead())} exited early"
            break
        if lasts[0] is not None:
            togo = math.dist((lasts[0].x, lasts[0].y), goals[0])
            _progress(f"sim {t_sim:6.2f} s  |  {togo:5.2f} m to goal  |  wall {now - t_wall:5.1f} s", show)
        changed.wait(0.05)
        changed.clear()
    else:
        drive.outcome, drive.reason = "interrupted", "stopped by a signal"
    drive.ended = time.monotonic()
    for m in monitors:
        if m.outcome is None:
            m.outcome = (drive.outcome, drive.reason)
    return drive


def _robot_summary(sc: Scenario, m: Monitor, goal: tuple[float, float]) -> RobotSummary:
    with m.lock:
        truth, path = list(m.truth), m.path
        n_contacts, n_watchdog = len(m.contacts), len(m.watchdogs)
    outcome, reason = m.outcome or ("failed", "")
    return RobotSummary(
        robot=m.keys.robot,
        reached=outcome == "reached",
        outcome=outcome,
        reason=reason,
        planned_length_m=path.length if path is not None else 0.0,
        contacts=n_contacts,
        watchdog_events=n_watchdog,
        **_measure(sc, path, truth, goal),
    )


def run_closed_loop(
    sc: Scenario, args: argparse.Namespace, stop: threading.Event
) -> tuple[RunSummary, list[Monitor]]:
    """Start the parts, drive every robot to its goal, stop every child; the summary and the records."""
    base = Keys(args.prefix, args.robot)
    robots = sc.robots if len(sc.robots) > 1 else ()
    keys = [base.for_robot(r.name) for r in robots] or [base]
    goals = [r.goal for r in robots] or [tuple(args.goal) if args.goal else sc.goal]
    for k, goal in zip(keys, goals, strict=True):
        if goal is None:
            raise TurnpathError(f"{sc.source}: goal: no goal for robot {k.robot!r}; pass --goal X Y")
    endpoint = f"tcp/127.0.0.1:{args.port or free_port()}"
    show = not args.quiet and not args.json and sys.stderr.isatty()
    # Our own simulator starts paused and is resumed once every part is up, so no tick passes
    # (and no watchdog fires) while the others are still starting.
    args.start_paused = args.sim == "internal"
    outside_controllers = [
        k.robot for k in keys if args.controller == "external" or k.robot in args.external_controller
    ]
    outside = [r for r in ("sim", "planner") if getattr(args, r) == "external"]
    outside += [f"controller of {r!r}" for r in outside_controllers]  # the names _drive waits under
    logs = Path(args.log_dir) if args.log_dir else None
    if logs is not None:
        logs.mkdir(parents=True, exist_ok=True)
    if args.sim == "internal":
        bus = BusConfig(connect=(endpoint,), connect_timeout_s=args.start_timeout)
    else:
        bus = BusConfig(listen=(endpoint,))
    if outside:
        print(
            f"waiting for external {', '.join(outside)}: connect to {endpoint}, prefix {base.prefix!r} "
            f"(keys in docs/protocol.md)",
            file=sys.stderr,
            flush=True,
        )
    t_wall = time.monotonic()
    children = Children()
    changed = threading.Event()
    with ExitStack() as stack:
        stack.callback(children.stop)
        if args.sim == "internal":
            children.start(
                "sim", _child_argv("sim", args, endpoint, base), logs / "sim.log" if logs else None
            )
        for k in keys:
            tag = "" if len(keys) == 1 else f"-{k.robot}"
            if args.planner == "internal":
                children.start(
                    f"planner{tag}",
                    _child_argv("planner", args, endpoint, k),
                    logs / f"planner{tag}.log" if logs else None,
                )
            if k.robot not in outside_controllers:
                children.start(
                    f"controller{tag}",
                    _child_argv("controller", args, endpoint, k),
                    logs / f"controller{tag}.log" if logs else None,
                )
        try:
            session = stack.enter_context(open_session(bus))
        except TurnpathError:
            raise TurnpathError(
                f"the simulator did not come up on {endpoint} within {args.start_timeout:.0f} s"
            ) from None
        monitors = [Monitor(session, k, changed) for k in keys]
        for m in monitors:
            stack.callback(m.close)
        drive = _drive(session, monitors, goals, children, outside, args, stop, t_wall, show)  # type: ignore[arg-type]
    _progress("", show)
    if show:
        sys.stderr.write("\r")
    per_robot = [_robot_summary(sc, m, g) for m, g in zip(monitors, goals, strict=True)]  # type: ignore[arg-type]
    truth = monitors[0].truth
    failed = next((r for r in per_robot if not r.reached), None)
    summary = RunSummary(
        scenario=sc.name,
        reached=failed is None and drive.outcome == "reached",
        outcome=drive.outcome
        if drive.outcome in ("interrupted", "timeout") or failed is None
        else failed.outcome,
        reason=drive.reason
        if drive.outcome in ("interrupted", "timeout") or failed is None
        else failed.reason,
        sim_time_s=truth[-1].t if truth else 0.0,
        wall_time_s=time.monotonic() - t_wall,
        planned_length_m=sum(r.planned_length_m for r in per_robot),
        driven_length_m=sum(r.driven_length_m for r in per_robot),
        min_clearance_m=min(r.min_clearance_m for r in per_robot),
        max_cross_track_m=max(r.max_cross_track_m for r in per_robot),
        goal_error_m=max(r.goal_error_m for r in per_robot),
        contacts=sum(r.contacts for r in per_robot),
        watchdog_events=sum(r.watchdog_events for r in per_robot),
        safety_radius_m=sc.safety_radius,
        ticks=truth[-1].tick if truth else 0,
        drive_sim_s=(truth[-1].t - drive.started[1]) if truth and drive.started else 0.0,
        drive_wall_s=(drive.ended - drive.started[0]) if drive.started else 0.0,
        robots=per_robot,
    )
    return summary, monitors


def _print_summary(s: RunSummary) -> None:
    rt = s.drive_sim_s / s.drive_wall_s if s.drive_wall_s > 0 else math.nan
    lines = [
        f"{s.scenario}: {s.outcome.upper()}" + (f" ({s.reason})" if s.reason else ""),
        f"  drove {s.drive_sim_s:.2f} s of sim time in {s.drive_wall_s:.2f} s ({rt:.1f}x real time),"
        f" {s.ticks} ticks; {s.wall_time_s:.2f} s wall with start-up",
        f"  planned {s.planned_length_m:.3f} m, driven {s.driven_length_m:.3f} m",
        f"  min clearance {s.min_clearance_m:.3f} m (R = {s.safety_radius_m:.3f} m),"
        f" max cross-track {s.max_cross_track_m:.4f} m",
        f"  goal error {s.goal_error_m:.4f} m, contacts {s.contacts}, watchdog events {s.watchdog_events}",
    ]
    if len(s.robots) > 1:
        for r in s.robots:
            lines.append(
                f"  {r.robot}: {r.outcome}"
                + (f" ({r.reason})" if r.reason else "")
                + f", driven {r.driven_length_m:.3f} m, cross-track {r.max_cross_track_m:.4f} m,"
                f" goal error {r.goal_error_m:.4f} m, contacts {r.contacts}"
            )
    print("\n".join(lines))


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "run",
        help="the closed loop: simulator + planner + controller, to the goal",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("scenario", type=Path)
    p.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="override the scenario's goal [m]")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    p.add_argument(
        "--png", type=Path, metavar="FILE", help="draw the scene, planned path and driven trajectory"
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--realtime", action="store_true", help="pace the simulator to the wall clock")
    p.add_argument("--gui", action="store_true", help="open the PyBullet window")
    p.add_argument(
        "--sim",
        choices=("internal", "external"),
        default="internal",
        help="external: leave the simulator role to outside code (another simulator, a real robot)",
    )
    p.add_argument(
        "--controller",
        choices=("internal", "external"),
        default="internal",
        help="external: leave the controller role to outside code",
    )
    p.add_argument(
        "--external-controller",
        action="append",
        default=[],
        metavar="ROBOT",
        help="leave this robot's controller to outside code (repeatable; several-robot scenarios)",
    )
    p.add_argument(
        "--planner",
        choices=("internal", "external"),
        default="internal",
        help="external: leave the planner role to outside code",
    )
    p.add_argument("--speed", type=float, default=0.25, help="controller cruise speed [m/s]")
    p.add_argument(
        "--timeout",
        type=float,
        default=120.0,
        help="give up after this much sim time [s] from the goal being sent",
    )
    p.add_argument("--wall-timeout", type=float, default=300.0, help="give up after this much wall time [s]")
    p.add_argument("--start-timeout", type=float, default=30.0, help="wall seconds for the parts to come up")
    p.add_argument("--port", type=int, default=0, help="hub port on 127.0.0.1 (default: a free one)")
    p.add_argument("--prefix", default=DEFAULT_PREFIX, help="key prefix")
    p.add_argument("--robot", default=DEFAULT_ROBOT, help="robot namespace")
    p.add_argument("--log-dir", default=None, help="write each child's log to DIR/<role>.log")
    p.add_argument("--child-log-level", default="WARNING", help="log level of the child processes")
    p.set_defaults(handler=run_run, start_paused=False)
    return p


def run_run(args: argparse.Namespace) -> int:
    try:
        sc = load_scenario(args.scenario)
    except TurnpathError as exc:
        print(f"turnpath-hil run: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary, monitors = run_closed_loop(sc, args, stop)
    except TurnpathError as exc:
        print(f"turnpath-hil run: {exc}", file=sys.stderr)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if args.json:
        # Strict JSON: a metric that could not be measured (no path, no motion) is null, not NaN.
        print(json.dumps(_finite_or_null(asdict(summary)), allow_nan=False))
    else:
        _print_summary(summary)
    if args.png is not None:
        _draw(sc, monitors[0], args.png)
    if summary.outcome == "interrupted":
        return 130
    return 0 if summary.reached and summary.contacts == 0 else 1


def _finite_or_null(value: object) -> object:
    """Strict JSON: a metric that could not be measured (no path, no motion) is null, not NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_null(v) for v in value]
    return value


def _planned(path: PathMessage | None) -> PlannedPath | None:
    if path is None or path.status != "ok" or not path.segments:
        return None
    return PlannedPath(
        segments_of(path),
        path.turning_points,
        path.length,
        path.min_clearance,
        path.planning_ms,
        path.safety_radius,
        path.start,
        path.goal,
    )


def _draw(sc: Scenario, monitor: Monitor, out: Path) -> None:
    """The first robot's planned path and driven trajectory over the scene."""
    import numpy as np

    from turnpath_hil import viz

    with monitor.lock:
        truth, path = list(monitor.truth), monitor.path
    trajectory = np.array([(g.x, g.y) for g in truth]) if truth else None
    start = (truth[0].x, truth[0].y) if truth else (sc.start.x, sc.start.y)
    viz.draw_scene(
        sc.world,
        sc.safety_radius,
        out,
        path=_planned(path),
        trajectory=trajectory,
        start=start,
        goal=path.goal if path is not None else sc.goal,
        title=f"{sc.name}: planned vs driven ({monitor.keys.robot})",
    )
