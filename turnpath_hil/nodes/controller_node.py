"""The controller process: path + odometry in, wheel commands out (``turnpath-hil controller``).

A thin shell around :func:`turnpath_hil.control.control_step`. Every odometry sample is answered
with a wheel command carrying the same tick, which is what the simulator's lockstep mode waits for;
before a path arrives the answer is "stand still". The answer is computed in the pose subscriber's
callback (no hand-over to another thread on the lockstep round trip), a new path is taken in the
path part subscriber's callback once its last part is in; one lock keeps the two in order.

The controller reads only what a small client can (docs/protocol.md, "Embedded clients"): the
robot's description without its URDF, odometry, and the path in parts (``P/N/path/part/*``,
joined by :class:`~turnpath_hil.bus.paging.PathAssembler`), never the whole path message.
:func:`main` is the process; its flags are in :mod:`turnpath_hil.commands.controller`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import zenoh

from turnpath_hil.bus import BusConfig, RejectCounter, encode, open_session
from turnpath_hil.bus.codec import flat_encoder
from turnpath_hil.bus.convert import pose_of, segments_of
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import (
    ControllerStatus,
    GroundTruth,
    Odometry,
    PathMessage,
    PathPart,
    RobotDescription,
    RunEnd,
    WheelCommand,
)
from turnpath_hil.bus.paging import PathAssembler
from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step
from turnpath_hil.control.priority import hold_step
from turnpath_hil.errors import Interrupted, MessageError, NodeError, TurnpathError
from turnpath_hil.nodes.common import (
    LatestSlot,
    ServiceError,
    call_service,
    declare_publisher,
    install_stop_signals,
)
from turnpath_hil.nodes.priority_peers import PriorityPeers, priority_peers

__all__ = ["ControllerConfig", "ControllerNode", "fetch_robot", "main", "params_from"]

log = logging.getLogger(__name__)
_ENCODE_COMMAND = flat_encoder(WheelCommand)  # every tick: byte for byte encode(), 5x faster


class ControllerNode:
    """Owns the controller's subscriptions and state; :meth:`spin` runs until ``stop`` is set."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        params: ControlParams,
        *,
        pose_source: str = "odom",
        status_every: int = 5,
        peers: PriorityPeers | None = None,
    ) -> None:
        self.session = session
        self.peers = peers  # coordination: priority (the robots before this one), else None
        self.keys = keys
        self.params = params
        self.status_every = max(1, status_every)
        self.rejects = RejectCounter("controller")
        self._path: LatestSlot[PathMessage] = LatestSlot()
        pose_cls: type[Odometry | GroundTruth] = Odometry if pose_source == "odom" else GroundTruth
        pose_key = keys.odom if pose_source == "odom" else keys.ground_truth
        decode_pose = self.rejects.decoder(pose_cls, pose_key)
        self._decode_part = self.rejects.decoder(PathPart, keys.path_parts)
        self._assembler = PathAssembler()
        self._assembly_lock = threading.Lock()  # parts come from the subscriber and from queries
        self._lock = threading.Lock()  # one tick or one path change at a time
        self._closed = False
        self._new_run = False  # a run ended: the next path gets a fresh state
        self._await_tick0 = False  # a new run's path is held: poses of the old run are ignored
        self.track: PathTrack | None = None
        self.path_seq = -1
        self.path_status = "none"
        self.state = ControllerState()
        self.ticks = 0
        self.last_tick = -1

        def on_pose(sample: zenoh.Sample) -> None:
            pose = decode_pose(sample.payload.to_bytes())
            if pose is not None:
                with self._lock:
                    if not self._closed:
                        self.tick(pose)

        def on_part(sample: zenoh.Sample) -> None:
            self.offer_part(sample.payload.to_bytes())

        decode_end = self.rejects.decoder(RunEnd, keys.run_end)

        def on_run_end(sample: zenoh.Sample) -> None:
            # A RunEnd on P/run/end: the next path starts a new run (a sweep's warm worker). Paths
            # are taken in their callback, so every path taken before this one was the old run's.
            if decode_end(sample.payload.to_bytes()) is not None:
                with self._lock:
                    self._new_run = True
                    self.track, self.path_status = None, "none"
                    if self.peers is not None:
                        self.peers.reset()

        self._cmd = declare_publisher(session, keys.cmd_wheels, express=True)
        self._status = declare_publisher(session, keys.controller_status, droppable=True)
        self._subs = [
            session.declare_subscriber(pose_key, on_pose),
            session.declare_subscriber(keys.path_parts, on_part),
            session.declare_subscriber(keys.run_end, on_run_end),
        ]
        if peers is not None:  # holding its path counts once the earlier robots' paths are in too
            peers.on_ready = self.take_path_now
        # Last: whoever sees the token can publish poses and paths at once.
        self._token = session.liveliness().declare_token(keys.alive_controller)

    def offer_part(self, payload: bytes) -> None:
        """One path part (from the subscriber or a query's reply); a completed path is taken at once."""
        part = self._decode_part(payload)
        if part is None:
            return
        with self._assembly_lock:
            try:
                done = self._assembler.offer(part)
            except MessageError as exc:
                self.rejects.add(self.keys.path_parts, exc.reason, exc.detail)
                return
        if done is not None:
            self._path.put(done)
            self.take_path_now()

    def fetch_latched_path(self, timeout_s: float = 0.5) -> None:
        """Ask the planner for its current path's parts (it answers queries on the part keys, one
        reply per part); also how a part lost on the way is fetched again."""
        for reply in self.session.get(self.keys.path_parts, timeout=timeout_s):
            if reply.ok is not None:
                self.offer_part(reply.ok.payload.to_bytes())

    @property
    def assembling_seq(self) -> int:
        """The seq of a path whose parts are coming in (-1: none)."""
        with self._assembly_lock:
            return self._assembler.assembling_seq

    def _take_path(self) -> bool:
        """Follow a newer path if one arrived; True when it did."""
        msg = self._path.take(0.0)
        if msg is None or msg.seq <= self.path_seq:
            return False  # follow the newest plan only
        self.path_seq = msg.seq
        self.path_status = msg.status
        self.track = PathTrack.of(segments_of(msg)) if msg.status == "ok" and msg.segments else None
        if self.peers is not None:
            self.peers.set_own(self.track)
        if self._new_run:  # the first path of a new run: the state of a controller just started
            self._new_run, self._await_tick0 = False, True
            self.state, self.ticks, self.last_tick = ControllerState(), 0, -1
        else:
            self.state = ControllerState(speed_m_s=self.state.speed_m_s)
        log.info(
            "new path seq %d (%s, %.3f m, %d segments)", msg.seq, msg.status, msg.length, len(msg.segments)
        )
        return True

    def tick(self, pose: Odometry | GroundTruth) -> WheelCommand | None:
        """Answer one pose sample with one wheel command (and a status every few ticks); None for
        a pose of the previous run that came late (a new run's clock starts at tick 0)."""
        self._take_path()
        if self._await_tick0:
            if pose.tick != 0:
                return None
            self._await_tick0 = False
        peers, state = self.peers, self.state
        if (
            peers is not None
            and state.mode != "done"
            and peers.hold(pose.tick, pose.x, pose.y, state.segment_index) is not None
        ):
            out, self.state = hold_step(state, self.params)  # docs/controller.md, "Coordination"
        else:
            out, self.state = control_step(state, pose_of(pose), self.track, self.params)
        cmd = WheelCommand(pose.tick, out.left_rad_s, out.right_rad_s)
        self._cmd(_ENCODE_COMMAND(cmd))
        self.ticks += 1
        self.last_tick = pose.tick
        if self.ticks % self.status_every == 0 or out.mode == "done":
            distance = out.distance_to_goal_m if self.track is not None else math.nan
            self._publish_status(
                out.mode, out.segment_index, out.cross_track_m, out.heading_error_rad, distance
            )
        return cmd

    def _publish_status(
        self, mode: str, segment_index: int, cross_track_m: float, heading_error_rad: float, distance: float
    ) -> None:
        status = ControllerStatus(
            tick=max(self.last_tick, 0),
            # ignore: mode is a WheelCommand's mode (control.Mode), a subset of the status modes
            mode="no_path" if self.path_status == "no_path" else mode,  # type: ignore[arg-type]
            segment_index=segment_index,
            cross_track_m=cross_track_m,
            heading_error_rad=heading_error_rad,
            distance_to_goal_m=distance if math.isfinite(distance) else -1.0,
            path_seq=self.path_seq if self.peers is None or self.peers.ready else -1,
            counters=self.rejects.status_counters(),
        )
        raw = encode(status)
        if len(raw) > ControllerStatus.MAX_BYTES:  # many kinds of rejection: their total only
            raw = encode(dataclasses.replace(status, counters={"rejected": self.rejects.total}))
        self._status(raw)

    def take_path_now(self) -> None:
        """Follow a newer path at once and say so in a status (so a launcher that holds the clock
        until the controller has its path can start it)."""
        with self._lock:
            if not self._closed and (self._take_path() or self.peers is not None):
                self._publish_status(self.state.mode, self.state.segment_index, 0.0, 0.0, math.nan)

    def spin(self, stop: threading.Event) -> None:
        """Wait until ``stop``: the subscribers' callbacks answer every pose and take every path.
        A path still incomplete half a second after its first parts came is asked for again."""
        incomplete = -1
        while not stop.wait(0.5):
            seq = self.assembling_seq
            if seq >= 0 and seq == incomplete:
                log.info("path seq %d still incomplete: asking for its parts", seq)
                self.fetch_latched_path()
            incomplete = seq

    def close(self) -> None:
        with self._lock:
            self._closed = True  # a callback still in flight does nothing more
        self._token.undeclare()
        for sub in self._subs:
            sub.undeclare()
        if self.peers is not None:
            self.peers.close()


