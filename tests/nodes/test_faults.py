"""Faults and hostile input with real processes: controller killed or hung, a flood of malformed
messages, and determinism across fresh runs.

The test starts the parts itself (no launcher) so it can kill one: the PyBullet simulator
listening on a free loopback port, the planner and the controller connecting to it. The test's
own session is the operator: it sends the goal, resumes the paused simulator once the path is
out (so every run starts its tick 0 with the same path), and records every tick's ground truth,
odometry, wheel command, watchdog event and controller status.

Timings are never asserted: sim-time quantities (ticks) are, and wall-clock figures are printed
(``-s``) for docs/reliability.md.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from tests.conftest import REPO, SCENARIOS, free_port
from tests.nodes.test_sockets import sockets_of, violations
from turnpath_hil.bus import BusConfig, Keys, close_bounded, decode, encode
from turnpath_hil.bus.messages import (
    ContactEvent,
    ControllerStatus,
    GoalRequest,
    GroundTruth,
    Odometry,
    PathMessage,
    PlannerStatus,
    SimStatus,
    WatchdogEvent,
    WheelCommand,
)
from turnpath_hil.bus.session import zenoh_config
from turnpath_hil.errors import MessageError
from turnpath_hil.nodes.common import call_service, wait_for_liveliness
from turnpath_hil.scenario import load_scenario

pytestmark = pytest.mark.slow

SCENARIO = SCENARIOS / "paper" / "fig9a.yaml"
CONTROL_HZ = 50
CMD_TIMEOUT_S = 0.25  # the simulator's default watchdog
WAIT_S = 120.0  # hang guard for any one wait (never a timing claim)
# Lockstep waits this long for each tick's command: with the controller dead or stopped every tick
# costs all of it (13 ticks to the watchdog, 40 after it, the new controller's start-up), so the
# controller-fault tests keep it short; the live controller still answers well within it.
FAULT_TICK_DEADLINE_S = 0.1
FLOOD_PER_KEY = 10_000


def wait_until(cond: threading.Condition, predicate: Callable[[], bool], timeout: float = WAIT_S) -> bool:
    with cond:
        return cond.wait_for(predicate, timeout)


class Part:
    """One node process (``python -m turnpath_hil.cli ROLE ...``), logging to a file."""

    def __init__(self, name: str, argv: list[str], log_dir: Path) -> None:
        self.name = name
        self.log = log_dir / f"{name}.log"
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "turnpath_hil.cli", *argv],
                cwd=REPO,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=out,
            )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def rss_kb(self) -> int:
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        raise AssertionError(f"{self.name}: no VmRSS")

    def stop(self) -> None:
        """SIGCONT (in case it was stopped), SIGTERM, then SIGKILL; always reaped."""
        if self.proc.poll() is None:
            os.kill(self.pid, signal.SIGCONT)
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-1500:] if self.log.exists() else ""


@dataclass
class Record:
    """What the operator saw, by tick. Callbacks only append under the condition's lock."""

    cond: threading.Condition = field(default_factory=threading.Condition)
    truth: dict[int, bytes] = field(default_factory=dict)  # raw payloads: hashed as they came
    truth_msgs: dict[int, GroundTruth] = field(default_factory=dict)
    odom: dict[int, Odometry] = field(default_factory=dict)
    commands: list[WheelCommand] = field(default_factory=list)
    watchdogs: list[WatchdogEvent] = field(default_factory=list)
    statuses: list[ControllerStatus] = field(default_factory=list)
    contacts: list[ContactEvent] = field(default_factory=list)
    paths: list[PathMessage] = field(default_factory=list)
    planner: list[PlannerStatus] = field(default_factory=list)

    def last_tick(self) -> int:
        return max(self.truth, default=-1)

    def done(self, after: int = -1) -> ControllerStatus | None:
        return next((s for s in self.statuses if s.mode == "done" and s.tick > after), None)

    def trajectory_hash(self, upto: int) -> str:
        """SHA-256 of every tick's ground-truth payload for ticks 0..upto (all must be there)."""
        missing = [k for k in range(upto + 1) if k not in self.truth]
        assert not missing, f"ground truth missing for ticks {missing[:10]}..."
        digest = hashlib.sha256()
        for k in range(upto + 1):
            digest.update(self.truth[k])
        return digest.hexdigest()


