"""Planar poses as ROS wants them: stamps, quaternions, ``map -> odom``, paths as pose lists.

Frames (REP-105): ``map`` is our world frame, ``odom`` the frame the wheel odometry integrates in
(it starts at the start pose, so ``map -> odom`` is the identity plus the drift), ``base_link`` the
robot (wheel-axle midpoint, x forward). The simulator knows the truth, so ``map -> odom`` is
computed exactly as ``T_map_base(ground truth) · T_odom_base(odometry)⁻¹``, the correction a
localiser such as AMCL would publish.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from turnpath_hil.kinematics import PlanarPose, wrap_to_pi
from turnpath_hil.planner.path import Segment

__all__ = ["Frames", "Transform", "map_to_odom", "path_poses", "quaternion_of_yaw", "stamp_of"]


@dataclass(frozen=True)
class Frames:
    """The frame ids (REP-105) written into headers and transforms."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"
    scan: str = "base_link"  # our lidar sits on the base, facing along x


@dataclass(frozen=True)
class Transform:
    """One ``geometry_msgs/TransformStamped``: ``child`` sits at ``pose`` in ``parent``."""

    parent: str
    child: str
    pose: PlanarPose
    t: float  # [s] sim time


def map_to_odom(truth: PlanarPose, odom: PlanarPose) -> PlanarPose:
    """The ``map -> odom`` transform that makes ``map -> odom -> base_link`` equal the truth.

    >>> p = map_to_odom(PlanarPose(1.0, 2.0, 0.5), PlanarPose(1.0, 2.0, 0.5))
    >>> round(p.x, 12) + 0.0, round(p.y, 12) + 0.0, p.yaw
    (0.0, 0.0, 0.0)
    """
    return truth.compose(odom.inverse())


def quaternion_of_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about +z.

    >>> quaternion_of_yaw(0.0)
    (0.0, 0.0, 0.0, 1.0)
    """
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def stamp_of(t: float) -> tuple[int, int]:
    """Sim time [s] as ``builtin_interfaces/Time`` (sec, nanosec), nanosec in [0, 1e9).

    >>> stamp_of(0.84), stamp_of(-0.0), stamp_of(1.9999999999)
    ((0, 840000000), (0, 0), (2, 0))
    """
    total_ns = round(t * 1e9)
    return total_ns // 1_000_000_000, total_ns % 1_000_000_000


def path_poses(segments: Sequence[Segment], step_m: float = 0.05) -> tuple[PlanarPose, ...]:
    """A planned path as poses about every ``step_m`` (both ends included), heading along it.

    No segments, no poses (an empty nav_msgs/Path says "no plan").

    >>> from turnpath_hil.planner.path import LineSegment
    >>> [(p.x, p.y) for p in path_poses([LineSegment((0.0, 0.0), (0.1, 0.0))], 0.05)]
    [(0.0, 0.0), (0.05, 0.0), (0.1, 0.0)]
    """
    if step_m <= 0:
        raise ValueError(f"step_m must be > 0, got {step_m}")
    if not segments:
        return ()
    first = segments[0]
    out = [PlanarPose(*first.start_point, wrap_to_pi(first.heading_at(0.0)))]
    for seg in segments:
        n = max(1, math.ceil(seg.length / step_m))
        for k in range(1, n + 1):
            s = seg.length * k / n
            x, y = seg.point_at(s)
            out.append(PlanarPose(x, y, wrap_to_pi(seg.heading_at(s))))
    return tuple(out)
