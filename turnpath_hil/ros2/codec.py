"""CDR bytes of the ROS 2 messages the bridge speaks, through ``rosbags`` (the ``ros2`` extra).

Why ``rosbags``: pure Python, no ROS install, and it ships the message definitions of each distro
(its ``Stores.ROS2_JAZZY`` / ``ROS2_KILTED`` / ``ROS2_HUMBLE`` type stores) with a CDR
serializer that writes the 4-byte encapsulation header (``00 01 00 00``: plain CDR, little-endian)
that rmw_zenoh's Fast-CDR expects; it can also compute RIHS01 hashes, which the tests use to
check :mod:`.hashes`. Only this module imports it, and only the bridge imports this module.

Every ``encode_*`` takes our bus types (:mod:`turnpath_hil.bus.messages`) and sim time; decoding
is for ``/cmd_vel`` only, strict: bytes that are not a valid CDR message of the type, or carry a
non-finite number, raise ``ValueError`` with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.ros2.frames import Frames, Transform, quaternion_of_yaw, stamp_of
from turnpath_hil.ros2.grid import GridMap
from turnpath_hil.ros2.hashes import Distro

if TYPE_CHECKING:
    from turnpath_hil.bus.messages import LaserScan, Odometry

__all__ = ["RosCodec"]

_STORES = {"jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED, "humble": Stores.ROS2_HUMBLE}


class RosCodec:
    """Encoders and decoders of one distro's message definitions."""

    def __init__(self, distro: Distro = "jazzy") -> None:
        self.distro = distro
        self._store = get_typestore(_STORES[distro])
        self._t = self._store.types

    # ---- building blocks ------------------------------------------------------------------------

    def _new(self, ros_type: str, **fields: Any) -> Any:
        return self._t[ros_type](**fields)

    def _time(self, t: float) -> Any:
        sec, nanosec = stamp_of(t)
        return self._new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)

    def _header(self, t: float, frame: str) -> Any:
        return self._new("std_msgs/msg/Header", stamp=self._time(t), frame_id=frame)

    def _vec(self, x: float = 0.0, y: float = 0.0, z: float = 0.0, kind: str = "Vector3") -> Any:
        return self._new(f"geometry_msgs/msg/{kind}", x=float(x), y=float(y), z=float(z))

    def _quat(self, yaw: float) -> Any:
        qx, qy, qz, qw = quaternion_of_yaw(yaw)
        return self._new("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw)

    def _pose(self, p: PlanarPose) -> Any:
        return self._new(
            "geometry_msgs/msg/Pose",
            position=self._vec(p.x, p.y, kind="Point"),
            orientation=self._quat(p.yaw),
        )

    def _cdr(self, msg: Any, ros_type: str) -> bytes:
        return bytes(self._store.serialize_cdr(msg, ros_type))

    # ---- what the bridge publishes ----------------------------------------------------------------

    def encode_clock(self, t: float) -> bytes:
        return self._cdr(self._new("rosgraph_msgs/msg/Clock", clock=self._time(t)), "rosgraph_msgs/msg/Clock")

    def encode_odometry(self, odom: Odometry, frames: Frames) -> bytes:
        """Pose in ``odom``, twist in ``base_link`` (forward speed and yaw rate), no covariance."""
        zeros = np.zeros(36, dtype=np.float64)
        msg = self._new(
            "nav_msgs/msg/Odometry",
            header=self._header(odom.t, frames.odom),
            child_frame_id=frames.base,
            pose=self._new(
                "geometry_msgs/msg/PoseWithCovariance",
                pose=self._pose(PlanarPose(odom.x, odom.y, odom.yaw)),
                covariance=zeros,
            ),
            twist=self._new(
                "geometry_msgs/msg/TwistWithCovariance",
                twist=self._new(
                    "geometry_msgs/msg/Twist", linear=self._vec(odom.v_m_s), angular=self._vec(z=odom.w_rad_s)
                ),
                covariance=zeros.copy(),
            ),
        )
        return self._cdr(msg, "nav_msgs/msg/Odometry")

    def encode_tf(self, transforms: Sequence[Transform]) -> bytes:
        stamped = [
            self._new(
                "geometry_msgs/msg/TransformStamped",
                header=self._header(tr.t, tr.parent),
                child_frame_id=tr.child,
                transform=self._new(
                    "geometry_msgs/msg/Transform",
                    translation=self._vec(tr.pose.x, tr.pose.y),
                    rotation=self._quat(tr.pose.yaw),
                ),
            )
            for tr in transforms
        ]
        return self._cdr(self._new("tf2_msgs/msg/TFMessage", transforms=stamped), "tf2_msgs/msg/TFMessage")

    def encode_scan(self, scan: LaserScan, frames: Frames) -> bytes:
        n = len(scan.ranges)
        msg = self._new(
            "sensor_msgs/msg/LaserScan",
            header=self._header(scan.t, frames.scan),
            angle_min=float(scan.angle_min),
            angle_max=float(scan.angle_min + scan.angle_increment * max(n - 1, 0)),
            angle_increment=float(scan.angle_increment),
            time_increment=0.0,  # every ray is cast at the same instant
            scan_time=0.0,
            range_min=0.0,
            range_max=float(scan.range_max),
            ranges=np.asarray(scan.ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )
        return self._cdr(msg, "sensor_msgs/msg/LaserScan")

    def encode_path(self, poses: Sequence[PlanarPose], t: float, frames: Frames) -> bytes:
        stamped = [
            self._new("geometry_msgs/msg/PoseStamped", header=self._header(t, frames.map), pose=self._pose(p))
            for p in poses
        ]
        return self._cdr(
            self._new("nav_msgs/msg/Path", header=self._header(t, frames.map), poses=stamped),
            "nav_msgs/msg/Path",
        )

    def encode_grid(self, grid: GridMap, t: float, frames: Frames) -> bytes:
        info = self._new(
            "nav_msgs/msg/MapMetaData",
            map_load_time=self._time(t),
            resolution=float(grid.resolution_m),
            width=grid.width,
            height=grid.height,
            origin=self._pose(PlanarPose(grid.origin_x, grid.origin_y, 0.0)),
        )
        msg = self._new(
            "nav_msgs/msg/OccupancyGrid",
            header=self._header(t, frames.map),
            info=info,
            data=np.frombuffer(grid.data, dtype=np.int8),
        )
        return self._cdr(msg, "nav_msgs/msg/OccupancyGrid")

    # ---- what the bridge takes ---------------------------------------------------------------------

    def _decode(self, data: bytes, ros_type: str) -> Any:
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError(f"not a CDR payload (encapsulation header {data[:4].hex() or 'missing'})")
        try:
            return self._store.deserialize_cdr(data, ros_type)
        except Exception as exc:  # rosbags raises assorted errors for short or garbled data
            raise ValueError(f"not a valid {ros_type}: {exc}") from None

    def decode_twist(self, data: bytes) -> tuple[float, float]:
        """(v [m/s] forward, ω [rad/s] counter-clockwise) of a ``geometry_msgs/Twist``."""
        return _planar(self._decode(data, "geometry_msgs/msg/Twist"))

    def decode_twist_stamped(self, data: bytes) -> tuple[float, float]:
        """The same for ``geometry_msgs/TwistStamped`` (Nav2 since Jazzy); the stamp is not used."""
        return _planar(self._decode(data, "geometry_msgs/msg/TwistStamped").twist)


def _planar(twist: Any) -> tuple[float, float]:
    v, w = float(twist.linear.x), float(twist.angular.z)
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"twist is not finite: linear.x = {v}, angular.z = {w}")
    return v, w