class Loop:
    """Simulator + planner + controller as separate processes, and the operator's session."""

    def __init__(self, tmp: Path, *, tick_deadline_s: float) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.keys = Keys(f"t{uuid.uuid4().hex[:8]}")
        self.bus = ["--prefix", self.keys.prefix]
        self.tick_deadline_s = tick_deadline_s
        self.scenario = load_scenario(SCENARIO)
        self.parts: dict[str, Part] = {}
        self.rec = Record()
        self.session: zenoh.Session | None = None
        self._entities: list[object] = []
        self._controllers = 0

    # -- processes --------------------------------------------------------------------------
    def start_sim(self, mode: str = "lockstep") -> Part:
        self.parts["sim"] = Part(
            "sim",
            [
                "sim",
                str(SCENARIO),
                "--listen",
                self.endpoint,
                *self.bus,
                "--start-paused",
                "--lidar-rate",
                "0",
                "--mode",
                mode,
                "--tick-deadline",
                str(self.tick_deadline_s),
            ],
            self.tmp,
        )
        return self.parts["sim"]

    def start_planner(self) -> Part:
        self.parts["planner"] = Part("planner", ["planner", "--connect", self.endpoint, *self.bus], self.tmp)
        return self.parts["planner"]

    def start_controller(self) -> Part:
        self._controllers += 1
        name = f"controller{self._controllers}"
        self.parts[name] = Part(name, ["controller", "--connect", self.endpoint, *self.bus], self.tmp)
        return self.parts[name]

    # -- the operator's session ---------------------------------------------------------------
    def connect(self) -> zenoh.Session:
        conf = zenoh_config(BusConfig(connect=(self.endpoint,)))
        conf.insert_json5("connect/timeout_ms", "60000")  # bounded: fail, not hang, if the sim never listens
        conf.insert_json5("connect/exit_on_failure", "true")
        self.session = s = zenoh.open(conf)
        k, rec = self.keys, self.rec

        def sink(cls: type, store: Callable[[object, bytes], None]) -> Callable[[zenoh.Sample], None]:
            def on_sample(sample: zenoh.Sample) -> None:
                raw = sample.payload.to_bytes()
                try:
                    msg = decode(cls, raw)
                except MessageError:
                    return  # the flood test's own garbage on keys we also watch
                with rec.cond:
                    store(msg, raw)
                    rec.cond.notify_all()

            return on_sample

        def truth(m: GroundTruth, raw: bytes) -> None:
            rec.truth[m.tick] = raw
            rec.truth_msgs[m.tick] = m

        subscriptions = {
            k.ground_truth: (GroundTruth, truth),
            k.odom: (Odometry, lambda m, _r: rec.odom.__setitem__(m.tick, m)),
            k.cmd_wheels: (WheelCommand, lambda m, _r: rec.commands.append(m)),
            k.watchdog: (WatchdogEvent, lambda m, _r: rec.watchdogs.append(m)),
            k.controller_status: (ControllerStatus, lambda m, _r: rec.statuses.append(m)),
            k.contacts: (ContactEvent, lambda m, _r: rec.contacts.append(m)),
            k.path: (PathMessage, lambda m, _r: rec.paths.append(m)),
            k.planner_status: (PlannerStatus, lambda m, _r: rec.planner.append(m)),
        }
        self._entities = [
            s.declare_subscriber(key, sink(cls, store)) for key, (cls, store) in subscriptions.items()
        ]
        return s

    def wait_alive(self, key: str) -> None:
        assert self.session is not None
        assert wait_for_liveliness(self.session, key, WAIT_S), f"{key} never came up\n{self._tails()}"

    def start_all(self) -> None:
        """Start the three parts, wait for them, send the goal, wait for its path, resume time."""
        self.start_sim()
        self.start_planner()
        self.start_controller()
        self.connect()
        for key in (self.keys.alive_sim, self.keys.alive_planner, self.keys.alive_controller):
            self.wait_alive(key)
        self.send_goal(seq=1)
        self.resume()

    def send_goal(self, seq: int) -> PathMessage:
        goal = self.scenario.robots[0].goal  # the one robot of the scenarios these runs take
        assert self.session is not None and goal is not None
        gx, gy = goal
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:  # resent until the planner answers (it may be starting)
            self.session.put(self.keys.goal, encode(GoalRequest(gx, gy, seq=seq)))
            if wait_until(self.rec.cond, lambda: any(p.goal_seq == seq for p in self.rec.paths), 1.0):
                path = next(p for p in self.rec.paths if p.goal_seq == seq)
                assert path.status == "ok", path
                return path
        raise AssertionError(f"no path for goal {seq}\n{self._tails()}")

    def call(self, service: str) -> bytes:
        """Call a simulator service; asked again while nobody answers (a query that finds no
        queryable ends at once, e.g. while this client is still reconnecting to a restarted sim)."""
        assert self.session is not None
        deadline = time.monotonic() + WAIT_S
        while True:
            reply = call_service(self.session, self.keys.sim_service(service), timeout_s=10.0)
            if reply is not None or time.monotonic() > deadline:
                break
            time.sleep(0.1)  # back-off between attempts (the loop itself waits on the reply)
        assert reply is not None, f"no reply from {service}"
        return reply

    def resume(self) -> None:
        assert json.loads(self.call("resume"))["ok"] is True

    def status(self) -> SimStatus:
        return decode(SimStatus, self.call("status"))

    def wait_for(self, predicate: Callable[[Record], bool], what: str) -> None:
        ok = wait_until(self.rec.cond, lambda: predicate(self.rec))
        assert ok, f"timed out waiting for {what}\n{self._tails()}"

    def wait_done(self, after: int = -1) -> ControllerStatus:
        self.wait_for(lambda r: r.done(after) is not None or bool(r.contacts), "the goal")
        assert not self.rec.contacts, self.rec.contacts[:3]
        done = self.rec.done(after)
        assert done is not None
        return done

    def distance_to_goal(self, tick: int) -> float:
        # each key has its own callback thread: the status saying "done" may come before that tick's pose
        self.wait_for(lambda r: tick in r.truth_msgs, f"the ground truth of tick {tick}")
        g = self.rec.truth_msgs[tick]
        goal = self.scenario.robots[0].goal
        assert goal is not None
        return math.dist((g.x, g.y), goal)

    def _tails(self) -> str:
        return "\n".join(f"--- {p.name} (alive={p.alive()}):\n{p.tail()}" for p in self.parts.values())

    def close(self) -> None:
        for part in reversed(list(self.parts.values())):
            part.stop()
        if self.session is not None:
            for entity in self._entities:
                entity.undeclare()  # type: ignore[attr-defined]
            close_bounded(self.session)


