"""The simulator as a separate process on loopback Zenoh: lockstep, services, validation, shutdown."""

from __future__ import annotations

import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from tests.conftest import REPO, free_port
from turnpath_hil.bus import BusConfig, Keys, decode, encode, open_session
from turnpath_hil.bus.codec import flat_encoder
from turnpath_hil.bus.messages import (
    ContactEvent,
    GroundTruth,
    LaserScan,
    LoadRequest,
    Odometry,
    PoseMsg,
    ResetRequest,
    ServiceReply,
    SimStatus,
    StepRequest,
    TeleportRequest,
    WatchdogEvent,
    WheelCommand,
    WorldMessage,
)
from turnpath_hil.nodes.common import ServiceError, call_service, wait_for_liveliness
from turnpath_hil.sim.loop import encode_scan

pytestmark = pytest.mark.slow

SCENARIO = """\
name: box
bounds: [0, 0, 4, 3]
safety_radius: 0.2
robot:
  start: [1.0, 1.5, 0.0]
goal: [3.5, 1.5]
obstacles:
  - polygon: [[2, 0.2], [2.5, 0.2], [2.5, 0.7], [2, 0.7]]
  - circle: [3, 2.5, 0.2]
"""


@dataclass
class Sim:
    proc: subprocess.Popen[bytes]
    session: zenoh.Session
    keys: Keys
    log: Path

    def call(self, name: str, payload: bytes | None = None, timeout_s: float = 5.0) -> bytes:
        key = self.keys.teleport if name == "teleport" else self.keys.sim_service(name)
        reply = call_service(self.session, key, payload, timeout_s=timeout_s)
        assert reply is not None, f"no reply from {key}"
        return reply

    def status(self) -> SimStatus:
        return decode(SimStatus, self.call("status"))


@contextmanager
def running_sim(tmp_path: Path, *extra: str, scenario: str = SCENARIO) -> Iterator[Sim]:
    """Start ``python -m turnpath_hil.nodes.sim_node`` on a free loopback port; always reap it."""
    path = tmp_path / "box.yaml"
    path.write_text(scenario)
    port = free_port()
    keys = Keys(f"t{port}", "r1")
    endpoint = f"tcp/127.0.0.1:{port}"
    log = tmp_path / f"sim-{port}.log"
    argv = [sys.executable, "-m", "turnpath_hil.nodes.sim_node", str(path), "--listen", endpoint,
            "--prefix", keys.prefix, "--robot", keys.robot, *extra]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with log.open("wb") as out:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out, env=env, cwd=REPO)
    try:
        with open_session(BusConfig(connect=(endpoint,))) as session:
            assert wait_for_liveliness(session, keys.alive_sim, 30.0), log.read_text()
            yield Sim(proc, session, keys, log)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@dataclass
class Driver:
    """A minimal controller: answers every odometry sample with a command for the same tick."""

    session: zenoh.Session
    keys: Keys
    left: float = 0.0
    right: float = 0.0
    enabled: threading.Event = field(default_factory=threading.Event)
    odometry: list[Odometry] = field(default_factory=list)
    _inbox: queue.SimpleQueue[bytes] = field(default_factory=queue.SimpleQueue)
    _stop: threading.Event = field(default_factory=threading.Event)

    def __enter__(self) -> Driver:
        self._sub = self.session.declare_subscriber(
            self.keys.odom, lambda s: self._inbox.put(s.payload.to_bytes())
        )
        self._pub = self.session.declare_publisher(self.keys.cmd_wheels, express=True)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sub.undeclare()
        self._pub.undeclare()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                raw = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            odo = decode(Odometry, raw)
            self.odometry.append(odo)
            if self.enabled.is_set():
                self._pub.put(encode(WheelCommand(odo.tick, self.left, self.right)))

    def wait_tick(self, tick: int, timeout_s: float = 20.0) -> Odometry:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.odometry and self.odometry[-1].tick >= tick:
                return self.odometry[-1]
            time.sleep(0.005)  # polling our own list, not synchronising with the simulator
        raise AssertionError(f"no odometry for tick {tick}; last {self.odometry[-1:]}")


