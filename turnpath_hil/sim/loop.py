"""The simulator's semantics without a network: tick gating, deadlines, watchdog, services.

:class:`SimLoop` owns the :class:`~turnpath_hil.sim.engine.SimEngine` and everything the simulator
process does between bytes arriving and bytes leaving. It reads typed inputs from an inbox
(:class:`CommandIn`, :class:`ServiceCall`, :data:`WAKE`), decodes their payloads strictly,
and hands typed outputs to an :class:`Outbox`: messages to publish (a :data:`Topic` and a robot
index) and service replies. The wall clock is injected, so deadlines and realtime pacing can be
driven by a virtual clock in tests (tests/sim/test_loop.py) and by ``time.monotonic`` in the
Zenoh shell ``turnpath_hil.nodes.sim_node``, which only moves bytes. One control tick::

    publish every robot's odometry, then ground truth, clock, contacts, lidar (at its rate)  [tick k]
    lockstep: wait for every robot's command carrying tick k (one deadline in wall seconds; a robot
              whose command misses it holds or zeroes its last command);
              realtime: take commands as they come until the wall time of tick k + 1
    watchdog (per robot): no valid command for cmd_timeout of sim time -> wheels zero + watchdog event
    step physics one control tick -> k + 1

Services are a table (:data:`SERVICE_TABLE`): name -> request type and handler. This module
imports no zenoh (a test checks it); see docs/simulator.md for the rules it implements.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final, Literal, Protocol

import numpy as np

from turnpath_hil.bus.codec import SCHEMA_VERSION, RejectCounter, decode, encode, flat_encoder
from turnpath_hil.bus.convert import (
    check_world_message,
    ground_truth_message,
    odometry_message,
    planned_path,
    pose_of,
    world_message,
)
from turnpath_hil.bus.keys import DEFAULT_ROBOT, Keys, bus_namespace
from turnpath_hil.bus.messages import (
    Clock,
    ContactEvent,
    DisturbanceEvent,
    GroundTruth,
    LaserScan,
    LoadRequest,
    Odometry,
    PathMessage,
    ResetRequest,
    RobotDescription,
    RobotUrdf,
    ServiceReply,
    SimStatus,
    StepRequest,
    TeleportRequest,
    TwistCommand,
    WatchdogEvent,
    WheelCommand,
    WorldMessage,
)
from turnpath_hil.disturbances import Disturbances
from turnpath_hil.errors import MessageError, ScenarioError, TurnpathError
from turnpath_hil.kinematics import PlanarPose, twist_to_wheels
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.sim.engine import DEFAULT_SOLVER_ITERATIONS, Contact, SimEngine, contact_other
from turnpath_hil.sim.lidar import LidarConfig, Scan
from turnpath_hil.sim.robot import DEFAULT_MAX_WHEEL_ACCEL_RAD_S2, EncoderModel

__all__ = [
    "COUNTERS",
    "INBOX_LIMIT",
    "PER_ROBOT_COUNTERS",
    "ROBOT_SERVICES",
    "SERVICES",
    "SERVICE_TABLE",
    "TOPIC_ENCODERS",
    "WAKE",
    "CommandIn",
    "Inbox",
    "InboxItem",
    "Outbox",
    "ServiceCall",
    "SimConfig",
    "SimLoop",
    "Topic",
    "encode_scan",
    "publish_tick",
    "robot_namespaces",
    "watchdog_event",
]

log = logging.getLogger(__name__)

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
#: Counted per robot too; with several robots the status shows each as ``<name>:<robot>``.
PER_ROBOT_COUNTERS = ("commands", "missed_deadlines", "watchdog_events", "contacts", "contact_begins")
#: Longest block of the loop on an empty inbox while paused [wall s]; a stop also wakes it at once.
POLL_S = 0.5
#: Most payloads and queries waiting for the loop; beyond it they are dropped and counted.
INBOX_LIMIT = 32768
#: Realtime: a loop further behind its schedule than this [wall s] re-anchors instead of racing.
REALTIME_SLACK_S = 0.5

#: Where an output goes: the per-robot keys of docs/protocol.md, and ``clock`` (robot 0, one key).
Topic = Literal["odom", "ground_truth", "clock", "contacts", "scan", "watchdog", "disturbance"]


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


#: How each topic's messages become bytes (the simulator's and ``simulate(record=...)``'s): the
#: per-tick ones on the fast path, byte-identical to :func:`~turnpath_hil.bus.codec.encode`.
TOPIC_ENCODERS: Mapping[Topic, Callable[[Any], bytes]] = MappingProxyType(
    {
        "odom": flat_encoder(Odometry),
        "ground_truth": flat_encoder(GroundTruth),
        "clock": flat_encoder(Clock),
        "scan": encode_scan,
        "contacts": encode,
        "watchdog": encode,
        "disturbance": flat_encoder(DisturbanceEvent),
    }
)


def publish_tick(
    engine: SimEngine,
    names: Sequence[str],
    publish: Callable[[Topic, int, Any], None],
    wall_clock: Callable[[], float] | None,
    scan_every: int,
    listened: Callable[[Topic, int], bool] | None = None,
) -> list[int]:
    """Everything about the engine's current tick k, in the simulator's order: every robot's
    odometry first (the controllers start on it while the rest is still being published; measured
    no slower than odometry last; none for a robot whose odometry this tick is lost), then ground
    truth, each robot's DisturbanceEvent (when its disturbances did something), the clock
    (``wall_clock()``), each robot's contacts (one event per thing touched) and, every
    ``scan_every`` ticks (0: never), its lidar.
    ``wall_clock`` None: no clock message. The two droppable topics, clock and scan, are skipped
    while ``listened(topic, robot)`` says nothing subscribes (no rays cast: they change nothing
    else); odometry, ground truth and contacts always go out.

    The per-tick core of both lockstep loops: :class:`SimLoop` (``turnpath-hil sim``) and
    :func:`turnpath_hil.simulate` publish through it. Returns the robot of each contact event."""
    tick, t = engine.tick, engine.sim_time_s
    robots = engine.robots
    for i, robot in enumerate(robots):
        if robot.odometry_withheld():
            continue
        odo, wheels = robot.odometry(), robot.wheels()
        msg_odo = odometry_message(
            tick, t, odo.pose, odo.twist, wheels.left_speed_rad_s, wheels.right_speed_rad_s
        )
        publish("odom", i, msg_odo)
    for i, robot in enumerate(robots):
        truth = robot.ground_truth()
        publish(
            "ground_truth", i, ground_truth_message(tick, t, truth.pose, truth.vx, truth.vy, truth.twist.w)
        )
    for i, robot in enumerate(robots):
        tally = robot.take_disturbances()
        if tally is not None:
            publish("disturbance", i, DisturbanceEvent(tick, t, **tally.as_dict()))
    if wall_clock is not None and (listened is None or listened("clock", 0)):  # None: simulate, no recording
        publish("clock", 0, Clock(tick, t, wall_clock()))
    scans: dict[int, Scan] = {}
    if scan_every and tick % scan_every == 0:  # every robot's sweep in one batch of rays
        scanned = [r for i, r in enumerate(robots) if listened is None or listened("scan", i)]
        scans = {r.index: scan for r, scan in zip(scanned, engine.scans(scanned), strict=True)}
    touched: list[int] = []
    for i, robot in enumerate(robots):
        contacts = robot.contacts()
        if contacts:
            seen = set()
            for c in contacts:
                if c.label in seen:
                    continue
                seen.add(c.label)
                publish(
                    "contacts",
                    i,
                    ContactEvent(tick, t, c.x, c.y, contact_other(c.label, names), c.normal_force_n),
                )
                touched.append(i)
        scan = scans.get(i)
        if scan is not None:
            msg_scan = LaserScan(
                tick, t, scan.angle_min_rad, scan.angle_increment_rad, scan.range_max_m, scan.ranges
            )
            publish("scan", i, msg_scan)
    return touched


def watchdog_event(engine: SimEngine, last_cmd_tick: int, timeout_s: float) -> WatchdogEvent | None:
    """The watchdog's stop at the engine's tick for a robot whose last valid command came at
    ``last_cmd_tick``, or None while ``timeout_s`` of sim time has not passed (the rule of
    :class:`SimLoop` and of :func:`turnpath_hil.simulate`, which both call it before stepping)."""
    idle_s = (engine.tick - last_cmd_tick) / engine.control_hz
    if idle_s + 1e-9 < timeout_s:
        return None
    reason = f"no valid command for {idle_s:.3f} s of sim time (timeout {timeout_s:g} s)"
    return WatchdogEvent(tick=engine.tick, t=engine.sim_time_s, idle_s=idle_s, reason=reason)


@dataclass(frozen=True)
class SimConfig:
    """Everything the loop needs besides the scenario and the bus, validated at the edge (CLI)."""

    mode: Literal["lockstep", "realtime"] = "lockstep"
    physics_hz: int = 240
    control_hz: int = 50
    tick_deadline_s: float = 0.5  # [wall s] lockstep wait for the command of a tick
    on_miss: Literal["hold", "zero"] = "hold"
    cmd_timeout_s: float = 0.25  # [sim s] watchdog
    rtf: float = 1.0  # realtime: sim seconds per wall second
    lidar: LidarConfig | None = field(default_factory=LidarConfig)  # None: no lidar
    encoder: EncoderModel = field(default_factory=EncoderModel)  # quantisation only (ticks_per_rev)
    #: Override the scenario's ``disturbances.encoder_noise_rad`` / ``wheel_slip`` (None: the scenario's).
    encoder_noise_rad: float | None = None
    wheel_slip: float | None = None
    seed: int = 0
    solver_iterations: int = DEFAULT_SOLVER_ITERATIONS
    max_wheel_accel_rad_s2: float = DEFAULT_MAX_WHEEL_ACCEL_RAD_S2
    start_paused: bool = False
    max_ticks: int | None = None
    duration_s: float | None = None  # [sim s]
    gui: bool = False

    def __post_init__(self) -> None:
        if self.encoder.noisy:
            raise ValueError(
                "encoder noise and slip come from the scenario's disturbances: block or from "
                f"encoder_noise_rad / wheel_slip, not from encoder={self.encoder}"
            )
        for name in ("encoder_noise_rad", "wheel_slip"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value}")

    def disturbances_of(self, scenario: Scenario) -> Disturbances:
        """The scenario's disturbances with this config's overrides applied."""
        d = scenario.disturbances
        if self.encoder_noise_rad is not None:
            d = dataclasses.replace(d, encoder_noise_rad=self.encoder_noise_rad)
        if self.wheel_slip is not None:
            d = dataclasses.replace(d, wheel_slip=self.wheel_slip)
        return d

    @property
    def tick_limit(self) -> int | None:
        """Ticks to run before the loop ends by itself: ``max_ticks`` and ``duration_s``, the
        smaller (None: run until stopped)."""
        limit = self.max_ticks
        if self.duration_s is not None:
            by_time = math.ceil(self.duration_s * self.control_hz - 1e-9)
            limit = by_time if limit is None else min(limit, by_time)
        return limit


# -- inputs ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CommandIn:
    """A command payload as it came off the bus, for robot ``robot`` (its index in the scenario)."""

    kind: Literal["wheels", "twist"]
    payload: bytes
    robot: int = 0


@dataclass(frozen=True)
class PlanIn:
    """A path as it came off the bus for robot ``robot``: only a ``--gui`` simulator subscribes, to
    draw the plan; it never changes what the simulation does."""

    payload: bytes
    robot: int = 0


@dataclass(frozen=True)
class ServiceCall:
    """A service request: the service's name, its raw payload (``b""`` for none) and, for the
    per-robot services, the robot. ``token`` is whatever the shell needs to answer (its query);
    the loop hands it back in :meth:`Outbox.reply` untouched."""

    name: str
    payload: bytes = b""
    robot: int = 0
    token: Any = None


class _Wake:
    """Put on the inbox to make a blocked loop look at its stop event (the stop signal)."""

    def __repr__(self) -> str:
        return "WAKE"


WAKE: Final = _Wake()
InboxItem = CommandIn | ServiceCall | PlanIn | _Wake


class InboxLike(Protocol):
    """What the loop reads from: the shell's :class:`Inbox`, or a test's in-memory bus."""

    @property
    def overflow(self) -> int: ...
    def get(self, timeout: float) -> InboxItem | None: ...
    def get_nowait(self) -> InboxItem | None: ...
    def pending(self) -> int: ...


class Inbox:
    """A bounded queue between bus callbacks (any thread) and the loop (its owner).

    Callbacks only :meth:`put`; beyond ``limit`` items waiting they are dropped and counted in
    :attr:`overflow`, so a flood faster than the loop cannot grow memory without bound.
    :meth:`wake` is safe from a signal handler and never dropped.

    >>> box = Inbox(limit=1)
    >>> box.put(CommandIn("wheels", b"{}")); box.put(CommandIn("wheels", b"{}")); box.overflow
    1
    >>> box.get(0.0), box.get(0.0)
    (CommandIn(kind='wheels', payload=b'{}', robot=0), None)
    """

    def __init__(self, limit: int = INBOX_LIMIT) -> None:
        self._queue: queue.SimpleQueue[InboxItem] = queue.SimpleQueue()
        self._limit = limit
        self.overflow = 0  # written by the callbacks' threads, read by the loop for status

    def put(self, item: CommandIn | ServiceCall | PlanIn) -> None:
        if self._queue.qsize() >= self._limit:
            self.overflow += 1
            return
        self._queue.put(item)

    def wake(self) -> None:
        self._queue.put(WAKE)

    def get(self, timeout: float) -> InboxItem | None:
        """The next item, waiting up to ``timeout`` seconds; None when none came."""
        try:
            return self._queue.get(timeout=timeout) if timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            return None

    def get_nowait(self) -> InboxItem | None:
        try:
            return self._queue.get_nowait()
        except queue.Empty:
            return None

    def pending(self) -> int:
        return self._queue.qsize()


# -- outputs --------------------------------------------------------------------------------------
class Outbox(Protocol):
    """Where the loop's outputs go; the shell encodes and sends them, a test records them."""

    def publish(self, topic: Topic, robot: int, message: Any) -> None:
        """Publish ``message`` on ``topic`` of robot ``robot`` (``clock``: always robot 0)."""

    def reply(self, call: ServiceCall, message: Any) -> None:
        """Answer ``call`` with ``message`` (a ServiceReply, SimStatus, WorldMessage, RobotDescription)."""

    def reject(self, call: ServiceCall, text: str) -> None:
        """Answer ``call`` with an error reply ``text`` (a malformed request: ``rejected:<reason>: ...``)."""

    def listened(self, topic: Topic, robot: int) -> bool:
        """Whether anything subscribes to ``topic`` of robot ``robot`` now: the loop skips a clock
        or scan message nobody would receive (and casts no lidar rays for it)."""


