"""CDR bytes of the bridge's messages against byte strings written out by hand (plain CDR,
little-endian, 4-byte encapsulation header, primitives aligned to their size from the body start)."""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest

from turnpath_hil.bus.messages import LaserScan, Odometry
from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.ros2.codec import RosCodec
from turnpath_hil.ros2.frames import Frames, Transform
from turnpath_hil.ros2.grid import GridMap

HEAD = b"\x00\x01\x00\x00"


def cdr_string(text: str) -> bytes:
    raw = text.encode() + b"\x00"
    return struct.pack("<I", len(raw)) + raw


@pytest.fixture(scope="module")
def codec() -> RosCodec:
    return RosCodec("jazzy")


def test_clock(codec: RosCodec) -> None:
    assert codec.encode_clock(1.5).hex() == "00010000010000000065cd1d"  # sec 1, nanosec 5e8


def test_odometry(codec: RosCodec) -> None:
    odom = Odometry(
        tick=42, t=0.84, x=0.61, y=0.72, yaw=1.1071, v_m_s=0.25, w_rad_s=-0.5, left_rad_s=7.0, right_rad_s=8.0
    )
    body = struct.pack("<iI", 0, 840_000_000) + cdr_string("odom")  # 17 bytes
    body += b"\x00" * 3 + cdr_string("base_link")  # string length aligned to 4: 20..34
    body += b"\x00" * 6  # doubles aligned to 8: 40
    half = odom.yaw / 2
    body += struct.pack("<3d", 0.61, 0.72, 0.0) + struct.pack("<4d", 0.0, 0.0, math.sin(half), math.cos(half))
    body += struct.pack("<36d", *[0.0] * 36)
    body += struct.pack("<6d", 0.25, 0.0, 0.0, 0.0, 0.0, -0.5) + struct.pack("<36d", *[0.0] * 36)
    assert codec.encode_odometry(odom, Frames()) == HEAD + body


def test_tf_with_two_transforms(codec: RosCodec) -> None:
    a = Transform("odom", "base_link", PlanarPose(1.0, 2.0, 0.0), 2.0)
    b = Transform("map", "odom", PlanarPose(-0.5, 0.25, math.pi), 2.0)
    body = struct.pack("<I", 2)
    body += struct.pack("<iI", 2, 0) + cdr_string("odom") + b"\x00" * 3 + cdr_string("base_link")  # 4..38
    body += b"\x00" * 2 + struct.pack("<3d", 1.0, 2.0, 0.0) + struct.pack("<4d", 0.0, 0.0, 0.0, 1.0)  # 40..96
    body += struct.pack("<iI", 2, 0) + cdr_string("map") + cdr_string("odom")  # 96..121
    body += b"\x00" * 7 + struct.pack("<3d", -0.5, 0.25, 0.0)  # 128
    body += struct.pack("<4d", 0.0, 0.0, math.sin(math.pi / 2), math.cos(math.pi / 2))
    assert codec.encode_tf([a, b]) == HEAD + body


def test_laser_scan(codec: RosCodec) -> None:
    scan = LaserScan(
        tick=40, t=0.8, angle_min=-1.5, angle_increment=1.0, range_max=8.0, ranges=(0.5, 3.0, 8.0, 1.25)
    )
    body = struct.pack("<iI", 0, 800_000_000) + cdr_string("base_link") + b"\x00" * 2  # 24
    body += struct.pack("<7f", -1.5, 1.5, 1.0, 0.0, 0.0, 0.0, 8.0)  # angle_max = min + 3 * increment
    body += struct.pack("<I4f", 4, 0.5, 3.0, 8.0, 1.25) + struct.pack("<I", 0)  # no intensities
    assert codec.encode_scan(scan, Frames()) == HEAD + body


def test_path(codec: RosCodec) -> None:
    poses = (PlanarPose(0.0, 0.0, 0.0), PlanarPose(1.0, 0.0, 0.0))
    body = struct.pack("<iI", 3, 0) + cdr_string("map") + struct.pack("<I", 2)  # 20
    body += struct.pack("<iI", 3, 0) + cdr_string("map") + b"\x00" * 4  # 40
    body += struct.pack("<7d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # 96
    body += struct.pack("<iI", 3, 0) + cdr_string("map")  # 112
    body += struct.pack("<7d", 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert codec.encode_path(poses, 3.0, Frames()) == HEAD + body


def test_occupancy_grid(codec: RosCodec) -> None:
    grid = GridMap(0.5, 2, 3, -1.0, 2.0, bytes([0, 100, 0, 0, 100, 100]))
    body = struct.pack("<iI", 0, 0) + cdr_string("map")  # 16
    body += struct.pack("<iIfII", 0, 0, 0.5, 2, 3)  # map_load_time, resolution (float32), width, height: 36
    body += b"\x00" * 4 + struct.pack("<7d", -1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # origin: 40..96
    body += struct.pack("<I", 6) + bytes([0, 100, 0, 0, 100, 100])
    assert codec.encode_grid(grid, 0.0, Frames()) == HEAD + body


def test_twist_and_twist_stamped_decode(codec: RosCodec) -> None:
    twist = HEAD + struct.pack("<6d", 0.2, 0.0, 0.0, 0.0, 0.0, -0.4)
    assert codec.decode_twist(twist) == (0.2, -0.4)
    stamped = HEAD + struct.pack("<iI", 3, 0) + cdr_string("base_link") + b"\x00" * 2
    stamped += struct.pack("<6d", 0.1, 0.0, 0.0, 0.0, 0.0, 0.3)
    assert codec.decode_twist_stamped(stamped) == (0.1, 0.3)


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"", "not a CDR payload (encapsulation header missing)"),
        (b"\x00\x07\x00\x00" + bytes(48), "not a CDR payload (encapsulation header 00070000)"),
        (HEAD + bytes(20), "not a valid geometry_msgs/msg/Twist"),
        (HEAD + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0), "twist is not finite: linear.x = nan"),
    ],
    ids=["empty", "xcdr2_or_garbage", "short", "nan"],
)
def test_bad_twists_are_refused_with_a_reason(codec: RosCodec, payload: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        codec.decode_twist(payload)


@pytest.mark.parametrize("distro", ["jazzy", "kilted", "humble"])
def test_every_distro_encodes_these_types_alike(distro: str) -> None:
    ref, other = RosCodec("jazzy"), RosCodec(distro)  # type: ignore[arg-type]
    scan = LaserScan(1, 0.02, 0.0, 0.1, 5.0, tuple(np.linspace(0.1, 5.0, 7)))
    assert other.encode_scan(scan, Frames()) == ref.encode_scan(scan, Frames())
    assert other.encode_clock(12.25) == ref.encode_clock(12.25)