#: Pause between asks for the robot while the simulator is still building its world (it listens
#: before its services exist, and the controller declares its token only once it has the robot).
ROBOT_RETRY_S = 0.02


def fetch_robot(
    session: zenoh.Session, keys: Keys, stop: threading.Event, timeout_s: float | None = None
) -> RobotDescription | None:
    """Ask ``P/N/srv/robot`` until the simulator answers (or ``stop``/``timeout_s``); None then."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    decode_robot = RejectCounter("controller").decoder(RobotDescription, keys.robot_service)
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        try:
            raw = call_service(session, keys.robot_service, timeout_s=0.5)
        except ServiceError as exc:
            log.warning("robot service: %s", exc)
            raw = None
        robot = decode_robot(raw) if raw is not None else None
        if robot is not None:
            return robot
        stop.wait(ROBOT_RETRY_S)
    return None


def params_from(robot: RobotDescription, speed_m_s: float, control_hz: float | None) -> ControlParams:
    """Control parameters for the robot the simulator drives (its wheels, track and limits)."""
    return ControlParams.for_motors(
        wheel_radius_m=robot.wheel_radius_m,
        wheel_separation_m=robot.wheel_separation_m,
        max_wheel_speed_rad_s=robot.max_wheel_speed_rad_s,
        max_wheel_accel_rad_s2=robot.max_wheel_accel_rad_s2,
        control_hz=control_hz if control_hz is not None else float(robot.control_hz),
        cruise_speed_m_s=speed_m_s,
    )


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller process needs besides the bus, validated at the edge (CLI)."""

    speed_m_s: float = ControlParams.cruise_speed_m_s  # [m/s] cruise speed
    pose_source: Literal["odom", "ground_truth"] = "odom"  # follow wheel odometry or ground truth
    #: [Hz] the simulator's control rate; None: the robot service's (with ``urdf``: 1 / dt_s)
    control_hz: float | None = None
    #: The robot description; None: ask the simulator's robot service ``P/N/srv/robot``
    urdf: Path | None = None
    wheel_joints: tuple[str, str] | None = None  # with ``urdf``: (left, right); None: found
    max_wheel_speed_rad_s: float | None = None  # with ``urdf``: in place of the URDF's limit


