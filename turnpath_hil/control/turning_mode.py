"""The paper's turning-mode control as a pure function: ``control_step(state, pose, track, params)``.

Straight legs are driven in *line mode*, turning points entered in *arc mode* along the danger
circle. In both, the angular rate is curvature feed-forward plus feedback on cross-track and
heading error (a linearised unicycle path-following law)::

    ω = v κ cos(e_ψ) / (1 − κ e) − k_ψ e_ψ − k_e v e

which gives ë + k_ψ ė + k_e v² e = 0 near the path: with the defaults (k_e = 64 /m², k_ψ = 3.6 /s)
the cross-track error settles with ω_n = 2 rad/s and ζ = 0.9 at 0.25 m/s. Speed is the least of
the cruise speed, the wheel limit on the current and coming arcs (both wheels under the motor
limit: v (1 + a|κ|) ≤ r φ̇_max), a lateral-acceleration limit, a braking profile to every arc and
to the goal, and the acceleration limit. Wheel speeds come from the kinematics of §2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from turnpath_hil.control.tracking import PathTrack, project
from turnpath_hil.kinematics import PlanarPose, twist_to_wheels, wrap_to_pi
from turnpath_hil.planner.path import ArcSegment

if TYPE_CHECKING:  # (the robot model loads numpy; the control law does not need it)
    from turnpath_hil.robot_model import RobotModel

__all__ = ["ControlOutput", "ControlParams", "ControllerState", "Mode", "control_step"]

Mode = Literal["idle", "align", "line", "arc", "done"]


@dataclass(frozen=True)
class ControlParams:
    """Gains and limits; the robot geometry comes from the URDF via :meth:`for_robot`."""

    wheel_radius_m: float
    wheel_separation_m: float
    max_wheel_speed_rad_s: float
    dt_s: float = 0.02  # [s] control period (for the acceleration limit)
    cruise_speed_m_s: float = 0.25
    max_accel_m_s2: float = 0.5
    max_decel_m_s2: float = 0.4
    max_lateral_accel_m_s2: float = 0.6
    wheel_margin: float = 0.9  # use at most this share of the motor's top speed
    k_cross: float = 64.0  # [1/m²]
    k_heading: float = 3.6  # [1/s]
    curvature_preview_s: float = (
        0.05  # [s] feed-forward curvature this far ahead (the wheel ramp takes ~0.1 s)
    )
    align_enter_rad: float = 0.5  # turn on the spot first when the heading error exceeds this
    align_exit_rad: float = 0.03
    align_gain: float = 4.0  # [1/s]
    max_turn_rate_rad_s: float = 2.5
    # Wheel set-points change by at most this much per second: a step in wheel speed makes the
    # tyres slip (the motors out-torque the traction), and slip is what wheel odometry cannot see.
    max_wheel_accel_rad_s2: float = 25.0
    goal_tolerance_m: float = 0.005
    min_speed_m_s: float = 0.01  # creep speed so the braking profile reaches the goal

    @classmethod
    def for_motors(
        cls,
        *,
        wheel_radius_m: float,
        wheel_separation_m: float,
        max_wheel_speed_rad_s: float,
        max_wheel_accel_rad_s2: float,
        control_hz: float,
        cruise_speed_m_s: float,
    ) -> ControlParams:
        """For the robot a simulator drives (what its robot service says): the wheel ramp never
        faster than the motors' own acceleration limit (0 = unlimited), one tick per control period."""
        accel = cls.max_wheel_accel_rad_s2
        if max_wheel_accel_rad_s2 > 0:
            accel = min(accel, max_wheel_accel_rad_s2)
        return cls(
            wheel_radius_m=wheel_radius_m,
            wheel_separation_m=wheel_separation_m,
            max_wheel_speed_rad_s=max_wheel_speed_rad_s,
            cruise_speed_m_s=cruise_speed_m_s,
            dt_s=1.0 / control_hz,
            max_wheel_accel_rad_s2=accel,
        )

    @classmethod
    def for_robot(cls, model: RobotModel, **overrides: float) -> ControlParams:
        return cls(
            wheel_radius_m=model.wheel_radius_m,
            wheel_separation_m=model.wheel_separation_m,
            max_wheel_speed_rad_s=model.max_wheel_speed_rad_s,
            **overrides,
        )

    def arc_speed(self, curvature: float) -> float:
        """Top speed [m/s] on curvature ``curvature`` with both wheels under the motor limit."""
        a = self.wheel_separation_m / 2.0
        wheel_cap = (
            self.wheel_margin * self.max_wheel_speed_rad_s * self.wheel_radius_m / (1.0 + a * abs(curvature))
        )
        lateral_cap = math.sqrt(self.max_lateral_accel_m_s2 / abs(curvature)) if curvature else math.inf
        return min(self.cruise_speed_m_s, wheel_cap, lateral_cap)


@dataclass(frozen=True)
class ControllerState:
    """What the controller remembers between ticks."""

    segment_index: int = 0
    speed_m_s: float = 0.0  # last commanded forward speed
    mode: Mode = "idle"
    left_rad_s: float = 0.0  # last wheel set-points, for the wheel acceleration limit
    right_rad_s: float = 0.0


@dataclass(frozen=True)
class ControlOutput:
    left_rad_s: float
    right_rad_s: float
    v_m_s: float
    w_rad_s: float
    mode: Mode
    segment_index: int
    cross_track_m: float
    heading_error_rad: float
    distance_to_goal_m: float
    remaining_m: float


