"""The simulator process (``turnpath-hil sim SCENARIO``): the :class:`~turnpath_hil.sim.engine.SimEngine`
on the Zenoh bus, so that a controller cannot tell it from a robot.

Thin shell: Zenoh callbacks only enqueue raw payloads and queries on one inbox; the main loop
owns PyBullet, decodes every payload strictly (rejections are counted per key and reason, logged
once, never fatal), answers services and does all publishing. One control tick of the loop::

    publish every robot's odometry, then ground truth, clock, contacts, lidar (at its rate)  [tick k]
    lockstep: wait for every robot's command carrying tick k (one deadline in wall seconds; a robot
              whose command misses it holds or zeroes its last command);
              realtime: take commands as they come until the wall time
    watchdog (per robot): no valid command for --cmd-timeout of sim time -> wheels zero + watchdog event
    step physics one control tick -> k + 1

Every robot of the scenario is served under its own namespace (``Keys(prefix, robot.name)``); a
one-robot scenario under the ``--robot`` namespace, as before.

See ``docs/simulator.md`` for the time model and ``docs/protocol.md`` for keys and messages.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zenoh

from turnpath_hil.argtypes import non_negative_float, non_negative_int, positive_float, positive_int
from turnpath_hil.bus import (
    SCHEMA_VERSION,
    Keys,
    RejectCounter,
    add_bus_arguments,
    bus_config_from_args,
    decode,
    encode,
    open_session,
)
from turnpath_hil.bus.codec import flat_encoder
from turnpath_hil.bus.convert import world_message
from turnpath_hil.bus.keys import DEFAULT_ROBOT
from turnpath_hil.bus.messages import (
    Clock,
    ContactEvent,
    GroundTruth,
    LaserScan,
    LoadRequest,
    Odometry,
    ResetRequest,
    RobotDescription,
    ServiceReply,
    SimStatus,
    StepRequest,
    TeleportRequest,
    TwistCommand,
    WatchdogEvent,
    WheelCommand,
)
from turnpath_hil.bus.session import listening_endpoints
from turnpath_hil.errors import Interrupted, MessageError, NodeError, ScenarioError
from turnpath_hil.kinematics import PlanarPose, twist_to_wheels
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.sim.engine import DEFAULT_SOLVER_ITERATIONS, Contact, OtherRobot, SimEngine
from turnpath_hil.sim.lidar import LidarConfig
from turnpath_hil.sim.robot import DEFAULT_MAX_WHEEL_ACCEL_RAD_S2, EncoderModel

__all__ = [
    "COUNTERS",
    "SERVICES",
    "SimNode",
    "SimNodeConfig",
    "add_parser",
    "encode_scan",
    "flat_encoder",
    "main",
    "run_sim",
]

log = logging.getLogger(__name__)

#: Services under ``<prefix>/sim/srv/<name>``; teleport and robot live under the robot's namespace.
SERVICES = ("reset", "pause", "resume", "step", "load", "status", "world", "teleport", "robot")
ROBOT_SERVICES = ("teleport", "robot")
#: Always present in the status counters (0 until they happen); services add ``srv:<name>``.
COUNTERS = (
    "ticks",
    "commands",
    "missed_deadlines",
    "watchdog_events",
    "contacts",
    "contact_begins",
    "realtime_overruns",
)
#: With several robots each of these is also counted per robot as ``<name>:<robot>``.
PER_ROBOT_COUNTERS = ("commands", "missed_deadlines", "watchdog_events", "contacts", "contact_begins")
_POLL_S = 0.5
#: Most payloads and queries waiting for the main loop; beyond it they are dropped and counted.
INBOX_LIMIT = 32768  # longest block of the main loop when nothing arrives (stop also wakes it at once)


@dataclass(frozen=True)
class SimNodeConfig:
    """Everything the loop needs besides the scenario and the bus, validated at the edge (CLI)."""

    mode: Literal["lockstep", "realtime"] = "lockstep"
    physics_hz: int = 240
    control_hz: int = 50
    tick_deadline_s: float = 0.5  # [wall s] lockstep wait for the command of a tick
    on_miss: Literal["hold", "zero"] = "hold"
    cmd_timeout_s: float = 0.25  # [sim s] watchdog
    rtf: float = 1.0  # realtime: sim seconds per wall second
    lidar: LidarConfig | None = field(default_factory=LidarConfig)  # None: no lidar
    encoder: EncoderModel = field(default_factory=EncoderModel)
    seed: int = 0
    solver_iterations: int = DEFAULT_SOLVER_ITERATIONS
    max_wheel_accel_rad_s2: float = DEFAULT_MAX_WHEEL_ACCEL_RAD_S2
    start_paused: bool = False
    max_ticks: int | None = None
    duration_s: float | None = None  # [sim s]
    gui: bool = False


def encode_scan(scan: LaserScan) -> bytes:
    """``encode(scan)``, byte for byte, without the generic codec's walk over 360 floats (10x faster)."""
    body = {
        "v": SCHEMA_VERSION,
        "tick": scan.tick,
        "t": scan.t,
        "angle_min": scan.angle_min,
        "angle_increment": scan.angle_increment,
        "range_max": scan.range_max,
        "ranges": list(scan.ranges),
    }
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


