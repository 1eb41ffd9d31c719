"""The ROS 2 bridge process (``turnpath-hil ros2``): our bus on one side, rmw_zenoh on the other.

Thin shell around :mod:`turnpath_hil.ros2`: two Zenoh sessions (our bus, and a client session to
the ROS router, ``rmw_zenohd`` on ``tcp/127.0.0.1:7447`` by default), callbacks that only enqueue
raw bytes on one inbox, and a loop that turns each item into CDR puts (with rmw_zenoh's
attachment) or into the lockstep answer. Topics, timing and what was verified: ``docs/ros2.md``.
"""

from __future__ import annotations

import collections
import logging
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh
import zenoh.ext

from turnpath_hil.bus import DEFAULT_ENDPOINT, BusConfig, RejectCounter, encode, open_session
from turnpath_hil.bus.convert import segments_of, world_of
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import (
    Clock,
    GroundTruth,
    LaserScan,
    Odometry,
    PathMessage,
    TwistCommand,
    WorldMessage,
)
from turnpath_hil.errors import Interrupted, NodeError
from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.nodes.common import declare_publisher, install_stop_signals
from turnpath_hil.ros2.attachment import Attachment, gid_of_token
from turnpath_hil.ros2.bridge import (
    BridgeConfig,
    CommandSlot,
    Endpoint,
    Pacer,
    accept_cmd_vel,
    endpoints,
)
from turnpath_hil.ros2.frames import Frames, Transform, map_to_odom, path_poses
from turnpath_hil.ros2.graph import NodeInfo
from turnpath_hil.ros2.grid import rasterise

__all__ = ["Ros2Bridge", "Ros2NodeConfig", "main"]

log = logging.getLogger(__name__)
WORLD_RETRY_S = 2.0  # [s] wall, between asks of the world service until it answers


class _RosPublisher:
    """One ROS 2 publisher: its Zenoh publisher, its token and GID, and its sequence numbers."""

    def __init__(self, session: zenoh.Session, node: NodeInfo, ep: Endpoint) -> None:
        token = node.endpoint_token(ep.kind, ep.entity_id, ep.topic, ep.ros_type, ep.type_hash, ep.qos)
        self.gid = gid_of_token(token)
        self.seq = 0
        self._cache_query: Any = None
        self._latest: collections.deque[tuple[bytes, bytes]] = collections.deque(maxlen=ep.qos.depth)
        if ep.qos.durability == "transient_local":
            # As rmw_zenoh's TRANSIENT_LOCAL publisher: an advanced publisher with a cache of
            # `depth` samples that late joiners' advanced subscribers query, detectable, with
            # sporadic heartbeats for miss detection (500 ms, rmw_publisher_data.cpp).
            self._pub: Any = zenoh.ext.declare_advanced_publisher(
                session,
                ep.key,
                cache=zenoh.ext.CacheConfig(max_samples=ep.qos.depth),
                publisher_detection=True,
                # ignore: zenoh's stub marks `heartbeat` required; at runtime it defaults to None (off)
                sample_miss_detection=zenoh.ext.MissDetectionConfig(sporadic_heartbeat=0.5),  # type: ignore[call-arg]
            )
            # And as the releases before the advanced publisher (Jazzy 0.2.0-0.2.1, Humble
            # 0.1.0-0.1.1): a PublicationCache with the session's zid as queryable prefix, which
            # their querying subscribers ask on `*/<key>` (then `<zid>/<key>`), accepting replies
            # on any key; the reply carries the original key and attachment.
            key = ep.key

            def on_query(query: zenoh.Query) -> None:
                with query:  # finalised on exit (a finaliser left to the GC can hang the session)
                    for payload, attachment in list(self._latest):  # a copy: the owner may put meanwhile
                        query.reply(key, payload, attachment=attachment)

            self._cache_query = session.declare_queryable(f"{node.zid}/{ep.key}", on_query, complete=True)
        else:
            self._pub = session.declare_publisher(ep.key, reliability=zenoh.Reliability.RELIABLE)
        self.token = session.liveliness().declare_token(token)

    def put(self, payload: bytes) -> None:
        self.seq += 1
        attachment = Attachment(self.seq, time.time_ns(), self.gid).encode()
        if self._cache_query is not None:
            self._latest.append((payload, attachment))
        self._pub.put(payload, attachment=attachment)

    def close(self) -> None:
        self.token.undeclare()
        if self._cache_query is not None:
            self._cache_query.undeclare()
        self._pub.undeclare()


