"""The simulated robot: the URDF in one PyBullet client, wheel motors and wheel encoders.

Wheel joints and the caster link are found by their URDF names (:mod:`turnpath_hil.robot_model`
finds or is told the wheel joints' names); PyBullet loads :func:`~turnpath_hil.robot_model.pybullet_urdf`,
the file itself or its sanitised copy (meshes resolved or dropped, sphere tyres, contacts).
Wheels are velocity-controlled with the URDF torque limit as the motor's maximum force, targets
are clipped to the URDF velocity limit and approached with a bounded acceleration, so a command
beyond any of them saturates like a real servo. Odometry is dead reckoning from encoder readings
of the wheel joint angles (seed §2, eq. 8-12), with an optional encoder model: quantisation to
``ticks_per_rev``, white noise per reading interval and multiplicative slip, all drawn from an
explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from turnpath_hil.errors import RobotModelError
from turnpath_hil.kinematics import PlanarPose, Twist, integrate_wheel_deltas
from turnpath_hil.robot_model import RobotModel, pybullet_urdf

__all__ = [
    "DEFAULT_MAX_WHEEL_ACCEL_RAD_S2",
    "DEFAULT_WHEEL_ARMATURE_KG_M2",
    "BodyState",
    "EncoderModel",
    "Odometer",
    "SimRobot",
    "WheelState",
]

CASTER_LINK = "caster"
#: Wheel acceleration limit [rad/s²] of the motor model: 2.5 m/s² at the rim (about what
#: TurtleBot3 navigation assumes), 0 to the 10 rad/s limit in 0.13 s, below what the tyres can
#: transmit. Without a limit a step command spins a wheel up within one physics step and the tyre
#: slips: about 7 mm of odometry error per start from rest to 0.25 m/s. 0 = unlimited.
DEFAULT_MAX_WHEEL_ACCEL_RAD_S2 = 75.0
#: Armature [kg m²]: the geared motor's rotor as the wheel feels it (n² J_rotor), added to each
#: wheel link's inertia about its joint axis, 3x the bundled wheel's own m r²/2. Without it the wheel
#: spins 20x lighter at the rim (I/r² = 0.05 kg) than the load it carries (0.5 kg), PyBullet's
#: Gauss-Seidel solver converges slowly, and what it leaves unsolved depends on the heading,
#: because Bullet's two friction rows of a floor contact are the world's x and y axes:
#: odometry drifted 0.16 mm along x but 7 mm at 30 deg per 17.8 m (docs/robot.md). 0 = none.
DEFAULT_WHEEL_ARMATURE_KG_M2 = 1.6e-4


@dataclass(frozen=True)
class EncoderModel:
    """How the wheel encoders err. The default is a perfect-but-quantised XL430-class encoder.

    ``ticks_per_rev`` quantises each wheel's absolute angle (0 = continuous). ``noise_std_rad`` is
    the standard deviation of white noise added to each wheel's angle increment per reading.
    ``slip_std`` scales each increment by ``1 + N(0, slip_std)`` (wheel slip the encoder cannot see).
    """

    ticks_per_rev: int = 4096
    noise_std_rad: float = 0.0  # [rad] per reading
    slip_std: float = 0.0  # [-], relative

    def __post_init__(self) -> None:
        if self.ticks_per_rev < 0 or not (self.noise_std_rad >= 0.0 and self.slip_std >= 0.0):
            raise ValueError(f"encoder model needs non-negative parameters, got {self}")

    @property
    def noisy(self) -> bool:
        return self.noise_std_rad > 0.0 or self.slip_std > 0.0


@dataclass(frozen=True)
class WheelState:
    """Joint angles and speeds of the two wheels, as the physics engine has them."""

    left_angle_rad: float
    right_angle_rad: float
    left_speed_rad_s: float
    right_speed_rad_s: float


@dataclass(frozen=True)
class BodyState:
    """Ground truth of point P (the axle midpoint, ``base_link`` origin) in the world frame.

    ``twist`` is the body twist (speed along the heading, v of eq. 4, and yaw rate); ``vx``,
    ``vy`` are P's velocity in the world frame, which also holds the sideways slip a twist leaves
    out (what ``GroundTruth`` carries).
    """

    pose: PlanarPose
    twist: Twist
    vx: float  # [m/s], world frame
    vy: float  # [m/s], world frame


class Odometer:
    """Dead reckoning from successive encoder readings (pure: no PyBullet).

    ``read(left_angle, right_angle, dt)`` takes the true wheel joint angles, applies the encoder
    model and integrates eq. 9-12 over the increments since the previous reading.
    """

    def __init__(
        self,
        pose: PlanarPose,
        wheel_radius_m: float,
        separation_m: float,
        encoder: EncoderModel,
        rng: np.random.Generator,
        angles: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self._r = wheel_radius_m
        self._sep = separation_m
        self._encoder = encoder
        self._rng = rng
        self._rad_per_tick = 2.0 * math.pi / encoder.ticks_per_rev if encoder.ticks_per_rev else 0.0
        self.reset(pose, angles)

    def reset(self, pose: PlanarPose, angles: tuple[float, float]) -> None:
        """Restart dead reckoning at ``pose`` with the wheels currently at ``angles``."""
        self.pose = pose
        self.v_m_s = 0.0
        self.w_rad_s = 0.0
        self._last = (self._quantise(angles[0]), self._quantise(angles[1]))

    def _quantise(self, angle: float) -> float:
        if not self._rad_per_tick:
            return angle
        return math.floor(angle / self._rad_per_tick) * self._rad_per_tick

    def read(self, left_angle_rad: float, right_angle_rad: float, dt_s: float) -> PlanarPose:
        """Integrate the increments since the last reading; returns the new odometry pose."""
        left, right = self._quantise(left_angle_rad), self._quantise(right_angle_rad)
        d_left, d_right = left - self._last[0], right - self._last[1]
        self._last = (left, right)
        if self._encoder.noisy:
            e = self._encoder
            slip = 1.0 + e.slip_std * self._rng.standard_normal(2)
            noise = e.noise_std_rad * self._rng.standard_normal(2)
            d_left = d_left * float(slip[0]) + float(noise[0])
            d_right = d_right * float(slip[1]) + float(noise[1])
        self.pose = integrate_wheel_deltas(self.pose, d_left, d_right, self._r, self._sep)
        self.v_m_s = self._r * (d_right + d_left) / 2.0 / dt_s
        self.w_rad_s = self._r * (d_right - d_left) / self._sep / dt_s
        return self.pose


class SimRobot:
    """The URDF loaded into client ``cid`` at a planar pose, with its wheel motors.

    Not a resource of its own: the client owns it (removed with the client or by :meth:`remove`).
    """

    def __init__(
        self,
        cid: int,
        model: RobotModel,
        pose: PlanarPose,
        max_accel_rad_s2: float = DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
        armature_kg_m2: float = DEFAULT_WHEEL_ARMATURE_KG_M2,
        *,
        visuals: bool = True,
    ) -> None:
        """``visuals``: load the URDF's visual shapes too (only a GUI shows them; headless,
        without them, loading is about twice as fast and the physics is the same)."""
        if not (math.isfinite(max_accel_rad_s2) and max_accel_rad_s2 >= 0.0):
            raise ValueError(f"max_accel_rad_s2 must be >= 0 (0 = unlimited), got {max_accel_rad_s2}")
        if not (math.isfinite(armature_kg_m2) and armature_kg_m2 >= 0.0):
            raise ValueError(f"armature_kg_m2 must be >= 0 (0 = none), got {armature_kg_m2}")
        self._cid = cid
        self._max_accel = max_accel_rad_s2
        self.model = model
        orn = p.getQuaternionFromEuler((0.0, 0.0, pose.yaw))
        # The root link's frame is P's shifted by -p_in_root (zero for the bundled robot).
        self._root_in_p = tuple(-c for c in model.p_in_root_m)
        root_pos, _ = p.multiplyTransforms((pose.x, pose.y, 0.0), orn, self._root_in_p, (0.0, 0.0, 0.0, 1.0))
        self.body = p.loadURDF(
            str(pybullet_urdf(model)),
            basePosition=root_pos,
            baseOrientation=orn,
            flags=p.URDF_USE_INERTIA_FROM_FILE
            | p.URDF_USE_IMPLICIT_CYLINDER
            | (0 if visuals else p.URDF_IGNORE_VISUAL_SHAPES),
            physicsClientId=cid,
        )
        joints: dict[str, int] = {}
        links: dict[str, int] = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=cid)):
            info = p.getJointInfo(self.body, j, physicsClientId=cid)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j  # a child link's index equals its joint's index
        try:
            self.wheel_joints = (joints[model.left_wheel_joint], joints[model.right_wheel_joint])
        except KeyError as exc:
            raise RobotModelError(f"{model.urdf_path}: no joint named {exc.args[0]!r}") from None
        self.caster_link = links.get(CASTER_LINK)
        if armature_kg_m2:
            for joint in self.wheel_joints:
                self._add_armature(joint, armature_kg_m2)
        # PyBullet reports the base's inertial frame; P sits at p_in_root in the root link's frame
        # (the root is base_link or base_footprint): keep both offsets.
        info = p.getDynamicsInfo(self.body, -1, physicsClientId=cid)
        self._inertial_pos, self._inertial_orn = p.multiplyTransforms(
            self._root_in_p, (0.0, 0.0, 0.0, 1.0), info[3], info[4]
        )  # the inertial frame in P's frame
        self._inv_inertial = p.invertTransform(self._inertial_pos, self._inertial_orn)
        self.reach_m = self._reach(pose)
        self._max_speed = model.max_wheel_speed_rad_s
        self._forces = (model.max_wheel_torque_nm, model.max_wheel_torque_nm)
        self._target = (0.0, 0.0)  # what was commanded (clipped to the speed limit)
        self._setpoint = (math.nan, math.nan)  # what the motors track now (ramps towards the target)
        self.send((0.0, 0.0))

    def _add_armature(self, joint: int, armature_kg_m2: float) -> None:
        """Add ``armature`` about the joint axis to the wheel link's principal inertias.

        PyBullet gives the joint axis in the link's inertial frame (its principal axes), the frame
        of ``localInertiaDiagonal``; each principal inertia gains ``armature * axis_i²``: exact when
        the axle is a principal axis (the bundled wheel has it on inertial z), the diagonal part of
        the rank-one term otherwise.
        """
        cid = self._cid
        axis = p.getJointInfo(self.body, joint, physicsClientId=cid)[13]
        diagonal = p.getDynamicsInfo(self.body, joint, physicsClientId=cid)[2]
        norm = math.sqrt(sum(c * c for c in axis)) or 1.0
        new = tuple(d + armature_kg_m2 * (c / norm) ** 2 for d, c in zip(diagonal, axis, strict=True))
        p.changeDynamics(self.body, joint, localInertiaDiagonal=new, physicsClientId=cid)

    def _reach(self, pose: PlanarPose) -> float:
        """How far [m] from P, in the plane, any part of the robot can be, whatever its heading and
        wheel angles: each link's distance from P plus the half-diagonal of its bounding box (a
        link turning about an axis through its box centre, like a wheel, stays within it)."""
        cid, reach = self._cid, 0.0
        for link in range(-1, p.getNumJoints(self.body, physicsClientId=cid)):
            lo, hi = p.getAABB(self.body, link, physicsClientId=cid)
            centre = [(a + b) / 2.0 for a, b in zip(lo, hi, strict=True)]
            half = math.dist(lo, hi) / 2.0
            reach = max(reach, math.hypot(centre[0] - pose.x, centre[1] - pose.y) + half)
        return reach

    # -- motors -----------------------------------------------------------------------------
    def command(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """Set the wheel speed targets, clipped to the motor limit; returns what was applied.

        With an acceleration limit the motors reach the targets over the next physics steps
        (:meth:`advance`); without one they track them from the next step on.
        """
        lim = self._max_speed
        self._target = (min(max(left_rad_s, -lim), lim), min(max(right_rad_s, -lim), lim))
        if not self._max_accel:
            self.send(self._target)
        return self._target

    def advance(self, dt_s: float) -> None:
        """Move the motors' set-points towards the targets by at most ``max_accel * dt`` (call
        once before every physics step; nothing to do once they are there)."""
        setpoint = self.ramp(1, dt_s)[0]
        if setpoint is not None:
            self.send(setpoint)

    def ramp(self, steps: int, dt_s: float) -> list[tuple[float, float] | None]:
        """The set-points :meth:`advance` would send before each of the next ``steps`` physics
        steps of ``dt_s`` (None: no change at that step), for the caller to :meth:`send`."""
        setpoint, target = self._setpoint, self._target
        if setpoint == target:
            return [None] * steps
        step = self._max_accel * dt_s
        l1, r1 = target
        plan: list[tuple[float, float] | None] = []
        for _ in range(steps):
            if setpoint == target:
                plan.append(None)
                continue
            l0, r0 = setpoint
            new = (l0 + min(max(l1 - l0, -step), step), r0 + min(max(r1 - r0, -step), step))
            plan.append(None if new == setpoint else new)
            setpoint = new
        return plan

    def send(self, setpoint: tuple[float, float]) -> None:
        """Have the motors track ``setpoint`` [rad/s] from the next physics step on."""
        if setpoint != self._setpoint:
            p.setJointMotorControlArray(
                self.body,
                self.wheel_joints,
                p.VELOCITY_CONTROL,
                targetVelocities=setpoint,
                forces=self._forces,
                physicsClientId=self._cid,
            )
            self._setpoint = setpoint

    @property
    def target(self) -> tuple[float, float]:
        """The wheel speed targets [rad/s] commanded (after clipping to the speed limit)."""
        return self._target

    @property
    def setpoint(self) -> tuple[float, float]:
        """The wheel speeds [rad/s] the motors track right now (on the way to the target)."""
        return self._setpoint

    # -- sensing ----------------------------------------------------------------------------
    def wheels(self) -> WheelState:
        (pl, vl, *_), (pr, vr, *_) = p.getJointStates(self.body, self.wheel_joints, physicsClientId=self._cid)
        return WheelState(pl, pr, vl, vr)

    def state(self) -> BodyState:
        """Ground-truth pose and twist of point P."""
        cid = self._cid
        com_pos, com_orn = p.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        (vx, vy, _vz), (wx, wy, wz) = p.getBaseVelocity(self.body, physicsClientId=cid)
        pos, orn = p.multiplyTransforms(com_pos, com_orn, *self._inv_inertial)
        # Velocity of P = v_com + ω × (P − C).
        rx, ry, rz = pos[0] - com_pos[0], pos[1] - com_pos[1], pos[2] - com_pos[2]
        vpx = vx + wy * rz - wz * ry
        vpy = vy + wz * rx - wx * rz
        qx, qy, qz, qw = orn
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        forward = vpx * math.cos(yaw) + vpy * math.sin(yaw)
        return BodyState(PlanarPose(pos[0], pos[1], yaw), Twist(forward, wz), vpx, vpy)

    # -- placement --------------------------------------------------------------------------
    def place(self, pose: PlanarPose) -> None:
        """Put the robot at ``pose`` on the ground, at rest. Wheel angles are kept."""
        cid = self._cid
        orn = p.getQuaternionFromEuler((0.0, 0.0, pose.yaw))
        com_pos, com_orn = p.multiplyTransforms(
            (pose.x, pose.y, 0.0), orn, self._inertial_pos, self._inertial_orn
        )
        p.resetBasePositionAndOrientation(self.body, com_pos, com_orn, physicsClientId=cid)
        p.resetBaseVelocity(self.body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=cid)
        for joint in self.wheel_joints:
            state = p.getJointState(self.body, joint, physicsClientId=cid)
            p.resetJointState(self.body, joint, state[0], 0.0, physicsClientId=cid)
        if self._max_accel:
            self.send((0.0, 0.0))  # the wheels stand still: ramp up to the target from rest

    def remove(self) -> None:
        p.removeBody(self.body, physicsClientId=self._cid)