@dataclass
class _Robot:
    """One robot's side of the loop: its keys, watchdog state and its own counters."""

    index: int  # in the engine and in Scenario.robots
    keys: Keys
    armed: bool = False  # the watchdog runs once a first valid command arrived
    last_cmd_tick: int = 0
    counters: Counter[str] = field(default_factory=lambda: Counter(dict.fromkeys(PER_ROBOT_COUNTERS, 0)))


@dataclass(frozen=True)
class _Service:
    """One row of the service table."""

    request: type | None  # the payload's message type; None: the service takes no payload
    handler: Callable[[SimLoop, ServiceCall, Any], None]
    per_robot: bool = False  # under the robot's namespace (``P/N/srv/<name>``), else ``P/sim/srv/<name>``
    empty_is_default: bool = False  # an empty payload means the request type's defaults


def robot_namespaces(scenario: Scenario, rename: str = DEFAULT_ROBOT) -> list[str]:
    """The bus namespace of each robot of ``scenario``, in order: its name, except that the robot
    named ``robot`` (what a one-robot file's robot is called) is served as ``rename`` (``--robot``).
    ValueError when two robots would share one.

    >>> from turnpath_hil.scenario import load_scenario
    >>> robot_namespaces(load_scenario("paper/fig9a"), "r7")
    ['r7']
    """
    names = [bus_namespace(r.name, rename) for r in scenario.robots]
    if len(set(names)) != len(names):
        raise ValueError(f"robot namespaces must differ, got {names} (--robot {rename})")
    return names