@contextmanager
def loop(tmp_path: Path, *, tick_deadline_s: float = 0.5) -> Iterator[Loop]:
    run = Loop(tmp_path, tick_deadline_s=tick_deadline_s)
    try:
        yield run
    finally:
        run.close()
    leftovers = [p.name for p in run.parts.values() if p.alive()]
    assert leftovers == [], leftovers


# ---- controller faults -----------------------------------------------------------------------


def _robot_has_moved(run: Loop, metres: float) -> Callable[[Record], bool]:
    start = (run.scenario.robots[0].start.x, run.scenario.robots[0].start.y)

    def moved(rec: Record) -> bool:
        tick = rec.last_tick()
        return tick >= 0 and math.dist((rec.truth_msgs[tick].x, rec.truth_msgs[tick].y), start) >= metres

    return moved


def _check_watchdog_stop(run: Loop, controller: Part, t_fault_wall: float) -> WatchdogEvent:
    """After the controller went silent: one watchdog event, at the first tick past the timeout
    since its last command; wheels at zero; the simulator still stepping."""
    run.wait_for(lambda r: bool(r.watchdogs), "a watchdog event")
    t_event_wall = time.monotonic()
    event = run.rec.watchdogs[0]
    with run.rec.cond:
        sent = {c.tick for c in run.rec.commands}
    # the last command the simulator applied, by its own account (a command that missed its
    # lockstep deadline on a loaded host is stale on arrival and not applied: it does not count)
    last_cmd = event.tick - round(event.idle_s * CONTROL_HZ)
    assert last_cmd in sent and max(sent) - last_cmd <= 1, (last_cmd, max(sent))
    # docs/protocol.md: no valid command for --cmd-timeout -> zero; ticks are 1/50 s, so the first
    # tick at which the silence reaches 0.25 s is 13 ticks (0.26 s) after the last command.
    assert CMD_TIMEOUT_S <= event.idle_s < CMD_TIMEOUT_S + 1.0 / CONTROL_HZ, event
    # the simulator keeps running; the wheels settle at zero and the robot stays put
    run.wait_for(
        lambda r: r.last_tick() >= event.tick + 40 and event.tick + 40 in r.odom,
        "40 more ticks after the watchdog",
    )
    assert run.parts["sim"].alive()
    settled = [run.rec.odom[k] for k in range(event.tick + 15, event.tick + 40)]
    assert max(max(abs(o.left_rad_s), abs(o.right_rad_s)) for o in settled) < 0.05, settled[:3]
    a, b = run.rec.truth_msgs[event.tick + 15], run.rec.truth_msgs[event.tick + 40]
    assert math.dist((a.x, a.y), (b.x, b.y)) < 1e-3
    odom, truth = run.rec.odom, run.rec.truth_msgs
    drift = [
        math.dist((odom[k].x, odom[k].y), (truth[k].x, truth[k].y))
        for k in (last_cmd, event.tick, event.tick + 40)
    ]
    print(
        f"\nodometry drift from ground truth at last command / watchdog / +40 ticks: "
        f"{', '.join(f'{d * 1000:.1f} mm' for d in drift)}"
    )
    still = next(
        k
        for k in range(event.tick, event.tick + 41)
        if max(abs(run.rec.odom[k].left_rad_s), abs(run.rec.odom[k].right_rad_s)) < 0.05
    )
    print(f"wheels below 0.05 rad/s {still - event.tick} ticks after the watchdog's zero command")
    print(
        f"{controller.name}: last command tick {last_cmd}, watchdog at tick {event.tick} "
        f"(idle {event.idle_s:.3f} s sim), detected {t_event_wall - t_fault_wall:.2f} s wall "
        "after the fault"
    )
    return event


