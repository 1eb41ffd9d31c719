"""The controller process: path + odometry in, wheel commands out (``turnpath-hil controller``).

A thin shell around :func:`turnpath_hil.control.control_step`. Every odometry sample is answered
with a wheel command carrying the same tick, which is what the simulator's lockstep mode waits for;
before a path arrives the answer is "stand still". Zenoh callbacks only fill latest-value slots.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
from pathlib import Path

import zenoh

from turnpath_hil.bus import (
    RejectCounter,
    add_bus_arguments,
    bus_config_from_args,
    encode,
    keys_from_args,
    open_session,
)
from turnpath_hil.bus.convert import segments_of
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import ControllerStatus, GroundTruth, Odometry, PathMessage, WheelCommand
from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step
from turnpath_hil.errors import TurnpathError
from turnpath_hil.nodes.common import LatestSlot, declare_publisher, install_stop_signals
from turnpath_hil.robot_model import load_robot_model

__all__ = ["ControllerNode", "add_parser", "run_controller"]

log = logging.getLogger(__name__)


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
    ) -> None:
        self.session = session
        self.keys = keys
        self.params = params
        self.status_every = max(1, status_every)
        self.rejects = RejectCounter("controller")
        self._pose: LatestSlot[Odometry | GroundTruth] = LatestSlot()
        self._path: LatestSlot[PathMessage] = LatestSlot()
        pose_cls = Odometry if pose_source == "odom" else GroundTruth
        pose_key = keys.odom if pose_source == "odom" else keys.ground_truth
        decode_pose = self.rejects.decoder(pose_cls, pose_key)
        decode_path = self.rejects.decoder(PathMessage, keys.path)
        self._subs = [
            session.declare_subscriber(
                pose_key, lambda s: self._pose.offer(decode_pose(s.payload.to_bytes()))
            ),
            session.declare_subscriber(
                keys.path, lambda s: self._path.offer(decode_path(s.payload.to_bytes()))
            ),
        ]
        self._cmd = declare_publisher(session, keys.cmd_wheels, express=True)
        self._status = declare_publisher(session, keys.controller_status, droppable=True)
        self._token = session.liveliness().declare_token(keys.alive_controller)
        self.track: PathTrack | None = None
        self.path_seq = -1
        self.path_status = "none"
        self.state = ControllerState()
        self.ticks = 0

    def fetch_latched_path(self, timeout_s: float = 0.5) -> None:
        """Ask the planner for its current path (it answers queries on the path key)."""
        for reply in self.session.get(self.keys.path, timeout=timeout_s):
            if reply.ok is not None:
                msg = self.rejects.decoder(PathMessage, self.keys.path)(reply.ok.payload.to_bytes())
                if msg is not None:
                    self._path.put(msg)
                return

    def _take_path(self) -> None:
        msg = self._path.take(0.0)
        if msg is None or msg.seq <= self.path_seq:
            return  # follow the newest plan only
        self.path_seq = msg.seq
        self.path_status = msg.status
        self.track = PathTrack.of(segments_of(msg)) if msg.status == "ok" and msg.segments else None
        self.state = ControllerState(speed_m_s=self.state.speed_m_s)
        log.info(
            "new path seq %d (%s, %.3f m, %d segments)", msg.seq, msg.status, msg.length, len(msg.segments)
        )

    def tick(self, pose: Odometry | GroundTruth) -> WheelCommand:
        """Answer one pose sample with one wheel command (and a status every few ticks)."""
        self._take_path()
        out, self.state = control_step(self.state, pose.x, pose.y, pose.yaw, self.track, self.params)
        cmd = WheelCommand(pose.tick, out.left_rad_s, out.right_rad_s)
        self._cmd(encode(cmd))
        self.ticks += 1
        if self.ticks % self.status_every == 0 or out.mode == "done":
            mode = "no_path" if self.path_status == "no_path" else out.mode
            distance = out.distance_to_goal_m if self.track is not None else math.nan
            status = ControllerStatus(
                tick=pose.tick,
                mode=mode,  # type: ignore[arg-type]
                segment_index=out.segment_index,
                cross_track_m=out.cross_track_m,
                heading_error_rad=out.heading_error_rad,
                distance_to_goal_m=distance if math.isfinite(distance) else -1.0,
                path_seq=self.path_seq,
                counters=self.rejects.status_counters(),
            )
            self._status(encode(status))
        return cmd

    def spin(self, stop: threading.Event) -> None:
        while not stop.is_set():
            pose = self._pose.take(0.1)
            if pose is not None:
                self.tick(pose)

    def close(self) -> None:
        self._token.undeclare()
        for sub in self._subs:
            sub.undeclare()


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "controller",
        help="the turning-mode path-following controller process",
        description=__doc__.splitlines()[0],
    )
    add_bus_arguments(p, listen_by_default=False)
    p.add_argument("--urdf", type=Path, default=None, help="robot description (default: the bundled diffbot)")
    p.add_argument(
        "--pose-source",
        choices=("odom", "ground_truth"),
        default="odom",
        help="follow the wheel-odometry pose (default, like a real robot) or the simulator's ground truth",
    )
    p.add_argument("--speed", type=float, default=0.25, help="cruise speed [m/s] (default 0.25)")
    p.add_argument(
        "--control-hz", type=float, default=50.0, help="the simulator's control rate [Hz] (default 50)"
    )
    p.set_defaults(handler=run_controller)
    return p


def run_controller(args: argparse.Namespace) -> int:
    try:
        model = load_robot_model(args.urdf)
        params = ControlParams.for_robot(model, cruise_speed_m_s=args.speed, dt_s=1.0 / args.control_hz)
    except TurnpathError as exc:
        print(f"turnpath-hil controller: {exc}", file=sys.stderr)
        return 2
    stop = install_stop_signals()
    with open_session(bus_config_from_args(args, listen_by_default=False)) as session:
        node = ControllerNode(session, keys_from_args(args), params, pose_source=args.pose_source)
        try:
            node.fetch_latched_path()
            node.spin(stop)
        finally:
            node.close()
    return 0