class Ros2Bridge:
    """Owns both sides' declarations; :meth:`spin` runs until ``stop`` is set."""

    def __init__(
        self, bus: zenoh.Session, ros: zenoh.Session, keys: Keys, config: BridgeConfig, codec: Any
    ) -> None:
        self.bus, self.ros, self.keys, self.config, self.codec = bus, ros, keys, config, codec
        self.frames: Frames = config.frames
        self.rejects = RejectCounter("ros2 bridge")
        self.inbox: queue.SimpleQueue[tuple[str, bytes, bytes | None]] = queue.SimpleQueue()
        self.node = NodeInfo(config.domain_id, str(ros.zid()), config.node_name, config.namespace)
        self._node_token = ros.liveliness().declare_token(self.node.node_token())
        eps = endpoints(config)
        self.pubs = {ep.role: _RosPublisher(ros, self.node, ep) for ep in eps if ep.kind == "MP"}
        self._subs: list[Any] = []
        self._sub_tokens: list[Any] = []
        for ep in eps:
            if ep.kind == "MS":
                self._subs.append(ros.declare_subscriber(ep.any_hash_key, self._enqueue(ep.role, ep.key)))
                token = self.node.endpoint_token(
                    "MS", ep.entity_id, ep.topic, ep.ros_type, ep.type_hash, ep.qos
                )
                self._sub_tokens.append(ros.liveliness().declare_token(token))
        for role, key in (
            ("odom", keys.odom),
            ("ground_truth", keys.ground_truth),
            ("clock", keys.clock),
            ("scan", keys.scan),
            ("path", keys.path),
        ):
            self._subs.append(bus.declare_subscriber(key, self._enqueue(role, key)))
        self._cmd = declare_publisher(bus, keys.cmd_twist, express=True)
        self.decoders: dict[str, Callable[[bytes], Any]] = {
            "odom": self.rejects.decoder(Odometry, keys.odom),
            "ground_truth": self.rejects.decoder(GroundTruth, keys.ground_truth),
            "clock": self.rejects.decoder(Clock, keys.clock),
            "scan": self.rejects.decoder(LaserScan, keys.scan),
            "path": self.rejects.decoder(PathMessage, keys.path),
            "world": self.rejects.decoder(WorldMessage, keys.sim_service("world")),
        }
        self.slot = CommandSlot(config.cmd_vel_timeout_s)
        self.pacer = Pacer(config.rtf)
        self.odom: Odometry | None = None
        self.pending: tuple[int, float, float] | None = None  # (tick, t, wall time due)
        self.has_map = False
        self.answered = 0
        self._ask_world_at = 0.0
        # Last: the controller token says "ticks are answered from here on" (run starts the clock on it).
        bus.get(keys.path, self._enqueue_reply("path"), timeout=1.0)
        self._alive = bus.liveliness().declare_token(keys.alive_controller)

    # ---- callbacks: enqueue only ---------------------------------------------------------------

    def _enqueue(self, role: str, key: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            att = sample.attachment
            self.inbox.put((role, sample.payload.to_bytes(), None if att is None else att.to_bytes()))

        return on_sample

    def _enqueue_reply(self, role: str) -> Callable[[zenoh.Reply], None]:
        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                self.inbox.put((role, reply.ok.payload.to_bytes(), None))

        return on_reply

    # ---- the loop ------------------------------------------------------------------------------

    def spin(self, stop: threading.Event) -> None:
        while not stop.is_set():
            now = time.monotonic()
            if not self.has_map and now >= self._ask_world_at:
                self._ask_world_at = now + WORLD_RETRY_S
                self.bus.get(self.keys.sim_service("world"), self._enqueue_reply("world"), timeout=1.0)
            if self.pending is not None and now >= self.pending[2]:
                self._answer()
                continue
            wait = 0.05 if self.pending is None else min(0.05, self.pending[2] - now)
            try:
                role, payload, att = self.inbox.get(timeout=max(wait, 0.0))
            except queue.Empty:
                continue
            self.handle(role, payload, att)

    def _answer(self) -> None:
        assert self.pending is not None
        tick, t, _ = self.pending
        self.pending = None
        self._cmd(encode(TwistCommand(tick, *self.slot.answer(t))))
        self.answered += 1

    def handle(self, role: str, payload: bytes, att: bytes | None) -> None:
        """One inbox item: a bus message to publish on ROS, or a ``/cmd_vel`` to hold."""
        if role.startswith("cmd_vel_"):
            self._take_cmd_vel(role, payload, att)
            return
        msg = self.decoders[role](payload)
        if msg is None:
            return
        if role == "odom":
            if self.pending is not None:
                self._answer()  # a newer tick came before this one was due (realtime sim): answer now
            self.odom = msg
            self.pubs["odom"].put(self.codec.encode_odometry(msg, self.frames))
            base = Transform(self.frames.odom, self.frames.base, PlanarPose(msg.x, msg.y, msg.yaw), msg.t)
            self.pubs["tf"].put(self.codec.encode_tf([base]))
            self.pending = (msg.tick, msg.t, self.pacer.due(msg.t, time.monotonic()))
        elif role == "ground_truth":
            if self.odom is not None and self.odom.tick == msg.tick:
                fix = map_to_odom(
                    PlanarPose(msg.x, msg.y, msg.yaw), PlanarPose(self.odom.x, self.odom.y, self.odom.yaw)
                )
                self.pubs["tf"].put(
                    self.codec.encode_tf([Transform(self.frames.map, self.frames.odom, fix, msg.t)])
                )
        elif role == "clock":
            self.pubs["clock"].put(self.codec.encode_clock(msg.t))
        elif role == "scan":
            self.pubs["scan"].put(self.codec.encode_scan(msg, self.frames))
        elif role == "path":
            t = self.odom.t if self.odom is not None else 0.0
            self.pubs["plan"].put(
                self.codec.encode_path(
                    path_poses(segments_of(msg) if msg.status == "ok" else (), self.config.path_step_m),
                    t,
                    self.frames,
                )
            )
        elif role == "world" and not self.has_map:
            try:
                grid = rasterise(world_of(msg), self.config.map_resolution_m)
            except ValueError as exc:
                self.rejects.add(self.keys.sim_service("world"), "bad_value", str(exc))
                self.has_map = True  # asking again gives the same world
                return
            self.pubs["map"].put(self.codec.encode_grid(grid, self.odom.t if self.odom else 0.0, self.frames))
            self.has_map = True
            log.info("map: %d x %d cells of %.3f m", grid.width, grid.height, grid.resolution_m)

    def _take_cmd_vel(self, role: str, payload: bytes, att: bytes | None) -> None:
        decode = self.codec.decode_twist if role == "cmd_vel_twist" else self.codec.decode_twist_stamped
        got = accept_cmd_vel(payload, att, decode)
        if isinstance(got, str):
            self.rejects.add(f"ros:{role}", got, "dropped, as rmw_zenoh would")
            return
        self.slot.offer(*got, t=self.odom.t if self.odom is not None else 0.0)

    def close(self) -> None:
        self._alive.undeclare()
        for sub in self._subs:
            sub.undeclare()
        for token in self._sub_tokens:
            token.undeclare()
        for pub in self.pubs.values():
            pub.close()
        self._node_token.undeclare()


def _client_of_the_default_endpoint() -> BusConfig:
    return BusConfig(connect=(DEFAULT_ENDPOINT,))


@dataclass(frozen=True)
class Ros2NodeConfig:
    """What ``turnpath-hil ros2`` is told (:mod:`turnpath_hil.commands.ros2` builds it): the
    bridge's own settings, our bus and the ROS side's Zenoh session (a client of ``rmw_zenohd``)."""

    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    keys: Keys = field(default_factory=Keys)  # our prefix and the robot bridged
    bus: BusConfig = field(default_factory=_client_of_the_default_endpoint)
    ros: BusConfig = field(default_factory=_client_of_the_default_endpoint)


def main(config: Ros2NodeConfig) -> int:
    """Bridge until a signal: 0 then, 1 when a session failed. Needs the ``ros2`` extra (the
    command says so before it gets here)."""
    from turnpath_hil.ros2.codec import RosCodec

    codec = RosCodec(config.bridge.distro)
    stop = install_stop_signals()
    try:
        with open_session(config.bus, stop=stop) as bus, open_session(config.ros, stop=stop) as ros:
            bridge = Ros2Bridge(bus, ros, config.keys, config.bridge, codec)
            try:
                bridge.spin(stop)
            finally:
                bridge.close()
    except Interrupted:
        return 0
    except NodeError as exc:
        print(f"turnpath-hil ros2: {exc}", file=sys.stderr)
        return 1
    return 0
