"""Differential-drive kinematics of the seed paper §2 (eq. 8-12) and encoder dead reckoning.

Pure numpy-free math so that the controller, the simulator and tests share one definition.
Notation: r is the wheel radius, 2a the wheel separation, v_R = r φ̇_R and v_L = r φ̇_L.

    v = (v_R + v_L) / 2          (eq. 8)
    ẋ = v cos θ,  ẏ = v sin θ    (eq. 9-11)
    θ̇ = (v_R − v_L) / (2a)       (eq. 12, with the seed's typo fixed: 2a, not 2)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "PlanarPose",
    "Twist",
    "integrate_wheel_deltas",
    "twist_to_wheels",
    "wheels_to_twist",
    "wrap_to_pi",
]


@dataclass(frozen=True)
class PlanarPose:
    """A pose in the plane: a robot's position (point P, the wheel axle midpoint) and heading, a
    scenario's start, or where a child frame sits in its parent (a rigid transform). The one pose
    type of the pure core (the body state, odometry, the controller's input); the wire has its own
    flat messages (:class:`turnpath_hil.bus.messages.PoseMsg`, ``Odometry``, ``GroundTruth``), which
    only :mod:`turnpath_hil.bus.convert` maps to and from it.
    """

    x: float  # [m]
    y: float  # [m]
    yaw: float = 0.0  # [rad], counter-clockwise from +x (the engine and odometry keep it in [-pi, pi))

    def compose(self, other: PlanarPose) -> PlanarPose:
        """``self · other``: ``other`` expressed in the parent frame of ``self``.

        >>> PlanarPose(1.0, 0.0, math.pi / 2).compose(PlanarPose(1.0, 0.0, 0.0))
        PlanarPose(x=1.0, y=1.0, yaw=1.5707963267948966)
        """
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return PlanarPose(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_to_pi(self.yaw + other.yaw),
        )

    def inverse(self) -> PlanarPose:
        """The transform back: ``p.compose(p.inverse())`` is the identity (up to rounding)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return PlanarPose(-c * self.x - s * self.y, s * self.x - c * self.y, wrap_to_pi(-self.yaw))


@dataclass(frozen=True)
class Twist:
    """A differential drive's body twist: forward speed along the heading and yaw rate (eq. 8 and
    12), the one twist type of the pure core beside :class:`PlanarPose`.

    >>> Twist(*wheels_to_twist(2.0, 4.0, 0.05, 0.2))
    Twist(v=0.15000000000000002, w=0.5)
    """

    v: float  # [m/s] along the heading
    w: float  # [rad/s] counter-clockwise


def wrap_to_pi(angle: float) -> float:
    """Wrap ``angle`` to [-pi, pi).

    >>> round(wrap_to_pi(3 * math.pi / 2), 6)
    -1.570796
    """
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def wheels_to_twist(
    left_rad_s: float, right_rad_s: float, wheel_radius_m: float, separation_m: float
) -> tuple[float, float]:
    """(v [m/s], w [rad/s]) from wheel speeds, eq. 8 and 12.

    >>> wheels_to_twist(1.0, 1.0, 0.033, 0.16)
    (0.033, 0.0)
    """
    v_left, v_right = wheel_radius_m * left_rad_s, wheel_radius_m * right_rad_s
    return (v_right + v_left) / 2.0, (v_right - v_left) / separation_m


def twist_to_wheels(
    v_m_s: float, w_rad_s: float, wheel_radius_m: float, separation_m: float
) -> tuple[float, float]:
    """(left, right) wheel speeds [rad/s] for a body twist, the inverse of :func:`wheels_to_twist`.

    >>> twist_to_wheels(0.0, 1.0, 0.04, 0.16)
    (-2.0, 2.0)
    """
    half = separation_m / 2.0
    return (v_m_s - w_rad_s * half) / wheel_radius_m, (v_m_s + w_rad_s * half) / wheel_radius_m


def integrate_wheel_deltas(
    pose: PlanarPose, d_left_rad: float, d_right_rad: float, wheel_radius_m: float, separation_m: float
) -> PlanarPose:
    """Dead-reckon ``pose`` over one interval in which the wheels turned by the given angles.

    Integrates eq. 9-12 exactly under the assumption of constant wheel speeds over the interval
    (the robot moves on an arc), so the result does not depend on how the interval was sampled.

    >>> p = integrate_wheel_deltas(PlanarPose(0, 0, 0), 10.0, 10.0, 0.033, 0.16)
    >>> round(p.x, 6), p.y, p.yaw
    (0.33, 0.0, 0.0)
    """
    ds = wheel_radius_m * (d_right_rad + d_left_rad) / 2.0
    dtheta = wheel_radius_m * (d_right_rad - d_left_rad) / separation_m
    if abs(dtheta) < 1e-9:
        # Straight line (second-order term keeps it consistent with the arc formula).
        heading = pose.yaw + dtheta / 2.0
        dx, dy = ds * math.cos(heading), ds * math.sin(heading)
    else:
        radius = ds / dtheta
        dx = radius * (math.sin(pose.yaw + dtheta) - math.sin(pose.yaw))
        dy = -radius * (math.cos(pose.yaw + dtheta) - math.cos(pose.yaw))
    return PlanarPose(pose.x + dx, pose.y + dy, wrap_to_pi(pose.yaw + dtheta))