_encode_odometry = flat_encoder(Odometry)
_encode_ground_truth = flat_encoder(GroundTruth)
_encode_clock = flat_encoder(Clock)


class _Wake:
    """Marker put on the inbox to wake the loop (stop signal)."""


def _not_declared(payload: bytes) -> None:
    raise RuntimeError("publisher used before it was declared")


@dataclass
class _RobotIO:
    """One robot's side of the bus: its keys, publishers, watchdog state and counter names."""

    index: int  # in the engine and in Scenario.robots
    keys: Keys
    suffix: str  # "" for a one-robot node, ":<name>" with several robots (counter names)
    pub_odom: Callable[[bytes], None] = _not_declared
    pub_truth: Callable[[bytes], None] = _not_declared
    pub_contacts: Callable[[bytes], None] = _not_declared
    pub_scan: Callable[[bytes], None] = _not_declared
    pub_watchdog: Callable[[bytes], None] = _not_declared
    armed: bool = False  # the watchdog runs once a first valid command arrived
    last_cmd_tick: int = 0


class SimNode:
    """The simulator loop on one Zenoh session. Use as a context manager; call :meth:`run`.

    A one-robot scenario is served under ``keys.robot``; with several robots each is served under
    its scenario name (``keys.for_robot(name)``) and ``keys.robot`` is not used.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, scenario: Scenario, config: SimNodeConfig) -> None:
        self.session = session
        self.keys = keys
        self.config = config
        self.scenario = scenario
        self.stop_event = threading.Event()
        self.rejects = RejectCounter("sim")
        self.counters: Counter[str] = Counter(dict.fromkeys(COUNTERS, 0))
        self.paused = config.start_paused
        self._inbox: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self.inbox_overflow = 0  # payloads dropped because the inbox was full (written by callbacks)
        self._pending_step: tuple[int, Any] | None = None  # (ticks left, query to answer)
        self._restart_tick = False  # a service moved the robot or time: publish again, do not step
        self._wall_origin: tuple[float, int] | None = None  # realtime pacing: (wall, tick)
        specs = scenario.robots
        if len(specs) > 1:
            self.robots = [_RobotIO(i, keys.for_robot(r.name), f":{r.name}") for i, r in enumerate(specs)]
            for robot in self.robots:
                for name in PER_ROBOT_COUNTERS:
                    self.counters[name + robot.suffix] = 0
        else:
            self.robots = [_RobotIO(0, keys, "")]
        self._names = [robot.keys.robot for robot in self.robots]
        self.engine = SimEngine(
            scenario.world,
            [r.start for r in specs] if len(specs) > 1 else scenario.start,
            [r.model for r in specs] if len(specs) > 1 else scenario.robot,
            physics_hz=config.physics_hz,
            control_hz=config.control_hz,
            encoder=config.encoder,
            lidar=config.lidar or LidarConfig(),
            rng=np.random.default_rng(config.seed),
            solver_iterations=config.solver_iterations,
            max_wheel_accel_rad_s2=config.max_wheel_accel_rad_s2,
            gui=config.gui,
        )
        self._scan_every = 0
        if config.lidar is not None:
            self._scan_every = max(1, round(config.control_hz / config.lidar.rate_hz))
        self._world_payload = encode(world_message(scenario))
        self._robot_payloads: dict[int, bytes] = {}
        self._declared: list[Any] = []
        try:
            self._declare()
        except BaseException:
            self.close()
            raise

    # -- wiring -----------------------------------------------------------------------------
    def _declare(self) -> None:
        s, k = self.session, self.keys
        inbox = self._inbox

        def put(item: tuple[Any, ...]) -> None:
            # Bounded, so a flood faster than the loop cannot grow memory without limit.
            if inbox.qsize() >= INBOX_LIMIT:
                self.inbox_overflow += 1
                return
            inbox.put(item)

        def publisher(key: str, *, droppable: bool = False, express: bool = True) -> Callable[[bytes], None]:
            pub = s.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.DROP
                if droppable
                else zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                express=express,  # no batching delay: the lockstep round trip waits on the tick's messages
            )
            self._declared.append(pub)
            return pub.put

        # QoS as in docs/protocol.md: clock and scan may be dropped under congestion.
        self._pub_clock = publisher(k.clock, droppable=True)
        for robot in self.robots:
            rk, i = robot.keys, robot.index
            robot.pub_odom = publisher(rk.odom)
            robot.pub_truth = publisher(rk.ground_truth)
            robot.pub_contacts = publisher(rk.contacts)
            robot.pub_scan = publisher(rk.scan, droppable=True, express=False)
            robot.pub_watchdog = publisher(rk.watchdog)

            def on_wheels(sample: zenoh.Sample, i: int = i) -> None:
                put(("wheels", sample.payload.to_bytes(), i))

            def on_twist(sample: zenoh.Sample, i: int = i) -> None:
                put(("twist", sample.payload.to_bytes(), i))

            def on_teleport(query: zenoh.Query, i: int = i) -> None:
                put(("srv", "teleport", query, i))

            def on_robot(query: zenoh.Query, i: int = i) -> None:
                put(("srv", "robot", query, i))

            self._declared.append(s.declare_subscriber(rk.cmd_wheels, on_wheels))
            self._declared.append(s.declare_subscriber(rk.cmd_twist, on_twist))
            self._declared.append(s.declare_queryable(rk.teleport, on_teleport))
            self._declared.append(s.declare_queryable(rk.robot_service, on_robot))
        for name in SERVICES:
            if name in ROBOT_SERVICES:
                continue  # per robot, above

            def on_query(query: zenoh.Query, name: str = name) -> None:
                put(("srv", name, query, 0))

            self._declared.append(s.declare_queryable(k.sim_service(name), on_query))
        # Last: whoever sees the token can use every key at once.
        self._token = s.liveliness().declare_token(k.alive_sim)
        self._declared.append(self._token)

    def wake(self) -> None:
        """Make a blocked loop look at its stop event now (safe from a signal handler)."""
        self._inbox.put((_Wake,))

    def close(self) -> None:
        """Undeclare everything and disconnect PyBullet (the session is the caller's)."""
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception as exc:  # already gone with a closing session
                log.debug("undeclare: %s", exc)
        self._declared.clear()
        if self._pending_step is not None:
            self._reply(self._pending_step[1], ok=False, error="simulator stopped")
            self._pending_step = None
        self.engine.close()

    def __enter__(self) -> SimNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop ---------------------------------------------------------------------------
    def run(self) -> int:
        """Run until stopped, ``max_ticks`` or ``duration``; returns the exit code (0)."""
        cfg = self.config
        max_ticks = cfg.max_ticks
        if cfg.duration_s is not None:
            by_time = math.ceil(cfg.duration_s * cfg.control_hz - 1e-9)
            max_ticks = by_time if max_ticks is None else min(max_ticks, by_time)
        ticks_run = 0
        lockstep = cfg.mode == "lockstep"
        while not self.stop_event.is_set():
            if max_ticks is not None and ticks_run >= max_ticks:
                break
            if self.paused and self._pending_step is None:
                self._wall_origin = None
                self._drain(timeout=_POLL_S)
                continue
            self._restart_tick = False
            self._publish_state()
            if lockstep:
                self._await_command(time.monotonic() + cfg.tick_deadline_s)
            else:
                self._await_wall_time()
            if self._restart_tick or self.stop_event.is_set():
                continue
            if self.paused and self._pending_step is None:
                continue  # paused while waiting: this tick has not run
            self._watchdog()
            for contact in self.engine.step_tick():
                self._count("contact_begins", self.robots[contact.robot])
                log.info(
                    "%s: contact with %s at (%.3f, %.3f)",
                    self._names[contact.robot],
                    self._other(contact),
                    contact.x,
                    contact.y,
                )
            self.counters["ticks"] += 1
            ticks_run += 1
            if self._pending_step is not None:
                left, query = self._pending_step
                if left <= 1:
                    self._pending_step = None
                    self._reply(query, ok=True)
                else:
                    self._pending_step = (left - 1, query)
        return 0

    def _drain(self, timeout: float) -> None:
        """Handle one inbox item, waiting up to ``timeout``; then the items queued by then (not
        the ones arriving meanwhile, so a flood cannot keep the loop from its next tick)."""
        try:
            item = self._inbox.get(timeout=timeout)
        except queue.Empty:
            return
        self._handle(item)
        for _ in range(self._inbox.qsize()):
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return
            self._handle(item)

    def _await_command(self, deadline: float) -> None:
        """Lockstep: handle the inbox until every robot's command for this tick arrived or the
        (one, shared) deadline passes; each robot still without one misses it."""
        tick = self.engine.tick
        waiting = set(range(len(self.robots)))
        while not self.stop_event.is_set():
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            try:
                item = self._inbox.get(timeout=left)
            except queue.Empty:
                break
            got = self._handle(item, lockstep_tick=tick)
            if got is not None:
                waiting.discard(got)
                if not waiting:
                    return
            if self._restart_tick or (self.paused and self._pending_step is None):
                return
        if self.stop_event.is_set():
            return
        for index in sorted(waiting):
            self._count("missed_deadlines", self.robots[index])
            if self.config.on_miss == "zero":
                self.engine.apply_wheel_command(0.0, 0.0, index)

    def _await_wall_time(self) -> None:
        """Realtime: apply commands as they come until the wall time of the next tick."""
        dt_wall = 1.0 / (self.config.control_hz * self.config.rtf)
        now = time.monotonic()
        if self._wall_origin is None:
            self._wall_origin = (now, self.engine.tick)
        origin, origin_tick = self._wall_origin
        target = origin + (self.engine.tick + 1 - origin_tick) * dt_wall
        if now - target > 0.5:  # far behind (slow host, debugger): re-anchor instead of racing
            self.counters["realtime_overruns"] += 1
            self._wall_origin = (now, self.engine.tick)
            target = now + dt_wall
        while not self.stop_event.is_set():
            left = target - time.monotonic()
            if left <= 0.0:
                return
            self._drain(timeout=left)
            if self._restart_tick or (self.paused and self._pending_step is None):
                return

    # -- inbox ------------------------------------------------------------------------------
    def _count(self, name: str, robot: _RobotIO) -> None:
        """Count ``name`` in total and, with several robots, for ``robot`` too."""
        self.counters[name] += 1
        if robot.suffix:
            self.counters[name + robot.suffix] += 1

    def _other(self, contact: Contact) -> str:
        """A contact's ``other`` on the wire: wall, obstacle:<index> or robot:<name>."""
        label = contact.label
        if label == "wall":
            return "wall"
        if isinstance(label, OtherRobot):
            return f"robot:{self._names[label.index]}"
        return f"obstacle:{label}"

    def _handle(self, item: tuple[Any, ...], lockstep_tick: int | None = None) -> int | None:
        """Handle one inbox item; the robot's index when it is a command lockstep waits for."""
        kind = item[0]
        if kind is _Wake:
            return None
        if kind == "srv":
            self._service(item[1], item[2], item[3])
            return None
        index = item[2]
        robot = self.robots[index]
        key = robot.keys.cmd_wheels if kind == "wheels" else robot.keys.cmd_twist
        try:
            if kind == "wheels":
                cmd_w = decode(WheelCommand, item[1])
                tick, left, right = cmd_w.tick, cmd_w.left_rad_s, cmd_w.right_rad_s
            else:
                cmd_t = decode(TwistCommand, item[1])
                m = self.engine.models[index]
                tick = cmd_t.tick
                left, right = twist_to_wheels(
                    cmd_t.v_m_s, cmd_t.w_rad_s, m.wheel_radius_m, m.wheel_separation_m
                )
        except MessageError as exc:
            self.rejects.add(key, exc.reason, exc.detail)
            return None
        if self.config.mode == "lockstep":
            now = self.engine.tick if lockstep_tick is None else lockstep_tick
            if tick != now:
                reason = "stale_tick" if tick < now else "future_tick"
                self.rejects.add(key, reason, f"command for tick {tick} while at tick {now}")
                return None
        self.engine.apply_wheel_command(left, right, index)
        self._count("commands", robot)
        robot.armed = True
        robot.last_cmd_tick = self.engine.tick
        return index if lockstep_tick is not None else None

    def _watchdog(self) -> None:
        for robot in self.robots:
            if robot.armed:
                self._watchdog_of(robot)

    def _watchdog_of(self, robot: _RobotIO) -> None:
        idle_s = (self.engine.tick - robot.last_cmd_tick) / self.config.control_hz
        if idle_s + 1e-9 < self.config.cmd_timeout_s:
            return
        robot.armed = False  # one event per silence; the next valid command re-arms it
        self.engine.apply_wheel_command(0.0, 0.0, robot.index)
        self._count("watchdog_events", robot)
        reason = f"no valid command for {idle_s:.3f} s of sim time (timeout {self.config.cmd_timeout_s:g} s)"
        log.warning("watchdog %s: %s; wheels commanded to zero", robot.keys.robot, reason)
        e = self.engine
        robot.pub_watchdog(encode(WatchdogEvent(tick=e.tick, t=e.sim_time_s, idle_s=idle_s, reason=reason)))

    # -- publishing -------------------------------------------------------------------------
    def _publish_state(self) -> None:
        """Everything about tick k. Every robot's odometry goes first: the controllers start on it
        while the rest is still being published (measured no slower than odometry last)."""
        e = self.engine
        tick, t = e.tick, e.sim_time_s
        for robot in self.robots:
            i = robot.index
            odo, wheels = e.odometry(i), e.wheels(i)
            msg_odo = Odometry(
                tick, t, odo.x, odo.y, odo.yaw, odo.v, odo.w,
                wheels.left_speed_rad_s, wheels.right_speed_rad_s,
            )  # fmt: skip
            robot.pub_odom(_encode_odometry(msg_odo))
        for robot in self.robots:
            truth = e.ground_truth(robot.index)
            robot.pub_truth(
                _encode_ground_truth(
                    GroundTruth(tick, t, truth.x, truth.y, truth.yaw, truth.vx, truth.vy, truth.wz)
                )
            )
        self._pub_clock(_encode_clock(Clock(tick, t, time.time())))
        scan_now = self._scan_every and tick % self._scan_every == 0
        for robot in self.robots:
            contacts = e.contacts(robot.index)
            if contacts:
                seen = set()
                for c in contacts:
                    if c.label in seen:
                        continue
                    seen.add(c.label)
                    msg = ContactEvent(tick, t, c.x, c.y, self._other(c), c.normal_force_n)
                    robot.pub_contacts(encode(msg))
                    self._count("contacts", robot)
            if scan_now:
                scan = e.scan(robot.index)
                msg_scan = LaserScan(
                    tick, t, scan.angle_min_rad, scan.angle_increment_rad, scan.range_max_m, scan.ranges
                )
                robot.pub_scan(encode_scan(msg_scan))

    # -- services ---------------------------------------------------------------------------
    def _reply(self, query: Any, *, ok: bool, error: str = "", payload: bytes | None = None) -> None:
        e = self.engine
        body = (
            payload
            if payload is not None
            else encode(ServiceReply(ok=ok, error=error, tick=e.tick, t=e.sim_time_s))
        )
        try:
            query.reply(query.key_expr, body)
        except Exception as exc:  # the querier gave up or the session is closing
            log.debug("reply to %s failed: %s", query.key_expr, exc)
        finally:
            query.drop()

    def _reply_rejected(self, query: Any, text: str) -> None:
        try:
            query.reply_err(text.encode())
        except Exception as exc:  # the querier gave up or the session is closing
            log.debug("error reply to %s failed: %s", query.key_expr, exc)
        finally:
            query.drop()

    def _request(self, name: str, query: Any, cls: type | None) -> Any:
        """Decode the query's payload into ``cls`` (None: no payload allowed). Raises MessageError."""
        raw = query.payload.to_bytes() if query.payload is not None else b""
        if cls is None:
            if raw.strip():
                raise MessageError("unexpected_payload", f"{name} takes no payload, got {len(raw)} bytes")
            return None
        if not raw.strip() and cls in (ResetRequest, StepRequest):
            return cls()
        return decode(cls, raw)

    def _service(self, name: str, query: Any, index: int = 0) -> None:
        rk = self.robots[index].keys
        key = {"teleport": rk.teleport, "robot": rk.robot_service}.get(name, self.keys.sim_service(name))
        cls = {
            "reset": ResetRequest,
            "step": StepRequest,
            "teleport": TeleportRequest,
            "load": LoadRequest,
        }.get(name)
        try:
            request = self._request(name, query, cls)
        except MessageError as exc:
            # docs/protocol.md: a malformed request gets an error reply "rejected:<reason>: ..."
            self.rejects.add(key, exc.reason, exc.detail)
            self._reply_rejected(query, f"rejected:{exc.reason}: {exc.detail}")
            return
        self.counters[f"srv:{name}"] += 1
        e = self.engine
        if name == "status":
            self._reply(query, ok=True, payload=encode(self.status()))
        elif name == "robot":
            self._reply(query, ok=True, payload=self._robot_payload(index))
        elif name == "world":
            self._reply(query, ok=True, payload=self._world_payload)
        elif name == "pause":
            self.paused = True
            self._reply(query, ok=True)
        elif name == "resume":
            self.paused = False
            self._reply(query, ok=True)
        elif name == "step":
            if not self.paused:
                self._reply(
                    query, ok=False, error="not_paused: step needs a paused simulator (call pause first)"
                )
            elif self._pending_step is not None:
                self._reply(query, ok=False, error="busy: a step request is still running")
            else:
                self._pending_step = (request.n, query)  # answered by the loop after n ticks
                return
        elif name == "reset":
            pose = (
                None if request.pose is None else PlanarPose(request.pose.x, request.pose.y, request.pose.yaw)
            )
            if pose is not None and not self.scenario.world.bounds.contains(pose.x, pose.y):
                self._reply(
                    query,
                    ok=False,
                    error=f"out_of_bounds: pose ({pose.x:g}, {pose.y:g}) is outside the world",
                )
                return
            e.reset(pose)
            self._after_move()
            self._reply(query, ok=True)
        elif name == "teleport":
            pose = PlanarPose(request.pose.x, request.pose.y, request.pose.yaw)
            if not self.scenario.world.bounds.contains(pose.x, pose.y):
                self._reply(
                    query,
                    ok=False,
                    error=f"out_of_bounds: pose ({pose.x:g}, {pose.y:g}) is outside the world",
                )
                return
            e.teleport(pose, robot=index)
            self._restart_tick = True
            self._reply(query, ok=True)
        elif name == "load":
            self._load(query, request.path)

    def _after_move(self) -> None:
        for robot in self.robots:
            robot.armed = False
            robot.last_cmd_tick = 0
        self._wall_origin = None
        self._restart_tick = True
        if self._pending_step is not None:
            self._reply(self._pending_step[1], ok=False, error="interrupted: the simulator was reset")
            self._pending_step = None

    def _load(self, query: Any, path: str) -> None:
        if Path(path).suffix.lower() not in (".yaml", ".yml"):
            self._reply(
                query, ok=False, error=f"bad_value: scenario files end in .yaml or .yml, got {path!r}"
            )
            return
        try:
            scenario = load_scenario(path)
        except ScenarioError as exc:
            self._reply(query, ok=False, error=f"scenario: {exc}")
            return
        names = [r.name for r in scenario.robots]
        if len(names) != len(self.robots) or (len(names) > 1 and names != self._names):
            self._reply(
                query,
                ok=False,
                error=f"bad_value: this simulator serves robots {self._names}, the scenario has {names}",
            )
            return
        self.engine.load(scenario.world, [r.start for r in scenario.robots])
        self.engine.reset()
        self.scenario = scenario
        self._world_payload = encode(world_message(scenario))
        self._after_move()
        log.info("loaded scenario %s from %s", scenario.name, path)
        self._reply(query, ok=True)

    def robot_description(self, index: int = 0) -> RobotDescription:
        """What ``P/N/srv/robot`` answers for robot ``index``: the model the engine drives."""
        m = self.engine.models[index]
        return RobotDescription(
            name=self.robots[index].keys.robot,
            wheel_radius_m=m.wheel_radius_m,
            wheel_separation_m=m.wheel_separation_m,
            max_wheel_speed_rad_s=m.max_wheel_speed_rad_s,
            max_wheel_accel_rad_s2=self.config.max_wheel_accel_rad_s2,
            max_wheel_torque_nm=m.max_wheel_torque_nm,
            footprint_radius_m=m.footprint_radius_m,
            control_hz=self.config.control_hz,
            urdf=Path(m.urdf_path).read_text(encoding="utf-8", errors="replace"),
        )

    def _robot_payload(self, index: int) -> bytes:
        cached = self._robot_payloads.get(index)
        if cached is None:
            cached = self._robot_payloads[index] = encode(self.robot_description(index))
        return cached

    def status(self) -> SimStatus:
        """Mode, pause state, time and every counter (``rejected:<key>:<reason>`` included)."""
        counters = dict(self.counters)
        counters["rejected"] = self.rejects.total
        counters["inbox_overflow"] = self.inbox_overflow
        for tag, n in self.rejects.snapshot().items():
            counters[f"rejected:{tag}"] = n
        e = self.engine
        return SimStatus(
            mode=self.config.mode,
            paused=self.paused,
            tick=e.tick,
            t=e.sim_time_s,
            scenario=self.scenario.name,
            counters=counters,
        )


# -- process shell ----------------------------------------------------------------------------
@contextmanager
def _stop_signals(node_ref: list[SimNode]) -> Iterator[threading.Event]:
    """SIGTERM/SIGINT set the stop event and wake the loop; the old handlers come back after."""
    stop = threading.Event()

    def handler(signum: int, _frame: Any) -> None:
        stop.set()
        for node in node_ref:
            node.stop_event.set()
            node.wake()

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sim`` on the CLI's sub-parsers."""
    p = subparsers.add_parser(
        "sim",
        help="the PyBullet simulator process on Zenoh",
        description="Simulate the robot of SCENARIO and serve it on Zenoh like real hardware.",
    )
    p.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario YAML file")
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="lockstep (default): wait each tick for the command carrying it; realtime: wall clock",
    )
    p.add_argument("--gui", action="store_true", help="open the PyBullet window (default: headless DIRECT)")
    p.add_argument("--physics-hz", type=positive_int, default=240, help="physics rate [Hz] (default 240)")
    p.add_argument("--control-hz", type=positive_int, default=50, help="control tick rate [Hz] (default 50)")
    p.add_argument(
        "--tick-deadline",
        type=positive_float,
        default=0.5,
        metavar="S",
        help="lockstep: wall seconds to wait for a tick's command (default 0.5)",
    )
    p.add_argument(
        "--on-miss",
        choices=("hold", "zero"),
        default="hold",
        help="lockstep: on a missed deadline hold the last command (default) or zero it",
    )
    p.add_argument(
        "--cmd-timeout",
        type=positive_float,
        default=0.25,
        metavar="S",
        help="watchdog: sim seconds without a valid command before the wheels stop (default 0.25)",
    )
    p.add_argument(
        "--rtf",
        type=positive_float,
        default=1.0,
        help="realtime: real-time factor, sim seconds per wall second (default 1)",
    )
    p.add_argument(
        "--lidar-beams", type=positive_int, default=360, help="lidar beams per sweep (default 360)"
    )
    p.add_argument(
        "--lidar-range", type=positive_float, default=3.5, metavar="M", help="lidar range [m] (3.5)"
    )
    p.add_argument(
        "--lidar-rate",
        type=non_negative_float,
        default=5.0,
        metavar="HZ",
        help="lidar sweeps per sim second, 0 = no lidar (default 5)",
    )
    p.add_argument(
        "--encoder-ticks", type=non_negative_int, default=4096, help="encoder ticks per wheel turn, 0 = ideal"
    )
    p.add_argument(
        "--encoder-noise",
        type=non_negative_float,
        default=0.0,
        metavar="RAD",
        help="std of white noise per wheel per tick on the encoder increments [rad] (default 0)",
    )
    p.add_argument(
        "--wheel-slip",
        type=non_negative_float,
        default=0.0,
        metavar="FRAC",
        help="std of the relative slip the encoders do not see (default 0)",
    )
    p.add_argument(
        "--wheel-accel",
        type=non_negative_float,
        default=DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
        metavar="RAD_S2",
        help=f"motor acceleration limit [rad/s^2], 0 = unlimited ({DEFAULT_MAX_WHEEL_ACCEL_RAD_S2:g})",
    )
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the encoder noise generator (default 0)"
    )
    p.add_argument(
        "--solver-iterations",
        type=positive_int,
        default=DEFAULT_SOLVER_ITERATIONS,
        help=f"physics solver iterations per step (default {DEFAULT_SOLVER_ITERATIONS}; fewer is faster "
        "and less exact, see docs/simulator.md)",
    )
    p.add_argument("--start-paused", action="store_true", help="start paused; the resume service starts time")
    p.add_argument("--max-ticks", type=positive_int, default=None, help="exit after this many ticks")
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="exit after this much sim time [s]",
    )
    p.add_argument(
        "--ready-fd",
        type=non_negative_int,
        default=None,
        metavar="FD",
        help='once serving, write one JSON line {"endpoints": [...]} (the endpoints really listened on,'
        " a :0 port resolved) to this inherited file descriptor and close it (used by `run`)",
    )
    add_bus_arguments(p, listen_by_default=True)
    p.set_defaults(handler=run_sim)
    return p