def _limit_wheels(
    state: ControllerState, left: float, right: float, params: ControlParams
) -> tuple[float, float]:
    step = params.max_wheel_accel_rad_s2 * params.dt_s
    return (
        min(max(left, state.left_rad_s - step), state.left_rad_s + step),
        min(max(right, state.right_rad_s - step), state.right_rad_s + step),
    )


def _emit(
    state: ControllerState,
    params: ControlParams,
    left: float,
    right: float,
    mode: Mode,
    seg: int,
    cross: float,
    head: float,
    dist: float,
    remaining: float,
    speed: float,
) -> tuple[ControlOutput, ControllerState]:
    left, right = _limit_wheels(state, left, right, params)
    r, sep = params.wheel_radius_m, params.wheel_separation_m
    v, w = r * (left + right) / 2.0, r * (right - left) / sep
    out = ControlOutput(left, right, v, w, mode, seg, cross, head, dist, remaining)
    # (the constructor, not dataclasses.replace: this runs every tick, replace costs 10x more)
    return out, ControllerState(state.segment_index, min(speed, max(v, 0.0)), mode, left, right)


def _stop(
    state: ControllerState,
    mode: Mode,
    seg: int = -1,
    cross: float = 0.0,
    head: float = 0.0,
    dist: float = 0.0,
    remaining: float = 0.0,
) -> tuple[ControlOutput, ControllerState]:
    """Zero wheel speeds: from standstill at once, from motion along the wheel acceleration limit."""
    out = ControlOutput(0.0, 0.0, 0.0, 0.0, mode, seg, cross, head, dist, remaining)
    return out, ControllerState(state.segment_index, 0.0, mode, 0.0, 0.0)


def _speed_limit(track: PathTrack, s: float, params: ControlParams) -> float:
    """Least allowed speed from the arcs ahead and the goal, with a constant-deceleration profile."""
    limit = params.cruise_speed_m_s
    two_a = 2.0 * params.max_decel_m_s2
    start = track.index_at(s)
    for i in range(start, len(track.segments)):
        seg = track.segments[i]
        ahead = max(track.offsets[i] - s, 0.0)
        if params.cruise_speed_m_s**2 <= two_a * ahead:
            break  # far enough to brake from cruise speed: nothing further matters
        if isinstance(seg, ArcSegment):
            v_arc = params.arc_speed(1.0 / seg.radius)
            limit = min(limit, math.sqrt(v_arc * v_arc + two_a * ahead))
    remaining = max(track.length - s, 0.0)
    return min(limit, max(math.sqrt(two_a * remaining), params.min_speed_m_s))


def control_step(
    state: ControllerState, pose: PlanarPose, track: PathTrack | None, params: ControlParams
) -> tuple[ControlOutput, ControllerState]:
    """One control tick: wheel speeds for the robot at ``pose`` (point P, the axle midpoint)
    following ``track``; the new state to pass to the next tick."""
    x, y, yaw = pose.x, pose.y, pose.yaw
    if track is None or not track.segments:
        return _stop(state, "idle")
    if state.mode == "done":
        gx, gy = track.goal
        return _stop(state, "done", len(track.segments) - 1, dist=math.hypot(gx - x, gy - y))

    p = project(track, x, y, state.segment_index)
    gx, gy = track.goal
    dist_goal = math.hypot(gx - x, gy - y)
    remaining = max(track.length - p.s, 0.0)
    heading_error = wrap_to_pi(yaw - p.heading)
    state = ControllerState(p.index, state.speed_m_s, state.mode, state.left_rad_s, state.right_rad_s)

    if remaining <= 1e-4 or (dist_goal <= params.goal_tolerance_m and remaining <= params.goal_tolerance_m):
        return _stop(state, "done", p.index, p.cross_track_m, heading_error, dist_goal, remaining)

    aligning = state.mode == "align" or (state.mode == "idle" and abs(heading_error) > params.align_enter_rad)
    if aligning and abs(heading_error) > params.align_exit_rad:
        w = max(
            -params.max_turn_rate_rad_s, min(params.max_turn_rate_rad_s, -params.align_gain * heading_error)
        )
        left, right = twist_to_wheels(0.0, w, params.wheel_radius_m, params.wheel_separation_m)
        return _emit(
            state,
            params,
            left,
            right,
            "align",
            p.index,
            p.cross_track_m,
            heading_error,
            dist_goal,
            remaining,
            0.0,
        )

    v = min(_speed_limit(track, p.s, params), state.speed_m_s + params.max_accel_m_s2 * params.dt_s)
    v *= max(0.0, math.cos(heading_error))  # do not drive fast while pointing away from the path
    kappa = track.curvature_at(p.s + v * params.curvature_preview_s)
    denom = 1.0 - kappa * p.cross_track_m
    feedforward = v * kappa * math.cos(heading_error) / denom if denom > 0.1 else v * kappa
    w = feedforward - params.k_heading * heading_error - params.k_cross * v * p.cross_track_m
    w = max(-params.max_turn_rate_rad_s, min(params.max_turn_rate_rad_s, w))

    left, right = twist_to_wheels(v, w, params.wheel_radius_m, params.wheel_separation_m)
    cap = params.max_wheel_speed_rad_s
    peak = max(abs(left), abs(right))
    if peak > cap:  # saturate like the motors would, but keep the curvature
        scale = cap / peak
        left, right, v, w = left * scale, right * scale, v * scale, w * scale
    mode: Mode = "arc" if isinstance(track.segments[p.index], ArcSegment) else "line"
    return _emit(
        state, params, left, right, mode, p.index, p.cross_track_m, heading_error, dist_goal, remaining, v
    )
