"""The controller's view of the robots before its own under ``coordination: priority``.

A thin shell around :class:`turnpath_hil.control.priority.PriorityGate`: it learns the mode and
the order from the world service (WorldMessage ``coordination`` and ``robots``), subscribes to
each earlier robot's path parts (``P/i/path/part/*``) and odometry (``P/i/odom``, or its ground
truth when the controller follows ground truth), and answers :meth:`PriorityPeers.hold` for a
tick from the latest pose of each earlier robot *before* that tick. Callbacks only store; the
controller's tick calls :meth:`~PriorityPeers.hold`.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable

import zenoh

from turnpath_hil.bus import RejectCounter
from turnpath_hil.bus.convert import segments_of
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import GroundTruth, Odometry, PathPart, WorldMessage
from turnpath_hil.bus.paging import PathAssembler
from turnpath_hil.control import PathTrack
from turnpath_hil.control.priority import PriorityGate
from turnpath_hil.errors import MessageError
from turnpath_hil.nodes.common import ServiceError, call_service

__all__ = ["PriorityPeers", "priority_peers"]

log = logging.getLogger(__name__)

#: Poses kept per earlier robot: the one before the current tick is among the last few.
_KEPT_POSES = 8


def priority_peers(
    session: zenoh.Session, keys: Keys, *, pose_source: str = "odom", timeout_s: float = 5.0
) -> PriorityPeers | None:
    """The earlier robots' view when the world says ``coordination: priority`` and some robot comes
    before ``keys.robot`` in its ``robots``; None otherwise (or when no world service answers)."""
    decode_world = RejectCounter("controller").decoder(WorldMessage, keys.sim_service("world"))
    try:
        raw = call_service(session, keys.sim_service("world"), timeout_s=timeout_s)
    except ServiceError as exc:
        log.warning("world service: %s: no coordination", exc)
        return None
    world = decode_world(raw) if raw is not None else None
    if world is None:
        log.info("no world from %s: no coordination", keys.sim_service("world"))
        return None
    names = [r.name for r in world.robots]
    if world.coordination != "priority" or keys.robot not in names or names.index(keys.robot) == 0:
        return None
    peers = PriorityPeers(session, keys, world, pose_source=pose_source)
    log.info("coordination: priority, yielding to %s", ", ".join(names[: names.index(keys.robot)]))
    return peers


class PriorityPeers:
    """Paths and poses of the robots before this one (in the world's ``robots``), and the gate."""

    def __init__(self, session: zenoh.Session, keys: Keys, world: WorldMessage, *, pose_source: str) -> None:
        names = [r.name for r in world.robots]
        before = world.robots[: names.index(keys.robot)]
        self.session = session
        self.names = [r.name for r in before]
        self.on_ready: Callable[[], None] | None = None  # called once every earlier path is in
        self.rejects = RejectCounter("controller")
        self._lock = threading.Lock()
        self._gate = PriorityGate(2.0 * world.safety_radius, len(before))
        self._starts = [(r.start.x, r.start.y) for r in before]
        self._poses: list[deque[tuple[int, float, float]]] = [deque(maxlen=_KEPT_POSES) for _ in before]
        self._paths = [-1] * len(before)  # seq of the path each earlier robot is known by (-1: none)
        self._assemblers = [PathAssembler() for _ in before]
        self._part_keys = [keys.for_robot(n).path_parts for n in self.names]
        pose_cls: type[Odometry | GroundTruth] = Odometry if pose_source == "odom" else GroundTruth
        self._subs = []
        for index, name in enumerate(self.names):
            k = keys.for_robot(name)
            pose_key = k.odom if pose_source == "odom" else k.ground_truth
            decode_pose = self.rejects.decoder(pose_cls, pose_key)
            decode_part = self.rejects.decoder(PathPart, k.path_parts)

            def on_pose(sample: zenoh.Sample, i: int = index, dec: Callable = decode_pose) -> None:
                pose = dec(sample.payload.to_bytes())
                if pose is not None:
                    with self._lock:
                        self._poses[i].append((pose.tick, pose.x, pose.y))

            def on_part(sample: zenoh.Sample, i: int = index, dec: Callable = decode_part) -> None:
                self._offer_part(i, dec(sample.payload.to_bytes()))

            self._subs.append(session.declare_subscriber(pose_key, on_pose))
            self._subs.append(session.declare_subscriber(k.path_parts, on_part))
        self._decode_parts = [self.rejects.decoder(PathPart, key) for key in self._part_keys]

    def fetch_latched_paths(self, timeout_s: float = 0.5) -> None:
        """Ask each earlier robot's planner for its current path (published before we listened)."""
        for index, key in enumerate(self._part_keys):
            for reply in self.session.get(key, timeout=timeout_s):
                if reply.ok is not None:
                    self._offer_part(index, self._decode_parts[index](reply.ok.payload.to_bytes()))

    def _offer_part(self, index: int, part: PathPart | None) -> None:
        if part is None:
            return
        with self._lock:
            was_ready = self.ready
            try:
                done = self._assemblers[index].offer(part)
            except MessageError as exc:
                self.rejects.add(self._part_keys[index], exc.reason, exc.detail)
                return
            if done is None or done.seq <= self._paths[index]:
                return
            self._paths[index] = done.seq
            track = PathTrack.of(segments_of(done)) if done.status == "ok" and done.segments else None
            self._gate.set_other(index, track)
            now_ready = self.ready
        log.info("path seq %d of %s (%s)", done.seq, self.names[index], done.status)
        if now_ready and not was_ready and self.on_ready is not None:
            self.on_ready()

    @property
    def ready(self) -> bool:
        """Every earlier robot's path (or its no_path) is in."""
        return all(seq >= 0 for seq in self._paths)

    def set_own(self, track: PathTrack | None) -> None:
        with self._lock:
            self._gate.set_own(track)

    def hold(self, tick: int, x: float, y: float, hint: int) -> int | None:
        """The index of the earlier robot this one yields to at ``tick`` (None: go)."""
        with self._lock:
            before = [self._before(i, tick) for i in range(len(self.names))]
            return self._gate.hold(x, y, hint, before)

    def _before(self, index: int, tick: int) -> tuple[float, float]:
        """The robot's latest pose before ``tick``; its start when it has none."""
        earlier = [p for p in self._poses[index] if p[0] < tick]
        if not earlier and tick > 0 and self._poses[index]:  # (only if one tick's pose got lost)
            earlier = [min(self._poses[index])]
        if earlier:
            _, x, y = max(earlier)
            return (x, y)
        return self._starts[index]

    def reset(self) -> None:
        """A run ended: forget the earlier robots' poses (the next run's ticks start at 0 again);
        their paths stay until newer ones come."""
        with self._lock:
            for poses in self._poses:
                poses.clear()

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