def test_controller_killed_mid_run_stops_the_robot_and_a_new_one_takes_over(tmp_path: Path) -> None:
    with loop(tmp_path, tick_deadline_s=FAULT_TICK_DEADLINE_S) as run:
        run.start_all()
        first = run.parts["controller1"]
        run.wait_for(_robot_has_moved(run, 0.5), "the robot to drive 0.5 m")
        os.kill(first.pid, signal.SIGKILL)
        t_fault = time.monotonic()
        first.proc.wait(10)
        event = _check_watchdog_stop(run, first, t_fault)
        assert run.status().counters["watchdog_events"] == 1
        assert violations(sockets_of(run.parts["sim"].pid)) == []  # standalone sim: loopback only

        second = run.start_controller()
        run.wait_alive(run.keys.alive_controller)
        done = run.wait_done(after=event.tick)
        assert run.distance_to_goal(done.tick) <= 0.03
        assert second.alive() and run.parts["sim"].alive()
        print(
            f"{second.name} took over and reached the goal at tick {done.tick}, "
            f"{run.distance_to_goal(done.tick) * 1000:.1f} mm from it"
        )


def _hang_the_controller(run: Loop) -> tuple[Part, WatchdogEvent]:
    run.start_all()
    controller = run.parts["controller1"]
    run.wait_for(_robot_has_moved(run, 0.5), "the robot to drive 0.5 m")
    os.kill(controller.pid, signal.SIGSTOP)  # alive for liveliness, silent on the bus
    t_fault = time.monotonic()
    try:
        return controller, _check_watchdog_stop(run, controller, t_fault)
    except BaseException:
        os.kill(controller.pid, signal.SIGCONT)
        raise


def test_controller_hung_is_stopped_by_the_watchdog_and_a_new_one_takes_over(tmp_path: Path) -> None:
    with loop(tmp_path, tick_deadline_s=FAULT_TICK_DEADLINE_S) as run:
        hung, event = _hang_the_controller(run)
        assert hung.alive()  # liveliness alone would still call it healthy
        os.kill(hung.pid, signal.SIGKILL)
        hung.proc.wait(10)
        second = run.start_controller()
        run.wait_alive(run.keys.alive_controller)
        done = run.wait_done(after=event.tick)
        assert run.distance_to_goal(done.tick) <= 0.03
        assert len(run.rec.watchdogs) == 1 and second.alive()
        print(
            f"{second.name} took over and reached the goal at tick {done.tick}, "
            f"{run.distance_to_goal(done.tick) * 1000:.1f} mm from it"
        )


def test_a_hung_controller_that_resumes_reaches_the_goal_as_accurately(tmp_path: Path) -> None:
    with loop(tmp_path, tick_deadline_s=FAULT_TICK_DEADLINE_S) as run:
        hung, event = _hang_the_controller(run)
        os.kill(hung.pid, signal.SIGCONT)
        done = run.wait_done(after=event.tick)
        # odometry and ground truth come on two keys, in either order
        run.wait_for(
            lambda r: done.tick in r.odom and done.tick in r.truth_msgs, "odometry and truth at the goal"
        )
        o, g = run.rec.odom[done.tick], run.rec.truth_msgs[done.tick]
        error_mm, drift_mm = run.distance_to_goal(done.tick) * 1000, math.dist((o.x, o.y), (g.x, g.y)) * 1000
        print(
            f"resumed controller: done at tick {done.tick}, {error_mm:.1f} mm from the goal, "
            f"odometry {drift_mm:.1f} mm off the ground truth"
        )
        assert len(run.rec.watchdogs) == 1
        assert run.distance_to_goal(done.tick) <= 0.03


def test_malformed_commands_leave_the_last_valid_command_in_force(tmp_path: Path) -> None:
    """The test is the controller: ten valid commands, then only rejected ones (garbage, NaN, out
    of range, wrong types, ...). The wheels keep the last valid speed until the watchdog zeroes
    them. Realtime mode, where every valid command counts whatever its tick, so the count does
    not depend on lockstep deadlines."""
    with loop(tmp_path) as run:
        run.start_sim(mode="realtime")
        s = run.connect()
        run.wait_alive(run.keys.alive_sim)
        block = zenoh.CongestionControl.BLOCK
        put = s.declare_publisher(run.keys.cmd_wheels, congestion_control=block).put
        run.resume()
        # (no stale/future ticks here: in realtime mode a well-formed command counts whatever its tick)
        bad = [
            *malformed_payloads("data"),
            b'{"v":1,"tick":0,"left_rad_s":NaN,"right_rad_s":0}',
            b'{"v":1,"tick":0,"left_rad_s":5000.0,"right_rad_s":0}',
            b'{"v":1,"tick":-1,"left_rad_s":1,"right_rad_s":0}',
        ]
        valid_ticks, last = 10, 10 + 13 + 16  # ten valid, then rejected ones to 15 ticks past the watchdog
        for tick in range(last):
            run.wait_for(lambda r, tick=tick: tick in r.odom, f"odometry of tick {tick}")
            if tick < valid_ticks:
                put(encode(WheelCommand(tick, 5.0, 5.0)))
            else:
                for payload in bad:  # several rejected commands per tick, none valid
                    put(payload)
        run.wait_for(lambda r: bool(r.watchdogs), "the watchdog")
        event = run.rec.watchdogs[0]
        assert CMD_TIMEOUT_S <= event.idle_s < CMD_TIMEOUT_S + 1.0 / CONTROL_HZ
        held = [run.rec.odom[k] for k in range(valid_ticks + 2, event.tick + 1)]  # the last valid 5 rad/s
        assert all(abs(o.left_rad_s - 5.0) < 0.2 and abs(o.right_rad_s - 5.0) < 0.2 for o in held), held[:3]
        run.wait_for(lambda r: event.tick + 15 in r.odom, "odometry after the watchdog")
        after = run.rec.odom[event.tick + 15]
        assert max(abs(after.left_rad_s), abs(after.right_rad_s)) < 0.05
        counters = run.status().counters
        assert counters["commands"] == valid_ticks
        assert _counted(counters, run.keys.cmd_wheels) >= (event.tick - valid_ticks) * len(bad)
        print(
            f"\nlast valid command tick {valid_ticks - 1}; wheels held at 5 rad/s to tick {event.tick} "
            f"while {_counted(counters, run.keys.cmd_wheels)} rejected commands arrived; watchdog at "
            f"{event.idle_s:.2f} s"
        )


