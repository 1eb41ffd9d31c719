"""A ROS-2-style node written from rmw_zenoh's design doc with ``zenoh`` and ``struct`` only.

It stands in for a ROS 2 machine in the tests, so it shares no code with the bridge: its CDR is a
hand-written little-endian reader/writer for the few types it needs (alignment counted from the
end of the 4-byte encapsulation header, as Fast-CDR does), its attachments go through Zenoh's own
serializer (``zenoh.ext.z_serialize``, what rmw_zenoh's ``zenoh::ext::Serializer`` writes), its
keys and tokens are spelled out from ``docs/design.md``, and its type hashes are the published
ones. Its session plays the router: a Zenoh peer listening on loopback, which the bridge joins as
a client the way it joins ``rmw_zenohd``.
"""

from __future__ import annotations

import json
import math
import os
import queue
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh
from zenoh.ext import Int64, z_deserialize, z_serialize

# Published RIHS01 hashes (Jazzy), as ROS 2 computes them.
ODOMETRY = (
    "nav_msgs::msg::dds_::Odometry_",
    "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
)
TWIST = (
    "geometry_msgs::msg::dds_::Twist_",
    "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
)
TWIST_STAMPED = (
    "geometry_msgs::msg::dds_::TwistStamped_",
    "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
)
CLOCK = (
    "rosgraph_msgs::msg::dds_::Clock_",
    "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
)
TF = (
    "tf2_msgs::msg::dds_::TFMessage_",
    "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
)
GRID = (
    "nav_msgs::msg::dds_::OccupancyGrid_",
    "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
)


def data_key(topic: str, type_and_hash: tuple[str, str], domain: int = 0) -> str:
    """``<domain>/<topic without leading slash>/<dds type>/<hash>`` (design.md)."""
    return f"{domain}/{topic.strip('/')}/{type_and_hash[0]}/{type_and_hash[1]}"


# ---- CDR, by hand ----------------------------------------------------------------------------


class Reader:
    def __init__(self, data: bytes) -> None:
        assert data[:2] == b"\x00\x01", f"not little-endian plain CDR: {data[:4].hex()}"
        self.body, self.pos = data[4:], 0

    def _take(self, fmt: str) -> Any:
        size = struct.calcsize(fmt)
        self.pos += -self.pos % size  # primitive alignment from the start of the body
        (value,) = struct.unpack_from("<" + fmt, self.body, self.pos)
        self.pos += size
        return value

    def i32(self) -> int:
        return int(self._take("i"))

    def u32(self) -> int:
        return int(self._take("I"))

    def f32(self) -> float:
        return float(self._take("f"))

    def f64(self) -> float:
        return float(self._take("d"))

    def string(self) -> str:
        n = self.u32()
        raw = self.body[self.pos : self.pos + n]
        self.pos += n
        assert raw.endswith(b"\x00")
        return raw[:-1].decode()

    def header(self) -> tuple[float, str]:
        sec, nsec = self.i32(), self.u32()
        return sec + nsec * 1e-9, self.string()

    def done(self) -> bool:
        return self.pos == len(self.body)


class Writer:
    def __init__(self) -> None:
        self.body = bytearray()

    def _put(self, fmt: str, value: Any) -> None:
        size = struct.calcsize(fmt)
        self.body += b"\x00" * (-len(self.body) % size)
        self.body += struct.pack("<" + fmt, value)

    def f64(self, v: float) -> None:
        self._put("d", v)

    def header(self, sec: int, nsec: int, frame: str) -> None:
        self._put("i", sec)
        self._put("I", nsec)
        raw = frame.encode() + b"\x00"
        self._put("I", len(raw))
        self.body += raw

    def bytes(self) -> bytes:
        return b"\x00\x01\x00\x00" + bytes(self.body)


@dataclass(frozen=True)
class Odom:
    t: float
    frame: str
    child: str
    x: float
    y: float
    yaw: float
    v: float
    w: float


def decode_odometry(data: bytes) -> Odom:
    r = Reader(data)
    t, frame = r.header()
    child = r.string()
    x, y, _z = r.f64(), r.f64(), r.f64()
    qx, qy, qz, qw = r.f64(), r.f64(), r.f64(), r.f64()
    for _ in range(36):
        r.f64()
    v, _vy, _vz, _wx, _wy, w = (r.f64() for _ in range(6))
    for _ in range(36):
        r.f64()
    assert r.done(), "trailing bytes after an Odometry"
    assert abs(qx) < 1e-12 and abs(qy) < 1e-12
    return Odom(t, frame, child, x, y, 2.0 * math.atan2(qz, qw), v, w)


def decode_clock(data: bytes) -> float:
    r = Reader(data)
    t = r.i32() + r.u32() * 1e-9
    assert r.done()
    return t