class SimLoop:
    """The simulator's loop over an engine, an inbox and an outbox; call :meth:`run`.

    Each robot is served under its namespace (:func:`robot_namespaces`: its scenario name, and
    ``keys.robot`` for the robot named ``robot``, a one-robot file's). ``clock`` gives
    monotonic wall seconds (deadlines, realtime pacing), ``wall_clock`` the Unix time the
    ``clock`` messages carry. Use as a context manager (it closes the engine).
    """

    def __init__(
        self,
        scenario: Scenario,
        config: SimConfig,
        keys: Keys,
        inbox: InboxLike,
        outbox: Outbox,
        *,
        stop: threading.Event | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.config = config
        self.scenario = scenario
        self.keys = keys
        self.stop = stop if stop is not None else threading.Event()
        self._inbox = inbox
        self._out = outbox
        self._clock = clock
        self._wall_clock = wall_clock
        self.rejects = RejectCounter("sim")
        self.counters: Counter[str] = Counter(dict.fromkeys(COUNTERS, 0))
        self.paused = config.start_paused
        self._pending_step: tuple[int, ServiceCall] | None = None  # (ticks left, call to answer)
        self._restart_tick = False  # a service moved the robot or time: publish again, do not step
        self._wall_origin: tuple[float, int] | None = None  # realtime pacing: (wall, tick)
        self.names = robot_namespaces(scenario, keys.robot)
        self.robots = [_Robot(i, keys.for_robot(name)) for i, name in enumerate(self.names)]
        self._world = world_message(scenario)
        self.engine = self._build_engine(scenario, config.seed)
        self._scan_every = 0
        if config.lidar is not None:
            self._scan_every = max(1, round(config.control_hz / config.lidar.rate_hz))
        self._descriptions: dict[int, RobotDescription] = {}

    def _build_engine(self, scenario: Scenario, seed: int) -> SimEngine:
        """The engine of ``scenario`` in a PyBullet client of its own, with a noise generator
        seeded by ``seed``: built the same way at start-up and by ``load``, so a loaded scenario
        runs bit for bit as in a simulator started on it."""
        config, specs = self.config, scenario.robots
        engine = SimEngine(
            scenario.world,
            [r.start for r in specs],
            [r.model for r in specs],
            physics_hz=config.physics_hz,
            control_hz=config.control_hz,
            encoder=config.encoder,
            lidar=config.lidar or LidarConfig(),
            rng=np.random.default_rng(seed),
            disturbances=config.disturbances_of(scenario),
            solver_iterations=config.solver_iterations,
            max_wheel_accel_rad_s2=config.max_wheel_accel_rad_s2,
            gui=config.gui,
        )
        if config.gui:
            from turnpath_hil.geometry.obstacles import danger_circles, raw_polygons
            from turnpath_hil.world import CircleObstacle

            w = scenario.world
            circles = tuple(o for o in w.obstacles if isinstance(o, CircleObstacle))
            dc = danger_circles(raw_polygons(w), circles, scenario.safety_radius)
            engine.show_danger_circles(
                [(c[0], c[1], r) for c, r in zip(dc.centers.tolist(), dc.radii.tolist(), strict=True)]
            )
        return engine

    def close(self) -> None:
        """Answer a pending ``step`` with an error and disconnect PyBullet (idempotent)."""
        if self._pending_step is not None:
            self._reply(self._pending_step[1], ok=False, error="simulator stopped")
            self._pending_step = None
        self.engine.close()

    def __enter__(self) -> SimLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop ---------------------------------------------------------------------------
    def run(self) -> int:
        """Run until stopped or the config's tick limit; returns the exit code (0)."""
        limit = self.config.tick_limit
        ticks_run = 0
        while not self.stop.is_set() and (limit is None or ticks_run < limit):
            if self.run_once():
                ticks_run += 1
        return 0

    def run_once(self) -> bool:
        """One pass of the loop: a tick (True once it was stepped), or, paused, one wait on the
        inbox (False; also when the tick was abandoned by a pause, a reset or a stop)."""
        if self.paused and self._pending_step is None:
            self._wall_origin = None
            self._drain(timeout=POLL_S)
            return False
        self._restart_tick = False
        self._publish_state()
        if self.config.mode == "lockstep":
            self._await_command(self._clock() + self.config.tick_deadline_s)
        else:
            self._await_wall_time()
        if self._restart_tick or self.stop.is_set():
            return False
        if self.paused and self._pending_step is None:
            return False  # paused while waiting: this tick has not run
        self._watchdog()
        for contact in self.engine.step_tick():
            self._count("contact_begins", contact.robot)
            log.info(
                "%s: contact with %s at (%.3f, %.3f)",
                self.names[contact.robot],
                self._other(contact),
                contact.x,
                contact.y,
            )
        self.counters["ticks"] += 1
        if self._pending_step is not None:
            left, call = self._pending_step
            if left <= 1:
                self._pending_step = None
                self._reply(call, ok=True)
            else:
                self._pending_step = (left - 1, call)
        return True

    def _drain(self, timeout: float) -> None:
        """Handle one inbox item, waiting up to ``timeout``; then the items queued by then (not
        the ones arriving meanwhile, so a flood cannot keep the loop from its next tick)."""
        item = self._inbox.get(timeout)
        if item is None:
            return
        self.handle(item)
        for _ in range(self._inbox.pending()):
            item = self._inbox.get_nowait()
            if item is None:
                return
            self.handle(item)

    def _await_command(self, deadline: float) -> None:
        """Lockstep: handle the inbox until every robot's command for this tick arrived or the
        (one, shared) deadline passes; each robot still without one misses it."""
        tick = self.engine.tick
        # a robot whose odometry of this tick was lost has nothing to answer: not waited for
        waiting = {r.index for r in self.engine.robots if not r.odometry_withheld()}
        while waiting and not self.stop.is_set():
            left = deadline - self._clock()
            if left <= 0.0:
                break
            item = self._inbox.get(left)
            if item is None:
                break
            got = self.handle(item, lockstep_tick=tick)
            if got is not None:
                waiting.discard(got)
                if not waiting:
                    return
            if self._restart_tick or (self.paused and self._pending_step is None):
                return
        if self.stop.is_set():
            return
        for index in sorted(waiting):
            self._count("missed_deadlines", index)
            if self.config.on_miss == "zero":
                self.engine.robots[index].apply_wheel_command(0.0, 0.0)

    def _await_wall_time(self) -> None:
        """Realtime: apply commands as they come until the wall time of the next tick."""
        dt_wall = 1.0 / (self.config.control_hz * self.config.rtf)
        now = self._clock()
        if self._wall_origin is None:
            self._wall_origin = (now, self.engine.tick)
        origin, origin_tick = self._wall_origin
        target = origin + (self.engine.tick + 1 - origin_tick) * dt_wall
        if now - target > REALTIME_SLACK_S:  # far behind (slow host, debugger): re-anchor, do not race
            self.counters["realtime_overruns"] += 1
            self._wall_origin = (now, self.engine.tick)
            target = now + dt_wall
        while not self.stop.is_set():
            left = target - self._clock()
            if left <= 0.0:
                return
            self._drain(timeout=left)
            if self._restart_tick or (self.paused and self._pending_step is None):
                return

    # -- inputs -----------------------------------------------------------------------------
    def handle(self, item: InboxItem, lockstep_tick: int | None = None) -> int | None:
        """Handle one inbox item; the robot's index when it is the command lockstep waits for."""
        if isinstance(item, ServiceCall):
            self._service(item)
            return None
        if isinstance(item, CommandIn):
            return self._command(item, lockstep_tick)
        if isinstance(item, PlanIn):
            self._show_plan(item)
        return None  # WAKE: the caller looks at its stop event

    def _show_plan(self, item: PlanIn) -> None:
        """Draw a robot's newest path in the GUI (points every 2 cm); a refusal clears it."""
        try:
            msg = decode(PathMessage, item.payload)
        except MessageError as exc:
            self.rejects.add(self.robots[item.robot].keys.path, exc.reason, exc.detail)
            return
        plan = planned_path(msg)
        points = [] if plan is None else [(float(x), float(y)) for x, y in plan.sample(0.02)]
        self.engine.robots[item.robot].show_plan(points)

    def _command(self, item: CommandIn, lockstep_tick: int | None) -> int | None:
        index = item.robot
        robot = self.robots[index]
        key = robot.keys.cmd_wheels if item.kind == "wheels" else robot.keys.cmd_twist
        try:
            if item.kind == "wheels":
                cmd_w = decode(WheelCommand, item.payload)
                tick, left, right = cmd_w.tick, cmd_w.left_rad_s, cmd_w.right_rad_s
            else:
                cmd_t = decode(TwistCommand, item.payload)
                m = self.engine.robots[index].model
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
        fate = self.engine.robots[index].receive_wheel_command(left, right)
        self._count("commands", index)
        if fate != "lost":  # a lost command never reached the robot: it feeds no watchdog
            robot.armed = True
            robot.last_cmd_tick = self.engine.tick
        return index if lockstep_tick is not None else None

    def _watchdog(self) -> None:
        cfg, e = self.config, self.engine
        for robot in self.robots:
            if not robot.armed:
                continue
            event = watchdog_event(e, robot.last_cmd_tick, cfg.cmd_timeout_s)
            if event is None:
                continue
            robot.armed = False  # one event per silence; the next valid command re-arms it
            e.robots[robot.index].apply_wheel_command(0.0, 0.0)
            self._count("watchdog_events", robot.index)
            log.warning("watchdog %s: %s; wheels commanded to zero", robot.keys.robot, event.reason)
            self._out.publish("watchdog", robot.index, event)

    # -- outputs ----------------------------------------------------------------------------
    def _count(self, name: str, index: int) -> None:
        """Count ``name`` in total and for robot ``index``."""
        self.counters[name] += 1
        self.robots[index].counters[name] += 1

    def _other(self, contact: Contact) -> str:
        """A contact's ``other`` on the wire: wall, obstacle:<index> or robot:<name>."""
        return contact_other(contact.label, self.names)

    def _publish_state(self) -> None:
        """Everything about tick k (:func:`publish_tick`), counting the contact events."""
        touched = publish_tick(
            self.engine, self.names, self._out.publish, self._wall_clock, self._scan_every, self._out.listened
        )
        for index in touched:
            self._count("contacts", index)

    # -- services ---------------------------------------------------------------------------
    def service_key(self, name: str, robot: int = 0) -> str:
        """The key service ``name`` is served on (for robot ``robot`` if it is a per-robot one)."""
        spec = SERVICE_TABLE[name]
        if not spec.per_robot:
            return self.keys.sim_service(name)
        rk = self.robots[robot].keys
        return {"teleport": rk.teleport, "robot": rk.robot_service, "urdf": rk.robot_urdf_service}[name]

    def _reply(self, call: ServiceCall, *, ok: bool, error: str = "") -> None:
        e = self.engine
        self._out.reply(call, ServiceReply(ok=ok, error=error, tick=e.tick, t=e.sim_time_s))

    def _service(self, call: ServiceCall) -> None:
        spec = SERVICE_TABLE[call.name]
        try:
            request = self._request(call, spec)
        except MessageError as exc:
            # docs/protocol.md: a malformed request gets an error reply "rejected:<reason>: ..."
            self.rejects.add(self.service_key(call.name, call.robot), exc.reason, exc.detail)
            self._out.reject(call, f"rejected:{exc.reason}: {exc.detail}")
            return
        self.counters[f"srv:{call.name}"] += 1
        spec.handler(self, call, request)

    @staticmethod
    def _request(call: ServiceCall, spec: _Service) -> Any:
        """Decode the call's payload into the service's request type. Raises MessageError."""
        raw = call.payload
        if spec.request is None:
            if raw.strip():
                raise MessageError(
                    "unexpected_payload", f"{call.name} takes no payload, got {len(raw)} bytes"
                )
            return None
        if not raw.strip() and spec.empty_is_default:
            return spec.request()
        return decode(spec.request, raw)

    def _srv_status(self, call: ServiceCall, _request: None) -> None:
        self._out.reply(call, self.status())

    def _srv_robot(self, call: ServiceCall, _request: None) -> None:
        self._out.reply(call, self.robot_description(call.robot))

    def _srv_urdf(self, call: ServiceCall, _request: None) -> None:
        m = self.engine.robots[call.robot].model
        urdf = Path(m.urdf_path).read_text(encoding="utf-8", errors="replace")
        self._out.reply(call, RobotUrdf(name=self.robots[call.robot].keys.robot, urdf=urdf))

    def _srv_world(self, call: ServiceCall, _request: None) -> None:
        self._out.reply(call, self.world())

    def _srv_pause(self, call: ServiceCall, _request: None) -> None:
        self.paused = True
        self._reply(call, ok=True)

    def _srv_resume(self, call: ServiceCall, _request: None) -> None:
        self.paused = False
        self._reply(call, ok=True)

    def _srv_step(self, call: ServiceCall, request: StepRequest) -> None:
        if not self.paused:
            self._reply(call, ok=False, error="not_paused: step needs a paused simulator (call pause first)")
        elif self._pending_step is not None:
            self._reply(call, ok=False, error="busy: a step request is still running")
        else:
            self._pending_step = (request.n, call)  # answered by the loop after n ticks

    def _out_of_bounds(self, call: ServiceCall, pose: PlanarPose) -> bool:
        """Answer ``out_of_bounds`` (and say so) when ``pose`` lies outside the world."""
        if self.scenario.world.bounds.contains(pose.x, pose.y):
            return False
        self._reply(
            call, ok=False, error=f"out_of_bounds: pose ({pose.x:g}, {pose.y:g}) is outside the world"
        )
        return True

    def _srv_reset(self, call: ServiceCall, request: ResetRequest) -> None:
        poses = [robot.start for robot in self.engine.robots]
        if request.pose is not None:
            # protocol.md: the request's pose (a sim-wide service, one pose) is the scenario's first
            # robot's; every other robot restarts at its start, as without a pose
            poses[0] = pose_of(request.pose)
            if self._out_of_bounds(call, poses[0]):
                return
        self.engine.reset(poses)
        self._after_move()
        self._reply(call, ok=True)

    def _srv_teleport(self, call: ServiceCall, request: TeleportRequest) -> None:
        pose = pose_of(request.pose)
        if self._out_of_bounds(call, pose):
            return
        self.engine.robots[call.robot].teleport(pose)
        self._restart_tick = True
        self._reply(call, ok=True)

    def _srv_load(self, call: ServiceCall, request: LoadRequest) -> None:
        path = request.path
        if Path(path).suffix.lower() not in (".yaml", ".yml"):
            self._reply(call, ok=False, error=f"bad_value: scenario files end in .yaml or .yml, got {path!r}")
            return
        try:
            scenario = load_scenario(path)
            check_world_message(scenario)
            world = world_message(scenario)
        except ScenarioError as exc:
            self._reply(call, ok=False, error=f"scenario: {exc}")
            return
        try:
            names = robot_namespaces(scenario, self.keys.robot)
        except ValueError as exc:
            self._reply(call, ok=False, error=f"bad_value: {exc}")
            return
        if names != self.names:
            self._reply(
                call,
                ok=False,
                error=f"bad_value: this simulator serves robots {self.names}, the scenario has {names}",
            )
            return
        # A new engine in a new PyBullet client, as a simulator started on the file builds it (the
        # same creation order, a fresh solver state, the generator reseeded): a loaded scenario
        # repeats a fresh run bit for bit. The GUI allows one client: close the old one first.
        seed = self.config.seed if request.seed is None else request.seed
        old = self.engine
        if self.config.gui:
            old.close()
        try:
            self.engine = self._build_engine(scenario, seed)
        except (ValueError, RuntimeError, TurnpathError) as exc:
            if self.config.gui:
                self.engine = self._build_engine(self.scenario, self.config.seed)
            self._reply(call, ok=False, error=f"scenario: {exc}")
            return
        old.close()
        self._descriptions.clear()
        self.scenario = scenario
        self._world = world
        self._after_move()
        log.info("loaded scenario %s from %s", scenario.name, path)
        self._reply(call, ok=True)

    def _after_move(self) -> None:
        """Time restarts (reset, load): disarm every watchdog, re-anchor realtime, publish again."""
        for robot in self.robots:
            robot.armed = False
            robot.last_cmd_tick = 0
        self._wall_origin = None
        self._restart_tick = True
        if self._pending_step is not None:
            self._reply(self._pending_step[1], ok=False, error="interrupted: the simulator was reset")
            self._pending_step = None

    # -- what the services answer ------------------------------------------------------------
    def world(self) -> WorldMessage:
        """What ``P/sim/srv/world`` answers: the loaded scenario's world, R, start and goal."""
        return self._world

    def robot_description(self, index: int = 0) -> RobotDescription:
        """What ``P/N/srv/robot`` answers for robot ``index``: the model the engine drives."""
        cached = self._descriptions.get(index)
        if cached is None:
            m = self.engine.robots[index].model
            cached = self._descriptions[index] = RobotDescription(
                name=self.robots[index].keys.robot,
                wheel_radius_m=m.wheel_radius_m,
                wheel_separation_m=m.wheel_separation_m,
                max_wheel_speed_rad_s=m.max_wheel_speed_rad_s,
                max_wheel_accel_rad_s2=self.config.max_wheel_accel_rad_s2,
                max_wheel_torque_nm=m.max_wheel_torque_nm,
                footprint_radius_m=m.footprint_radius_m,
                control_hz=self.config.control_hz,
            )
        return cached

    def status(self) -> SimStatus:
        """Mode, pause state, time and every counter (``rejected:<key>:<reason>`` included)."""
        counters = dict(self.counters)
        # protocol.md: the totals, and each robot's as <counter>:<name> when there are several
        # (one robot's own counters are the totals)
        if len(self.robots) != 1:
            for robot in self.robots:
                counters.update((f"{name}:{robot.keys.robot}", n) for name, n in robot.counters.items())
        counters["rejected"] = self.rejects.total
        counters["inbox_overflow"] = self._inbox.overflow
        counters.update(self.rejects.status_counters())
        e = self.engine
        return SimStatus(
            mode=self.config.mode,
            paused=self.paused,
            tick=e.tick,
            t=e.sim_time_s,
            scenario=self.scenario.name,
            counters=counters,
        )


#: The services: name -> request type, handler, namespace. Order: as declared on the bus.
SERVICE_TABLE: Mapping[str, _Service] = MappingProxyType(
    {
        "reset": _Service(ResetRequest, SimLoop._srv_reset, empty_is_default=True),
        "pause": _Service(None, SimLoop._srv_pause),
        "resume": _Service(None, SimLoop._srv_resume),
        "step": _Service(StepRequest, SimLoop._srv_step, empty_is_default=True),
        "load": _Service(LoadRequest, SimLoop._srv_load),
        "status": _Service(None, SimLoop._srv_status),
        "world": _Service(None, SimLoop._srv_world),
        "teleport": _Service(TeleportRequest, SimLoop._srv_teleport, per_robot=True),
        "robot": _Service(None, SimLoop._srv_robot, per_robot=True),
        "urdf": _Service(None, SimLoop._srv_urdf, per_robot=True),
    }
)
#: Services under ``<prefix>/sim/srv/<name>`` or, for :data:`ROBOT_SERVICES`, ``<prefix>/<robot>/srv/<name>``.
SERVICES: tuple[str, ...] = tuple(SERVICE_TABLE)
ROBOT_SERVICES: tuple[str, ...] = tuple(name for name, spec in SERVICE_TABLE.items() if spec.per_robot)