# ---- planner and simulator faults --------------------------------------------------------------


def _kill_planner_mid_run(run: Loop) -> int:
    """Kill the planner while the robot drives; the controller keeps its path: no watchdog."""
    run.start_all()
    run.wait_for(_robot_has_moved(run, 0.5), "the robot to drive 0.5 m")
    planner = run.parts["planner"]
    os.kill(planner.pid, signal.SIGKILL)
    planner.proc.wait(10)
    killed_at = run.rec.last_tick()
    run.wait_for(lambda r: r.last_tick() >= killed_at + 25, "25 ticks without a planner")
    assert run.rec.watchdogs == []
    with run.rec.cond:
        recent = [st.mode for st in run.rec.statuses if st.tick > killed_at]
    assert recent and all(mode in ("line", "arc", "align", "done") for mode in recent), recent
    run.start_planner()
    run.wait_alive(run.keys.alive_planner)
    return killed_at


def test_planner_killed_the_controller_holds_its_path_and_a_new_planner_answers(tmp_path: Path) -> None:
    with loop(tmp_path) as run:
        killed_at = _kill_planner_mid_run(run)
        again = run.send_goal(seq=2)  # the same goal, to the new planner
        assert again.status == "ok" and again.goal_seq == 2
        done = run.wait_done(after=killed_at)
        assert run.distance_to_goal(done.tick) <= 0.03
        assert run.rec.watchdogs == []
        print(
            f"\nplanner killed at tick {killed_at}; the controller kept driving; goal reached at tick "
            f"{done.tick}, {run.distance_to_goal(done.tick) * 1000:.1f} mm from it"
        )


def test_after_a_planner_restart_a_new_goal_is_followed(tmp_path: Path) -> None:
    new_goal = (0.6, 0.6)
    with loop(tmp_path) as run:
        _kill_planner_mid_run(run)
        assert run.session is not None
        deadline = time.monotonic() + WAIT_S
        while not any(p.goal_seq == 2 for p in run.rec.paths) and time.monotonic() < deadline:
            run.session.put(run.keys.goal, encode(GoalRequest(*new_goal, seq=2)))
            wait_until(run.rec.cond, lambda: any(p.goal_seq == 2 for p in run.rec.paths), 1.0)

        # the robot may have reached the old goal by now (lockstep runs fast): fine, it must go on.
        # The new planner may answer goal 2 more than once (its first world arriving replans it):
        # the controller follows the highest seq, so "done" on any path of goal 2 counts.
        def goal2(r: Record) -> set[int]:
            return {p.seq for p in r.paths if p.goal_seq == 2}

        run.wait_for(
            lambda r: (
                bool(r.contacts) or any(st.mode == "done" and st.path_seq in goal2(r) for st in r.statuses)
            ),
            "the new goal",
        )
        assert not run.rec.contacts
        done = next(st for st in run.rec.statuses if st.mode == "done" and st.path_seq in goal2(run.rec))
        run.distance_to_goal(done.tick)  # waits for that tick's pose
        g = run.rec.truth_msgs[done.tick]
        assert math.dist((g.x, g.y), new_goal) <= 0.03, (g.x, g.y)
        print(
            f"\nafter the planner restart the new goal was reached at tick {done.tick}, "
            f"{math.dist((g.x, g.y), new_goal) * 1000:.1f} mm from it"
        )