def decode_tf(data: bytes) -> list[tuple[str, str, float, float, float]]:
    """(parent, child, x, y, yaw) of each transform."""
    r = Reader(data)
    out = []
    for _ in range(r.u32()):
        _t, parent = r.header()
        child = r.string()
        x, y, _z = r.f64(), r.f64(), r.f64()
        _qx, _qy, qz, qw = r.f64(), r.f64(), r.f64(), r.f64()
        out.append((parent, child, x, y, 2.0 * math.atan2(qz, qw)))
    assert r.done()
    return out


@dataclass(frozen=True)
class Grid:
    frame: str
    resolution: float
    width: int
    height: int
    origin: tuple[float, float]
    data: bytes

    def at(self, x: float, y: float) -> int:
        col = int((x - self.origin[0]) / self.resolution)
        row = int((y - self.origin[1]) / self.resolution)
        return struct.unpack_from("b", self.data, row * self.width + col)[0]  # type: ignore[no-any-return]


def decode_grid(data: bytes) -> Grid:
    r = Reader(data)
    _t, frame = r.header()
    r.i32(), r.u32()  # map_load_time
    resolution = r.f32()
    width, height = r.u32(), r.u32()
    ox, oy, _oz = r.f64(), r.f64(), r.f64()
    for _ in range(4):
        r.f64()
    n = r.u32()
    cells = r.body[r.pos : r.pos + n]
    r.pos += n
    assert r.done() and n == width * height
    return Grid(frame, resolution, width, height, (ox, oy), bytes(cells))


def encode_twist(v: float, w: float) -> bytes:
    out = Writer()
    for value in (v, 0.0, 0.0, 0.0, 0.0, w):
        out.f64(value)
    return out.bytes()


def encode_twist_stamped(t: float, v: float, w: float) -> bytes:
    out = Writer()
    out.header(int(t), round((t - int(t)) * 1e9) % 1_000_000_000, "base_link")
    for value in (v, 0.0, 0.0, 0.0, 0.0, w):
        out.f64(value)
    return out.bytes()


# ---- the node -------------------------------------------------------------------------------


class RosStyleNode:
    """A ROS 2 node on a Zenoh peer that listens on ``endpoint``: tokens, topics, attachments."""

    def __init__(self, endpoint: str, name: str = "test_driver", domain: int = 0) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
        conf.insert_json5("connect/endpoints", "[]")
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        self.session = zenoh.open(conf)
        self.domain = domain
        self.zid = str(self.session.zid())
        self.gid = os.urandom(16)
        self.seq = 0
        self.tokens: set[str] = set()
        self._tokens_changed = threading.Condition()
        self.samples: dict[str, queue.SimpleQueue[tuple[bytes, bytes | None]]] = {}
        self._subs: list[Any] = [
            self.session.liveliness().declare_subscriber(
                f"@ros2_lv/{domain}/**", self._on_token, history=True
            )
        ]
        head = f"@ros2_lv/{domain}/{self.zid}/0"
        self._own = [
            self.session.liveliness().declare_token(f"{head}/0/NN/%/%/{name}"),
            self.session.liveliness().declare_token(
                f"{head}/1/MS/%/%/{name}/%odom/{ODOMETRY[0]}/{ODOMETRY[1]}/::,10:,:,:,,"
            ),
            self.session.liveliness().declare_token(
                f"{head}/2/MP/%/%/{name}/%cmd_vel/{TWIST[0]}/{TWIST[1]}/::,10:,:,:,,"
            ),
        ]

    def _on_token(self, sample: zenoh.Sample) -> None:
        with self._tokens_changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self.tokens.add(str(sample.key_expr))
            else:
                self.tokens.discard(str(sample.key_expr))
            self._tokens_changed.notify_all()

    def wait_for_token(self, pattern: str, timeout_s: float) -> str | None:
        """The first token containing ``pattern`` (waits on the liveliness callback, no sleeps)."""
        with self._tokens_changed:
            found: list[str] = []

            def seen() -> bool:
                found[:] = [t for t in self.tokens if pattern in t]
                return bool(found)

            self._tokens_changed.wait_for(seen, timeout_s)
            return found[0] if found else None

    def subscribe(self, key: str) -> queue.SimpleQueue[tuple[bytes, bytes | None]]:
        box: queue.SimpleQueue[tuple[bytes, bytes | None]] = queue.SimpleQueue()

        def on_sample(sample: zenoh.Sample) -> None:
            att = sample.attachment
            box.put((sample.payload.to_bytes(), None if att is None else att.to_bytes()))

        self._subs.append(self.session.declare_subscriber(key, on_sample))
        self.samples[key] = box
        return box

    def publish(self, key: str, payload: bytes) -> None:
        """A put as rmw_zenoh's publisher makes it: payload plus (seq, timestamp, GID) attachment."""
        self.seq += 1
        attachment = z_serialize((Int64(self.seq), Int64(time.time_ns()), self.gid))
        self.session.put(key, payload, attachment=attachment)

    def close(self) -> None:
        for item in [*self._own, *self._subs]:
            item.undeclare()
        self.session.close()


def read_attachment(raw: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) through Zenoh's deserializer."""
    seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], zenoh.ZBytes(raw))
    return int(seq), int(stamp), bytes(gid)