def config_from_args(args: argparse.Namespace) -> SimNodeConfig:
    if args.encoder_ticks < 0:
        raise NodeError(f"--encoder-ticks must be >= 0, got {args.encoder_ticks}")
    if args.control_hz > args.physics_hz:
        raise NodeError(f"--control-hz ({args.control_hz}) must not exceed --physics-hz ({args.physics_hz})")
    lidar = None
    if args.lidar_rate > 0:
        lidar = LidarConfig(beams=args.lidar_beams, range_max_m=args.lidar_range, rate_hz=args.lidar_rate)
    return SimNodeConfig(
        mode=args.mode,
        physics_hz=args.physics_hz,
        control_hz=args.control_hz,
        tick_deadline_s=args.tick_deadline,
        on_miss=args.on_miss,
        cmd_timeout_s=args.cmd_timeout,
        rtf=args.rtf,
        lidar=lidar,
        encoder=EncoderModel(args.encoder_ticks, args.encoder_noise, args.wheel_slip),
        seed=args.seed,
        solver_iterations=args.solver_iterations,
        max_wheel_accel_rad_s2=args.wheel_accel,
        start_paused=args.start_paused,
        max_ticks=args.max_ticks,
        duration_s=args.duration,
        gui=args.gui,
    )


def run_sim(args: argparse.Namespace) -> int:
    """``turnpath-hil sim``: 0 on a clean stop, 2 on a bad scenario, 1 when the bus cannot start."""
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"turnpath-hil sim: {exc}", file=sys.stderr)
        return 2
    try:
        config = config_from_args(args)
        bus = bus_config_from_args(args, listen_by_default=True)
        keys = Keys(args.prefix, args.robot)
    except (NodeError, ValueError) as exc:
        print(f"turnpath-hil sim: {exc}", file=sys.stderr)
        return 2
    if len(scenario.robots) > 1 and args.robot != DEFAULT_ROBOT:
        log.warning(
            "--robot %s ignored: the scenario names its robots %s",
            args.robot,
            [r.name for r in scenario.robots],
        )
    nodes: list[SimNode] = []
    with _stop_signals(nodes) as stop:
        try:
            with open_session(bus, stop=stop) as session, SimNode(session, keys, scenario, config) as node:
                nodes.append(node)
                if stop.is_set():
                    return 0
                if args.ready_fd is not None:
                    _announce(session, args.ready_fd, bus.listen)
                log.info(
                    "sim %s: %s mode, listening %s, connecting %s",
                    scenario.name,
                    config.mode,
                    list(bus.listen),
                    list(bus.connect),
                )
                return node.run()
        except Interrupted:
            return 0
        except NodeError as exc:
            print(f"turnpath-hil sim: {exc}", file=sys.stderr)
            return 1


def _announce(session: zenoh.Session, fd: int, listen: tuple[str, ...]) -> None:
    """Tell the launcher where this simulator really listens (a ``:0`` port resolved)."""
    endpoints = listening_endpoints(session) if any(e.endswith(":0") for e in listen) else list(listen)
    line = json.dumps({"endpoints": endpoints}) + "\n"
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        out.write(line)


def main(argv: list[str] | None = None) -> int:
    """``python -m turnpath_hil.nodes.sim_node SCENARIO ...`` (the same as ``turnpath-hil sim``)."""
    rest = list(sys.argv[1:] if argv is None else argv)
    level = "WARNING"
    if "--log-level" in rest:
        at = rest.index("--log-level")
        level = rest[at + 1] if at + 1 < len(rest) else level
        del rest[at : at + 2]
    parser = argparse.ArgumentParser(prog="turnpath-hil")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["sim", *rest])
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    return run_sim(args)


if __name__ == "__main__":
    sys.exit(main())