def test_simulator_restarted_planner_and_controller_reconnect_by_themselves(tmp_path: Path) -> None:
    with loop(tmp_path) as run:
        run.start_all()
        run.wait_for(_robot_has_moved(run, 0.5), "the robot to drive 0.5 m")
        planner, controller = run.parts["planner"], run.parts["controller1"]
        sim = run.parts["sim"]
        os.kill(sim.pid, signal.SIGKILL)
        sim.proc.wait(10)
        t_kill = time.monotonic()
        with run.rec.cond:  # the new simulator counts its ticks from 0 again
            run.rec.truth.clear()
            run.rec.truth_msgs.clear()
            run.rec.odom.clear()
            seen_statuses = len(run.rec.statuses)
        run.start_sim()  # same port, same prefix; paused at the scenario's start
        for key in (run.keys.alive_sim, run.keys.alive_planner, run.keys.alive_controller):
            run.wait_alive(key)
        t_back = time.monotonic()
        run.resume()
        # once the new simulator's odometry has passed through the hub, the goal sent after it
        # reaches the planner after it too: the plan starts where the new simulator has the robot
        # ten ticks: each one waited for the controller's answer through the hub, so the planner
        # (a subscriber of the same publisher) holds the new simulator's odometry by then too
        run.wait_for(lambda r: 10 in r.odom, "the new simulator's odometry")
        path = run.send_goal(seq=2)
        # The new simulator has the robot back at the start, 0.5 m or more from where the old one
        # left it; the controller may already be driving its old path for a few ticks (a few cm).
        start = run.scenario.robots[0].start
        assert math.dist(path.start, (start.x, start.y)) < 0.25, path.start

        def arrived(r: Record) -> bool:
            return bool(r.contacts) or any(st.mode == "done" for st in r.statuses[seen_statuses:])

        run.wait_for(arrived, "the goal after the restart")
        assert not run.rec.contacts
        done = next(st for st in run.rec.statuses[seen_statuses:] if st.mode == "done")
        assert run.distance_to_goal(done.tick) <= 0.03
        assert planner.alive() and controller.alive()  # never restarted
        assert [p.name for p in run.parts.values() if p.alive()] == ["sim", "planner", "controller1"]
        error_mm = run.distance_to_goal(done.tick) * 1000
        print(
            f"\nsimulator restarted: planner and controller back on its bus {t_back - t_kill:.2f} s wall "
            f"after the kill; goal reached at tick {done.tick}, {error_mm:.1f} mm from it"
        )


def _terminate(part: Part) -> tuple[float, int]:
    """SIGTERM ``part``; (wall seconds until it exited, exit code). The 10 s bound is a hang guard."""
    t0 = time.monotonic()
    part.proc.terminate()
    try:
        code = part.proc.wait(10)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{part.name} still running 10 s after SIGTERM\n{part.tail()}")
    return time.monotonic() - t0, code


def test_sigterm_ends_every_part_even_when_its_peer_is_hung(tmp_path: Path) -> None:
    """Planner and controller are terminated while the simulator (their hub) is stopped; then the
    simulator is terminated while its controller is stopped. Each exits cleanly, by itself."""
    with loop(tmp_path, tick_deadline_s=0.1) as run:
        run.start_all()
        run.wait_for(_robot_has_moved(run, 0.2), "the robot to drive")
        sim = run.parts["sim"]
        exits: dict[str, tuple[float, int]] = {}
        os.kill(sim.pid, signal.SIGSTOP)
        try:
            for name in ("planner", "controller1"):
                exits[name] = _terminate(run.parts[name])
        finally:
            os.kill(sim.pid, signal.SIGCONT)
        hung = run.start_controller()
        run.wait_alive(run.keys.alive_controller)
        t = run.rec.last_tick()
        run.wait_for(lambda r: r.last_tick() > t + 5, "the new controller driving")
        os.kill(hung.pid, signal.SIGSTOP)
        exits["sim"] = _terminate(sim)
        os.kill(hung.pid, signal.SIGCONT)
        print(f"\nexit after SIGTERM with a hung peer (wall s, code): {exits}")
        assert {name: code for name, (_, code) in exits.items()} == {"planner": 0, "controller1": 0, "sim": 0}


START_STOP_CYCLES = 50


@pytest.mark.soak
def test_start_stop_cycles_leave_no_process_and_no_hang(tmp_path: Path) -> None:
    """50 times: start simulator, planner and controller, stop them with SIGTERM at a different
    moment each time (all up; at once, mid start-up; after the hub has gone). Every process must
    exit by itself (10 s hang guard), none may be left."""
    worst = 0.0
    codes: dict[int, int] = {}
    for cycle in range(START_STOP_CYCLES):
        run = Loop(tmp_path, tick_deadline_s=0.1)
        try:
            sim, planner, controller = run.start_sim(), run.start_planner(), run.start_controller()
            phase = cycle % 3
            if phase != 1:
                run.connect()
                for key in (run.keys.alive_sim, run.keys.alive_planner, run.keys.alive_controller):
                    run.wait_alive(key)
            order = [sim, planner, controller] if phase == 2 else [planner, controller, sim]
            for part in order:
                took, code = _terminate(part)
                worst = max(worst, took)
                codes[code] = codes.get(code, 0) + 1
                assert code in (0, -signal.SIGTERM), f"{part.name} exited {code}\n{part.tail()}"
        finally:
            run.close()
        assert [p.name for p in run.parts.values() if p.alive()] == []
    print(
        f"\n{START_STOP_CYCLES} start/stop cycles: longest exit after SIGTERM {worst:.2f} s wall, "
        f"exit codes {codes}"
    )