def main(config: ControllerConfig, bus: BusConfig, keys: Keys) -> int:
    """Follow the robot's paths until stopped (SIGINT/SIGTERM): 0 on a clean stop, 2 on a bad
    robot description, 1 when the bus cannot start. The CLI is :mod:`turnpath_hil.commands.controller`."""
    params = None
    if config.urdf is not None:
        from turnpath_hil.robot_model import load_robot_model  # (numpy: only with a URDF)

        try:
            model = load_robot_model(
                config.urdf,
                wheel_joints=config.wheel_joints,
                max_wheel_speed_rad_s=config.max_wheel_speed_rad_s,
            )
            dt_s = 1.0 / config.control_hz if config.control_hz is not None else ControlParams.dt_s
            params = ControlParams.for_robot(model, cruise_speed_m_s=config.speed_m_s, dt_s=dt_s)
        except TurnpathError as exc:
            print(f"turnpath-hil controller: {exc}", file=sys.stderr)
            return 2
    stop = install_stop_signals()
    try:
        with open_session(bus, stop=stop) as session:
            if params is None:
                robot = fetch_robot(session, keys, stop)
                if robot is None:
                    return 0  # stopped before the simulator answered
                params = params_from(robot, config.speed_m_s, config.control_hz)
                log.info(
                    "robot %s: r = %.4f m, 2a = %.4f m, wheels <= %.2f rad/s",
                    robot.name,
                    robot.wheel_radius_m,
                    robot.wheel_separation_m,
                    robot.max_wheel_speed_rad_s,
                )
            peers = priority_peers(session, keys, pose_source=config.pose_source)
            node = ControllerNode(session, keys, params, pose_source=config.pose_source, peers=peers)
            try:
                if peers is not None:
                    peers.fetch_latched_paths()
                node.fetch_latched_path()
                node.spin(stop)
            finally:
                node.close()
    except Interrupted:
        return 0
    except NodeError as exc:
        print(f"turnpath-hil controller: {exc}", file=sys.stderr)
        return 1
    return 0