class Collector:
    """Latest samples of one key, decoded, for assertions (callback only enqueues)."""

    def __init__(self, session: zenoh.Session, key: str, cls: type) -> None:
        self.cls = cls
        self.inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.sub = session.declare_subscriber(key, lambda s: self.inbox.put(s.payload.to_bytes()))

    def get(self, timeout_s: float = 10.0) -> object:
        return decode(self.cls, self.inbox.get(timeout=timeout_s))

    def close(self) -> None:
        self.sub.undeclare()


def test_flat_encoder_is_byte_identical_to_the_codec() -> None:
    odo = Odometry(7, 0.14, 1.0 / 3.0, -2.5e-17, math.pi, 0.2, -1e-3, 6.0, 5.999999)
    assert flat_encoder(Odometry)(odo) == encode(odo)
    truth = GroundTruth(1, 0.02, 1.0, 2.0, 3.0, 0.0, -0.0, 123456.789)
    assert flat_encoder(GroundTruth)(truth) == encode(truth)
    with pytest.raises(ValueError, match="JSON compliant"):
        flat_encoder(Odometry)(Odometry(7, 0.14, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    scan = LaserScan(10, 0.2, -math.pi, 2 * math.pi / 360, 3.5, tuple(0.12 + i / 97 for i in range(360)))
    assert encode_scan(scan) == encode(scan)


def test_lockstep_services_validation_and_sigterm(tmp_path: Path) -> None:
    with (
        running_sim(tmp_path, "--start-paused", "--tick-deadline", "2") as sim,
        Driver(sim.session, sim.keys) as drv,
    ):
        status = sim.status()
        assert (status.mode, status.paused, status.tick, status.scenario) == ("lockstep", True, 0, "box")

        world = decode(WorldMessage, sim.call("world"))
        assert world.bounds == (0.0, 0.0, 4.0, 3.0) and len(world.obstacles) == 2
        assert (world.start.x, world.start.y, world.safety_radius, world.goal) == (1.0, 1.5, 0.2, (3.5, 1.5))

        # step N while paused: the driver answers each tick, the reply comes after N ticks.
        drv.left = drv.right = 6.0
        drv.enabled.set()
        reply = decode(ServiceReply, sim.call("step", encode(StepRequest(n=5))))
        assert reply.ok and reply.tick == 5 and reply.t == pytest.approx(0.1)
        assert sim.status().counters.get("missed_deadlines", 0) == 0
        assert decode(ServiceReply, sim.call("resume")).ok

        # Running: odometry advances with the commanded wheels (eq. 8: v = r (φ̇_L + φ̇_R) / 2).
        truth_sub = Collector(sim.session, sim.keys.ground_truth, GroundTruth)
        scan_sub = Collector(sim.session, sim.keys.scan, LaserScan)
        drv.wait_tick(55)
        odo = next(o for o in drv.odometry if o.tick == 55)
        assert 0.15 < odo.x - 1.0 < 0.25 and abs(odo.y - 1.5) < 0.01
        assert odo.left_rad_s == pytest.approx(6.0, abs=0.05)
        truth = truth_sub.get()
        assert isinstance(truth, GroundTruth) and truth.tick > 5 and truth.x > 1.0 and truth.vx > 0.15
        scan = scan_sub.get()
        assert isinstance(scan, LaserScan) and len(scan.ranges) == 360 and scan.tick % 10 == 0

        # step is refused while running.
        assert decode(ServiceReply, sim.call("step", encode(StepRequest(n=1)))).error.startswith("not_paused")

        # Malformed commands are rejected, counted by reason, and the loop keeps stepping.
        bad = [
            b"not json",
            b'{"v":1,"tick":1,"left_rad_s":NaN,"right_rad_s":0}',
            b'{"v":1,"tick":1,"left_rad_s":1,"right_rad_s":0,"extra":1}',
            b'{"v":1,"tick":"1","left_rad_s":1,"right_rad_s":0}',
            b'{"v":1,"tick":1,"left_rad_s":1e308,"right_rad_s":0}',
            b"{" + b" " * 70_000 + b"}",
        ]
        block = zenoh.CongestionControl.BLOCK  # a plain put may be dropped under load
        for payload in bad:
            sim.session.put(sim.keys.cmd_wheels, payload, congestion_control=block)
        sim.session.put(sim.keys.cmd_twist, b"[]", congestion_control=block)
        before = drv.odometry[-1].tick
        drv.wait_tick(before + 20)
        counters = sim.status().counters
        wheels = sim.keys.cmd_wheels
        for reason in ("not_json", "not_finite", "unknown_field", "bad_type", "out_of_range", "too_large"):
            assert counters.get(f"rejected:{wheels}:{reason}") == 1, (reason, counters)
        assert counters[f"rejected:{sim.keys.cmd_twist}:bad_type"] == 1
        assert proc_alive(sim)

        # teleport next to the east wall and drive into it: contact events name the wall.
        contacts = Collector(sim.session, sim.keys.contacts, ContactEvent)
        bad_pose = b'{"v":1,"pose":{"x":NaN,"y":0,"yaw":0}}'
        with pytest.raises(
            ServiceError,
            match=re.escape("srv/teleport: rejected:not_finite: JSON constant NaN is not allowed"),
        ):
            sim.call("teleport", bad_pose)
        assert sim.status().counters[f"rejected:{sim.keys.teleport}:not_finite"] == 1
        reply = decode(ServiceReply, sim.call("teleport", encode(TeleportRequest(PoseMsg(3.7, 1.5, 0.0)))))
        assert reply.ok
        event = contacts.get()
        assert (
            isinstance(event, ContactEvent)
            and event.other == "wall"
            and event.x == pytest.approx(4.0, abs=0.02)
        )
        assert sim.status().counters["contact_begins"] >= 1

        # reset: back to the start, tick 0, odometry restarted there.
        drv.left = drv.right = 0.0
        seen = len(drv.odometry)
        reply = decode(ServiceReply, sim.call("reset", encode(ResetRequest())))
        assert reply.ok and reply.tick == 0
        deadline = time.monotonic() + 10
        while not any(o.tick == 0 for o in drv.odometry[seen:]):
            assert time.monotonic() < deadline, drv.odometry[-1]
            time.sleep(0.005)  # polling our own list
        first = next(o for o in drv.odometry[seen:] if o.tick == 0)
        assert (first.t, first.x, first.y, first.yaw, first.v_m_s) == (0.0, 1.0, 1.5, 0.0, 0.0)
        assert decode(ServiceReply, sim.call("pause")).ok
        assert sim.status().paused

        # load: refused for a bad file (the scenario message) or suffix; a good one replaces the world.
        missing = decode(ServiceReply, sim.call("load", encode(LoadRequest(str(tmp_path / "none.yaml")))))
        assert (missing.ok, missing.error) == (False, f"scenario: {tmp_path / 'none.yaml'}: no such file")
        wrong = decode(ServiceReply, sim.call("load", encode(LoadRequest("/etc/passwd"))))
        assert not wrong.ok and wrong.error.startswith("bad_value: scenario files end in .yaml")
        other = tmp_path / "other.yaml"
        other.write_text(
            SCENARIO.replace("name: box", "name: other").replace("[1.0, 1.5, 0.0]", "[0.5, 0.5, 0.0]")
        )
        assert decode(ServiceReply, sim.call("load", encode(LoadRequest(str(other))))).ok
        assert decode(WorldMessage, sim.call("world")).start == PoseMsg(0.5, 0.5, 0.0)
        status = sim.status()
        assert (status.scenario, status.tick, status.paused) == ("other", 0, True)
        for c in (truth_sub, scan_sub, contacts):
            c.close()

        # SIGTERM: a clean exit (docs/simulator.md: within 2 s; the bound here is a generous hang guard
        # for a loaded host, not a timing claim: a loop deaf to the signal never exits).
        sim.proc.send_signal(signal.SIGTERM)
        assert sim.proc.wait(timeout=10.0) == 0
        assert "Traceback" not in sim.log.read_text()


def proc_alive(sim: Sim) -> bool:
    return sim.proc.poll() is None


def test_watchdog_stops_the_wheels_when_commands_stop(tmp_path: Path) -> None:
    args = ("--mode", "realtime", "--rtf", "4", "--cmd-timeout", "0.25", "--lidar-rate", "0")
    with running_sim(tmp_path, *args) as sim, Driver(sim.session, sim.keys) as drv:
        watchdog = Collector(sim.session, sim.keys.watchdog, WatchdogEvent)
        truth = Collector(sim.session, sim.keys.ground_truth, GroundTruth)
        drv.left = drv.right = 5.0
        drv.enabled.set()
        first = drv.wait_tick(0)  # realtime: the simulator is already ticking
        assert drv.wait_tick(first.tick + 25).v_m_s > 0.1
        drv.enabled.clear()  # the controller goes silent
        event = watchdog.get()
        assert isinstance(event, WatchdogEvent) and 0.25 <= event.idle_s < 0.3
        # From the event on, the robot comes to rest.
        while True:
            sample = truth.get()
            assert isinstance(sample, GroundTruth)
            if sample.tick >= event.tick + 25:
                break
        assert math.hypot(sample.vx, sample.vy) < 0.01
        assert sim.status().counters["watchdog_events"] == 1
        watchdog.close()
        truth.close()


def _lockstep_run(tmp_path: Path) -> list[Odometry]:
    args = ("--start-paused", "--tick-deadline", "5", "--encoder-noise", "0.001", "--seed", "3")
    with running_sim(tmp_path, *args) as sim, Driver(sim.session, sim.keys) as drv:
        drv.enabled.set()
        drv.left, drv.right = 3.0, 6.0
        assert decode(ServiceReply, sim.call("step", encode(StepRequest(n=40)), timeout_s=20)).ok
        drv.left, drv.right = 6.0, -2.0
        assert decode(ServiceReply, sim.call("step", encode(StepRequest(n=40)), timeout_s=20)).ok
        assert sim.status().counters.get("missed_deadlines", 0) == 0
        return [o for o in drv.odometry if o.tick <= 80]


def test_lockstep_runs_in_fresh_processes_are_identical(tmp_path: Path) -> None:
    first = _lockstep_run(tmp_path)
    second = _lockstep_run(tmp_path)
    assert [o.tick for o in first] == list(range(80))
    strip = [(o.tick, o.x, o.y, o.yaw, o.v_m_s, o.w_rad_s) for o in first]
    assert strip == [(o.tick, o.x, o.y, o.yaw, o.v_m_s, o.w_rad_s) for o in second]


def test_bad_scenario_exits_2_with_the_message(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(SCENARIO.replace("safety_radius: 0.2", "safety_radius: -1"))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "turnpath_hil.nodes.sim_node",
            str(bad),
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
        ],
        capture_output=True,
        text=True,
        timeout=30,
        env=env,
        cwd=REPO,
    )
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert (
        out.stderr.splitlines()[-1] == "turnpath-hil sim: bad.yaml: safety_radius: must be positive, got -1"
    )


def test_gui_without_a_display_exits_1_with_a_message(tmp_path: Path) -> None:
    scenario = tmp_path / "box.yaml"
    scenario.write_text(SCENARIO)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(REPO)
    argv = [sys.executable, "-m", "turnpath_hil.nodes.sim_node", str(scenario), "--gui",
            "--listen", f"tcp/127.0.0.1:{free_port()}"]  # fmt: skip
    out = subprocess.run(argv, capture_output=True, text=True, timeout=30, env=env, cwd=REPO)
    assert out.returncode == 1
    assert out.stderr.splitlines()[-1] == (
        "turnpath-hil sim: --gui needs a display, but DISPLAY is not set (run headless without --gui)"
    )
