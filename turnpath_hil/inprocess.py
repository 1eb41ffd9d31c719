"""The closed loop in one process, no network: :func:`simulate`.

The same engine (:class:`~turnpath_hil.sim.engine.SimEngine` with the simulator's defaults), the
same planner, the same controller step and the same verdict (:mod:`turnpath_hil.verdict`) as
``turnpath-hil run``, stepped in lockstep in one loop: each tick the controller sees the odometry
of tick k and its wheel command is applied before the physics steps to k + 1, exactly as the
simulator process waits for the command carrying tick k. Every value crosses the same conversions
as on the bus (the world and the path through their wire messages, poses and commands as
floats that JSON round-trips exactly), so a ``simulate`` of a scenario gives the ground truth of a
lockstep ``run`` of it bit for bit (the same ``truth_sha256``) with our controller.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.convert import (
    check_world_message,
    path_message,
    planned_path,
    pose_of,
    run_info,
    segments_of,
    twist_of,
    world_message,
    world_of,
)
from turnpath_hil.bus.keys import DEFAULT_PREFIX, Keys
from turnpath_hil.bus.messages import (
    ContactEvent,
    ControllerStatus,
    PathMessage,
    RunEnd,
    RunInfo,
    WheelCommand,
)
from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step
from turnpath_hil.control.priority import PriorityGate, hold_step, priority_gates
from turnpath_hil.kinematics import PlanarPose, Twist
from turnpath_hil.path_check import clearance_field
from turnpath_hil.planner import PlannedPath, plan_path, prepare
from turnpath_hil.planner.path import NoPath
from turnpath_hil.robot_model import RobotModel
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.sim.loop import TOPIC_ENCODERS, SimConfig, Topic, publish_tick, watchdog_event
from turnpath_hil.sim.robot import DEFAULT_MAX_WHEEL_ACCEL_RAD_S2
from turnpath_hil.verdict import (
    Footprint,
    Outcome,
    Referee,
    RobotJudge,
    RobotRecord,
    RunFacts,
    RunSummary,
    drive_limit,
    stall_limit,
    summarise,
)

__all__ = ["ControllerInput", "WheelSpeeds", "simulate"]

PHYSICS_HZ = 240  # the simulator's defaults (turnpath-hil sim --physics-hz/--control-hz)
CONTROL_HZ = 50


@dataclass(frozen=True)
class ControllerInput:
    """What a controller callable sees each tick (the odometry of the bus, plus its path and robot)."""

    robot: str  # namespace
    tick: int
    t: float  # [s] sim time
    pose: PlanarPose  # wheel odometry, world frame
    twist: Twist  # forward speed and yaw rate from the encoders
    path: PlannedPath | NoPath  # the planner's answer for this robot
    model: RobotModel  # wheel radius, separation, limits
    dt_s: float  # [s] one control tick


@dataclass(frozen=True)
class WheelSpeeds:
    left_rad_s: float
    right_rad_s: float


#: A user controller: called once per tick, returns the wheel set-points (rad/s), e.g. a
#: ``WheelSpeeds`` or a ``(left, right)`` tuple.
Controller = Callable[[ControllerInput], Any]


class _OurController:
    """The turning-mode controller exactly as ``turnpath-hil controller`` runs it."""

    def __init__(self, model: RobotModel, speed_m_s: float, control_hz: int, path: PathMessage) -> None:
        self.params = ControlParams.for_motors(  # as the controller builds them from the robot service
            wheel_radius_m=model.wheel_radius_m,
            wheel_separation_m=model.wheel_separation_m,
            max_wheel_speed_rad_s=model.max_wheel_speed_rad_s,
            max_wheel_accel_rad_s2=DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
            control_hz=float(control_hz),
            cruise_speed_m_s=speed_m_s,
        )
        self.track = PathTrack.of(segments_of(path)) if path.status == "ok" and path.segments else None
        self.state = ControllerState()
        self.done = False

    def __call__(self, obs: ControllerInput) -> WheelSpeeds:
        return WheelSpeeds(*self.step(obs.pose))

    def step(self, pose: PlanarPose) -> tuple[float, float]:
        """The wheel speeds for the odometry pose (what ``__call__`` returns, without the wrappers)."""
        out, self.state = control_step(self.state, pose, self.track, self.params)
        if out.mode == "done":
            self.done = True
        return out.left_rad_s, out.right_rad_s


class _Tape:
    """What ``run --record`` would write, from the messages the parts would have published."""

    SCAN_EVERY = 10  # ticks: the simulator's lidar at 5 Hz with 50 Hz control

    def __init__(
        self, path: Path, wire: Any, names: list[str], paths: list[PathMessage], info: RunInfo
    ) -> None:
        from turnpath_hil.record.mcapfile import RecordingWriter, open_target
        from turnpath_hil.record.pipeline import Pipeline

        self.keys = [Keys(DEFAULT_PREFIX, n) for n in names]
        base = Keys(DEFAULT_PREFIX)  # the run's own keys (world, run info, run end) name no robot
        self._target = open_target(path)  # closed in close(), on every path of simulate
        self._out, name, bag = self._target.__enter__()
        self._writer = RecordingWriter(
            self._out, name=name, prefix=DEFAULT_PREFIX, endpoint="in-process", bag_dir=bag
        )
        self.pipe = Pipeline(self._writer, DEFAULT_PREFIX, base.sim_service("world"), encode(wire))
        for k, p in zip(self.keys, paths, strict=True):
            self.pipe.feed(k.path, encode(p))
        self.pipe.feed(base.run_info, encode(info))
        self._base = base
        self._done_said: set[int] = set()

    def publish(self, topic: Topic, robot: int, message: Any) -> None:
        """One message as the simulator would publish it (:func:`~turnpath_hil.sim.loop.publish_tick`)."""
        self.pipe.feed(getattr(self.keys[robot], topic), TOPIC_ENCODERS[topic](message))

    def command(self, i: int, tick: int, left: float, right: float, done: bool, path_seq: int) -> None:
        k = self.keys[i]
        self.pipe.feed(k.cmd_wheels, encode(WheelCommand(tick, left, right)))
        if done and i not in self._done_said:
            self._done_said.add(i)
            status = ControllerStatus(tick, "done", 0, 0.0, 0.0, 0.0, path_seq)
            self.pipe.feed(k.controller_status, encode(status))

    def close(self) -> None:
        try:
            self.pipe.feed(self._base.run_end, encode(RunEnd("", "", (), 0)))
            self.pipe.finish()
            self._writer.close({})
        finally:
            self._target.__exit__(None, None, None)


def _wheels(value: Any) -> tuple[float, float]:
    if isinstance(value, WheelSpeeds):
        left, right = value.left_rad_s, value.right_rad_s
    else:
        left, right = value
    left, right = float(left), float(right)
    if not (math.isfinite(left) and math.isfinite(right)):
        raise ValueError(f"the controller returned non-finite wheel speeds ({left}, {right})")
    return left, right


def simulate(
    scenario: Scenario | str | os.PathLike[str],
    controller: Controller | None = None,
    *,
    speed_m_s: float = 0.25,
    timeout_s: float | None = None,
    seed: int = 0,
    record: str | os.PathLike[str] | None = None,
) -> RunSummary:
    """Plan, drive and judge ``scenario`` in this process; the :class:`RunSummary` of ``run``.

    ``scenario`` is a :class:`Scenario` or the path of a scenario file (loaded as
    :func:`load_scenario` does, as :func:`launch` does).

    ``controller`` (optional) replaces ours for every robot: a callable taking a
    :class:`ControllerInput` and returning the wheel speeds. ``speed_m_s`` is our controller's
    cruise speed and the time limit's speed; ``timeout_s`` overrides the time limit; ``record``
    writes the run as ``run --record`` would (an MCAP file ``turnpath-hil report`` judges again,
    needs the ``record`` extra); ``seed``
    seeds the scenario's disturbances (``disturbances:``) as ``turnpath-hil sim --seed`` does.
    """
    from turnpath_hil.sim.engine import SimEngine  # pybullet only when simulating

    t_wall = time.monotonic()
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    check_world_message(scenario)  # what `run` takes, and a recording holds the world message
    specs = scenario.robots
    names = [r.name for r in specs]
    goals = [r.goal for r in specs]
    starts = [r.start for r in specs]
    models = [r.model for r in specs]
    if any(g is None for g in goals):
        raise ValueError(f"{scenario.source}: goal: every robot needs a goal to simulate")
    wire = world_message(scenario)
    world = world_of(wire)
    R = wire.safety_radius
    prepared = prepare(world, R)
    paths: list[PathMessage] = []
    for start, goal in zip(starts, goals, strict=True):
        # ignore (goal, here and below): no goal is None, checked above
        result = plan_path(world, (start.x, start.y), goal, R, prepared=prepared)  # type: ignore[arg-type]
        paths.append(
            path_message(result, seq=1, goal_seq=1, start=(start.x, start.y), goal=goal, safety_radius=R)  # type: ignore[arg-type]
        )
    planned = [planned_path(m) or NoPath(m.reason, "", m.planning_ms) for m in paths]
    judges, records, steps = [], [], []
    field = clearance_field(scenario.world)
    for i, (name, goal, path, model) in enumerate(zip(names, goals, paths, models, strict=True)):
        top = model.max_speed_m_s
        limit = drive_limit(scenario.expect, timeout_s, path.length, speed_m_s, top)
        footprint = Footprint(scenario.world, model.footprint_radius_m, field)
        tol, stall_s = scenario.expect.goal_tolerance_m, stall_limit(scenario.coordination)
        judge = RobotJudge(goal, tol, limit_s=limit, footprint=footprint, stall_s=stall_s)  # type: ignore[arg-type]  # not None
        if path.status == "no_path":
            judge.decide(Outcome.NO_PATH, path.reason, 0)
        judges.append(judge)
        p = planned[i]
        records.append(
            RobotRecord(
                robot=name,
                goal=goal,  # type: ignore[arg-type]  # not None, as above
                truth=[],
                truth_raw=[],
                contacts=[],
                watchdogs=[],
                disturbances=[],
                planned_length_m=path.length,
                planned_points=p.sample(0.005) if isinstance(p, PlannedPath) else None,
                limit_s=limit,
                judge=judge,
            )
        )
        steps.append(_OurController(model, speed_m_s, CONTROL_HZ, path) if controller is None else controller)
    gates: list[PriorityGate | None] = [None] * len(steps)
    if scenario.coordination == "priority":  # our controllers take part (docs/controller.md)
        gates = priority_gates([s.track if isinstance(s, _OurController) else None for s in steps], 2 * R)
    tape = None
    if record is not None:
        info = run_info(
            scenario,
            [(r.robot, r.goal, r.limit_s) for r in records],
            tick_deadline_s=RunConfig.tick_deadline_s,  # nothing waits in-process: run's default
            seed=seed,
        )
        tape = _Tape(Path(record), wire, names, paths, info)
    referee = Referee(dict(zip(names, judges, strict=True)))
    drive_wall = time.monotonic()
    try:
        if not referee.done:
            with SimEngine(
                world,
                starts,
                models,
                physics_hz=PHYSICS_HZ,
                control_hz=CONTROL_HZ,
                rng=np.random.default_rng(seed),
                disturbances=scenario.disturbances,
            ) as engine:
                _drive(engine, names, planned, models, referee, records, steps, tape, paths, gates)
    finally:
        if tape is not None:
            tape.close()
    for rec, step, path, start in zip(records, steps, paths, starts, strict=True):
        n = referee.count(rec.robot)
        rec.truth, rec.truth_raw = rec.truth[:n], rec.truth_raw[:n]
        rec.controller_done = bool(getattr(step, "done", False))
        if path.status == "ok":  # planned before the first tick: from where the drive began
            first = (rec.truth[0].x, rec.truth[0].y) if rec.truth else (start.x, start.y)
            rec.paths = [(segments_of(path), first)]
    end = time.monotonic()
    return summarise(
        scenario.name,
        scenario.world,
        scenario.expect,
        scenario.safety_radius,
        records,
        RunFacts(
            wall_time_s=end - t_wall,
            drive_wall_s=end - drive_wall,
            endpoint="in-process",
            prefix=DEFAULT_PREFIX,
        ),
    )


def _drive(
    engine: Any,
    names: list[str],
    planned: list[PlannedPath | NoPath],
    models: list[RobotModel],
    referee: Referee,
    records: list[RobotRecord],
    steps: list[Controller],
    tape: _Tape | None = None,
    paths: list[PathMessage] | None = None,
    gates: list[PriorityGate | None] | None = None,
) -> None:
    """Lockstep: publish tick k, hand every robot's samples to the referee, take every robot's
    command for k, step to k + 1; until every robot has its verdict (the referee judges a sample
    once the next tick exists, as under ``run``). Every robot's ground truth goes into its record;
    the caller cuts it at the verdict."""
    dt = engine.control_dt_s
    hard_stop = max(j.limit_s for j in referee.judges.values()) + 60.0  # they time out long before
    n = len(names)
    odoms: list[Any] = [None] * n
    truths: list[Any] = [None] * n
    touching: list[list[ContactEvent]] = [[] for _ in range(n)]
    encode_truth = TOPIC_ENCODERS["ground_truth"]

    def collect(topic: Topic, robot: int, message: Any) -> None:
        if topic == "odom":
            odoms[robot] = message
        elif topic == "ground_truth":
            truths[robot] = message
        elif topic == "contacts":
            touching[robot].append(message)
        elif topic == "disturbance":
            records[robot].disturbances.append(message)  # type: ignore[attr-defined]  # a list, as below

    publish: Callable[[Topic, int, Any], None] = collect
    if tape is not None:

        def publish(topic: Topic, robot: int, message: Any) -> None:
            collect(topic, robot, message)
            tape.publish(topic, robot, message)

    scan_every, wall_clock = (_Tape.SCAN_EVERY, time.time) if tape is not None else (0, None)
    ours = [step if isinstance(step, _OurController) else None for step in steps]
    # the simulator's watchdog, as SimLoop runs it: armed by the first command that is not lost
    timeout_s = SimConfig().cmd_timeout_s
    armed, last_cmd = [False] * n, [0] * n
    # coordination: each robot's latest odometry before this tick (the starts before the first)
    seen = [(r.odometry().pose.x, r.odometry().pose.y) for r in engine.robots]
    gates = gates if gates is not None else [None] * n
    while True:
        odoms[:] = [None] * n  # a robot whose odometry is lost this tick gets none: it does not act
        touched = publish_tick(engine, names, publish, wall_clock, scan_every)
        for i, name in enumerate(names):
            rec, g = records[i], truths[i]
            if referee.judges[name].outcome is None:
                # ignore (attr-defined, here and below): RobotRecord types these as read-only
                # Sequences; the records built above hold lists, which the drive loop appends to
                rec.truth.append(g)  # type: ignore[attr-defined]
                rec.truth_raw.append(encode_truth(g))  # type: ignore[attr-defined]
                rec.contacts.extend(touching[i])  # type: ignore[attr-defined]
            referee.offer(name, [g], touching[i])
        referee.judge()
        for i in touched:
            touching[i].clear()
        if referee.done or engine.sim_time_s > hard_stop:
            return
        for i, name in enumerate(names):
            odo = odoms[i]
            if odo is None:
                continue  # as under run: a controller answers the odometry it gets
            our = ours[i]
            gate = gates[i]
            if (
                our is not None
                and gate is not None
                and our.state.mode != "done"
                and gate.hold(odo.x, odo.y, our.state.segment_index, seen[:i]) is not None
            ):
                out, our.state = hold_step(our.state, our.params)  # as the controller node holds
                left, right = out.left_rad_s, out.right_rad_s
            elif our is not None:  # our controller: no wrappers (the same values as through them)
                left, right = our.step(pose_of(odo))
            else:
                obs = ControllerInput(
                    name,
                    odo.tick,
                    odo.t,
                    pose_of(odo),
                    twist_of(odo),
                    planned[i],
                    models[i],
                    dt,
                )
                left, right = _wheels(steps[i](obs))
            if engine.robots[i].receive_wheel_command(left, right) != "lost":
                armed[i], last_cmd[i] = True, engine.tick
            if tape is not None and paths is not None:
                tape.command(i, odo.tick, left, right, getattr(steps[i], "done", False), paths[i].seq)
        for i in range(n):
            odo = odoms[i]
            if odo is not None:
                seen[i] = (odo.x, odo.y)
        for i in range(n):
            event = watchdog_event(engine, last_cmd[i], timeout_s) if armed[i] else None
            if event is not None:
                armed[i] = False
                engine.robots[i].apply_wheel_command(0.0, 0.0)
                records[i].watchdogs.append(event)  # type: ignore[attr-defined]  # a list, as above
                if tape is not None:
                    tape.publish("watchdog", i, event)
        engine.step_tick()