# ---- hostile input and determinism -------------------------------------------------------------


def malformed_payloads(key_kind: str) -> list[bytes]:
    """A cycle of inputs every decoder must reject; commands also carry stale and future ticks."""
    garbage = [
        b"",
        b"not json",
        b"\xff\xfe\x00",
        b"{",
        b"[]",
        b"null",
        b'{"v":1',
        b"[" * 5000,
        b'{"v":2,"tick":5,"left_rad_s":0,"right_rad_s":0}',
        b'{"tick":5,"x":1}',
        b'{"v":1,"tick":NaN,"x":Infinity}',
        b'{"v":1,"tick":5,"left_rad_s":1e308,"right_rad_s":0}',
        b'{"v":1,"x":"1.0","y":2,"seq":true}',
        b'{"v":1,"unknown":1}',
        b'{"v":1,"v":1}',
    ]
    if key_kind == "cmd":  # well-formed, but not for the tick being run: rejected as stale/future
        garbage += [
            b'{"v":1,"tick":1,"left_rad_s":9.0,"right_rad_s":-9.0}',
            b'{"v":1,"tick":1099511627776,"left_rad_s":9.0,"right_rad_s":-9.0}',
            b'{"v":1,"tick":1,"v_m_s":0.3,"w_rad_s":2.0}',
            b'{"v":1,"tick":1099511627776,"v_m_s":0.3,"w_rad_s":2.0}',
        ]
    return garbage


def _clean_run(tmp_path: Path, name: str) -> tuple[str, int]:
    (tmp_path / name).mkdir()
    with loop(tmp_path / name, tick_deadline_s=5.0) as run:
        run.start_all()
        done = run.wait_done()
        assert run.distance_to_goal(done.tick) <= 0.03
        assert run.status().counters.get("missed_deadlines", 0) == 0
        return run.rec.trajectory_hash(done.tick), done.tick


def test_fresh_lockstep_runs_have_identical_trajectories(tmp_path: Path) -> None:
    # two fresh runs: any difference between fresh processes shows as two hashes (five more runs,
    # next to a loaded machine, are a soak test in test_instrument)
    runs = [_clean_run(tmp_path, f"run{i}") for i in range(2)]
    print(f"\ntrajectory hashes (ticks to goal): {runs}")
    assert len(set(runs)) == 1, runs


@dataclass
class FloodResult:
    clean_hash: str
    clean_ticks: int
    flood_hash: str
    done_tick: int
    flood_ticks: tuple[int, int]  # the simulator's ticks when the first round began and ended
    sim_counters: dict[str, int]
    planner_counters: dict[str, int]
    keys: Keys
    rss_mb: list[tuple[str, dict[str, float]]]  # (checkpoint, MB by process)

    def growth_mb(self, since: str, until: str) -> dict[str, float]:
        marks = dict(self.rss_mb)
        return {name: marks[until][name] - marks[since][name] for name in marks[since]}


FLOOD_ROUNDS = 3  # the first round is checked for effects; all three for memory growth
REASONS = {
    "too_large",
    "not_json",
    "bad_version",
    "missing_field",
    "unknown_field",
    "bad_type",
    "not_finite",
    "out_of_range",
    "bad_value",
    "stale_tick",
    "future_tick",
}


def _counted(counters: dict[str, int], key: str) -> int:
    """Rejections counted for ``key``: tags ``rejected:<key>:<reason>`` (or ``<key>:<reason>``)."""
    return sum(
        n
        for tag, n in counters.items()
        if tag.removeprefix("rejected:").rsplit(":", 1)[0] == key and tag.rsplit(":", 1)[1] in REASONS
    )


