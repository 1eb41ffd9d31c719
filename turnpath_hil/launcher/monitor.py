"""What the launcher watches on the bus: each robot's traffic (:class:`Monitor`) and the parts'
liveliness tokens (:class:`Tokens`). Callbacks only append under a lock and set ``changed``;
the verdict and metrics are computed from what they hold by :mod:`turnpath_hil.verdict`."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import zenoh

from turnpath_hil.bus import Keys, RejectCounter
from turnpath_hil.bus.messages import (
    ContactEvent,
    ControllerStatus,
    DisturbanceEvent,
    GroundTruth,
    Odometry,
    PathMessage,
    WatchdogEvent,
)

__all__ = ["Monitor", "Tokens"]


class Monitor:
    """One robot's traffic as the launcher sees it; callbacks only append under a lock."""

    def __init__(self, session: zenoh.Session, keys: Keys, changed: threading.Event) -> None:
        self.keys = keys
        self.lock = threading.Lock()
        self.rejects = RejectCounter("launcher")
        self.truth: list[GroundTruth] = []
        self.truth_raw: list[bytes] = []
        self.odom: list[
            Odometry
        ] = []  # judged instead of ground truth when there is none (kept until some comes)
        self.odom_raw: list[bytes] = []
        self.contacts: list[ContactEvent] = []
        self.watchdogs: list[WatchdogEvent] = []
        self.disturbances: list[DisturbanceEvent] = []
        self.status: ControllerStatus | None = None
        self.statuses_done: set[int] = set()  # path seqs the controller said "done" on
        self.path: PathMessage | None = None
        #: every path for the goal, as it arrived, with the robot's latest position then (None:
        #: before any pose: the robot is at its start)
        self.paths: list[tuple[PathMessage, tuple[float, float] | None]] = []
        self.other_goal_paths: dict[int, int] = {}  # goal_seq -> paths seen for that other goal
        self.goal_seq: int | None = None  # the goal whose path counts (None: before the first)
        self.changed = changed
        decode_truth = self.rejects.decoder(GroundTruth, keys.ground_truth)
        decode_odom = self.rejects.decoder(Odometry, keys.odom)

        def on_truth(sample: zenoh.Sample) -> None:
            raw = sample.payload.to_bytes()
            msg = decode_truth(raw)
            if msg is not None:
                with self.lock:
                    self.truth.append(msg)
                    self.truth_raw.append(raw)
                changed.set()

        def on_odom(sample: zenoh.Sample) -> None:
            if self.truth:  # ground truth is judged: its odometry is not needed (nor decoded)
                return
            raw = sample.payload.to_bytes()
            msg = decode_odom(raw)
            if msg is not None:
                with self.lock:
                    self.odom.append(msg)
                    self.odom_raw.append(raw)
                changed.set()

        decoders: dict[str, tuple[type, Callable[[Any], None]]] = {
            keys.contacts: (ContactEvent, self.contacts.append),
            keys.watchdog: (WatchdogEvent, self.watchdogs.append),
            keys.disturbance: (DisturbanceEvent, self.disturbances.append),
            keys.controller_status: (ControllerStatus, self._on_status),
            keys.path: (PathMessage, self._on_path),
        }
        self.subs = [
            session.declare_subscriber(keys.ground_truth, on_truth),
            session.declare_subscriber(keys.odom, on_odom),
        ]
        self.subs += [
            session.declare_subscriber(key, self._handler(key, cls, sink))
            for key, (cls, sink) in decoders.items()
        ]

    def begin(self, goal_seq: int) -> None:
        """From now on the path of goal ``goal_seq`` counts; a monitor that watched an earlier
        scenario forgets what it saw of it (a first one keeps what came before its goal)."""
        with self.lock:
            if self.goal_seq is not None:
                del self.truth[:], self.truth_raw[:], self.contacts[:], self.watchdogs[:]
                del self.odom[:], self.odom_raw[:], self.paths[:]
                del self.disturbances[:]
                self.statuses_done.clear()
                self.other_goal_paths.clear()
                self.status = self.path = None
            self.goal_seq = goal_seq

    def _on_status(self, msg: ControllerStatus) -> None:
        self.status = msg
        if msg.mode == "done":
            self.statuses_done.add(msg.path_seq)

    def _on_path(self, msg: PathMessage) -> None:
        if msg.goal_seq != (self.goal_seq or 1):  # for another goal: kept count of, for the reason
            self.other_goal_paths[msg.goal_seq] = self.other_goal_paths.get(msg.goal_seq, 0) + 1
        else:
            if all(p.seq != msg.seq for p, _ in self.paths):
                pose = self.truth[-1] if self.truth else self.odom[-1] if self.odom else None
                self.paths.append((msg, None if pose is None else (pose.x, pose.y)))
            if self.path is None or msg.seq >= self.path.seq:
                self.path = msg

    def ignored_paths(self) -> str:
        """What the run ignored as paths for another goal, for a reason ("" if none)."""
        with self.lock:
            seen = dict(self.other_goal_paths)
        if not seen:
            return ""
        counts = ", ".join(f"{n} with goal_seq {g}" for g, n in sorted(seen.items()))
        total = sum(seen.values())
        return f"{total} path(s) for another goal ignored ({counts}; the goal's seq is {self.goal_seq or 1})"

    def _handler(self, key: str, cls: type, sink: Callable[[Any], None]) -> Callable[[zenoh.Sample], None]:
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