@pytest.fixture(scope="module")
def flood(tmp_path_factory: pytest.TempPathFactory) -> FloodResult:
    """A clean lockstep run, then the same run with FLOOD_ROUNDS x 10,000 malformed messages on
    every subscribed key of the simulator, planner and controller, sent while it drives."""
    tmp = tmp_path_factory.mktemp("flood")
    clean_hash, clean_ticks = _clean_run(tmp, "clean")
    (tmp / "flood").mkdir()
    with loop(tmp / "flood", tick_deadline_s=5.0) as run:
        run.start_all()
        k = run.keys
        targets = {k.cmd_wheels: "cmd", k.cmd_twist: "cmd", k.odom: "data", k.path: "data", k.goal: "data"}
        run.wait_for(lambda r: r.last_tick() >= 5, "tick 5")  # tick 1 is stale from here on

        def rss() -> dict[str, float]:
            return {name: p.rss_kb() / 1024 for name, p in run.parts.items()}

        marks = [("before", rss())]
        assert run.session is not None
        block, reliable = zenoh.CongestionControl.BLOCK, zenoh.Reliability.RELIABLE
        publishers = {
            key: run.session.declare_publisher(key, congestion_control=block, reliability=reliable)
            for key in targets
        }
        first_tick = run.rec.last_tick()
        ticks = (first_tick, first_tick)
        for round_ in range(FLOOD_ROUNDS):
            for i in range(FLOOD_PER_KEY):
                for key, kind in targets.items():
                    cycle = malformed_payloads(kind)
                    publishers[key].put(cycle[i % len(cycle)])
            if round_ == 0:
                ticks = (first_tick, run.rec.last_tick())
            marks.append((f"round{round_ + 1}", rss()))
        for pub in publishers.values():
            pub.undeclare()
        done = run.wait_done()
        marks.append(("done", rss()))
        assert run.distance_to_goal(done.tick) <= 0.03
        total = FLOOD_ROUNDS * FLOOD_PER_KEY
        # Each subscription hands samples to Python on its own thread, so a status query can
        # overtake the last flooded commands: ask again, once per simulated tick, until they are in.
        deadline = time.monotonic() + 30.0
        while True:
            sim_counters = run.status().counters
            if all(_counted(sim_counters, key) >= total for key in (k.cmd_wheels, k.cmd_twist)):
                break
            if time.monotonic() > deadline:
                break
            tick = run.rec.last_tick()
            wait_until(run.rec.cond, lambda tick=tick: run.rec.last_tick() > tick, 5.0)

        def planner_counted(status: PlannerStatus) -> bool:
            return all(_counted(status.counters, key) >= total for key in (k.goal, k.odom))

        run.send_goal(seq=2)  # a replan makes the planner publish its status (and counters) again
        wait_until(run.rec.cond, lambda: any(planner_counted(p) for p in run.rec.planner), 30.0)
        planner_counters = run.rec.planner[-1].counters
        result = FloodResult(
            clean_hash,
            clean_ticks,
            run.rec.trajectory_hash(done.tick),
            done.tick,
            ticks,
            sim_counters,
            planner_counters,
            k,
            marks,
        )
    print(
        f"\nflood: {FLOOD_ROUNDS} x {len(targets) * FLOOD_PER_KEY} messages on {len(targets)} keys; "
        f"round 1 during ticks {ticks[0]}..{ticks[1]} of {result.done_tick}; "
        f"RSS MB {[(m, {n: round(v, 1) for n, v in r.items()}) for m, r in marks]}"
    )
    return result


@pytest.mark.soak
def test_a_flood_of_malformed_messages_leaves_the_trajectory_unchanged(flood: FloodResult) -> None:
    # The first round began mid-drive and the simulator ticked while it came in. On a fast loop
    # the drive can end before the round does: then the whole rest of the drive ran under it.
    began, ended = flood.flood_ticks
    assert began < flood.done_tick and began < ended, (flood.flood_ticks, flood.done_tick)
    assert flood.done_tick == flood.clean_ticks
    assert flood.flood_hash == flood.clean_hash
    assert flood.sim_counters.get("missed_deadlines", 0) == 0


@pytest.mark.soak
def test_every_flooded_message_is_rejected_and_counted(flood: FloodResult) -> None:
    k = flood.keys
    total = FLOOD_ROUNDS * FLOOD_PER_KEY
    for key in (k.cmd_wheels, k.cmd_twist):  # the simulator's subscriptions
        assert _counted(flood.sim_counters, key) == total, flood.sim_counters
    for key in (k.goal, k.odom):  # the planner's
        assert _counted(flood.planner_counters, key) == total, flood.planner_counters
    # the controller (odom, path) counts too, but publishes no counters: see docs/reliability.md
    reasons: dict[str, int] = {}
    for tag, n in [*flood.sim_counters.items(), *flood.planner_counters.items()]:
        if ":" in tag and tag.rsplit(":", 1)[1] in REASONS:
            reason = tag.rsplit(":", 1)[1]
            reasons[reason] = reasons.get(reason, 0) + n
    print(f"\nrejected by reason (simulator + planner): {dict(sorted(reasons.items()))}")


@pytest.mark.soak
def test_a_flood_leaks_no_memory(flood: FloodResult) -> None:
    """Rounds 2 and 3 (20,000 more messages per key) add less than 10 MB to any process."""
    growth = flood.growth_mb("round1", "done")
    assert all(g < 10.0 for g in growth.values()), growth


@pytest.mark.soak
@pytest.mark.xfail(
    strict=True,
    reason=(
        "the first 10,000 per key raise RSS once by ~40-50 MB (simulator) and ~20-40 MB (planner, "
        "controller): a high-water mark, not a leak (later rounds: < 5 MB). It comes with the 5 KB "
        "payloads: a bare zenoh-python subscriber grows ~45 MB on 50,000 x 5 KB and 2.5 MB on 50,000 "
        "small ones, decoded or not (docs/reliability.md)"
    ),
)
def test_the_first_flood_grows_memory_by_less_than_10_mb(flood: FloodResult) -> None:
    growth = flood.growth_mb("before", "round1")
    assert all(g < 10.0 for g in growth.values()), growth
