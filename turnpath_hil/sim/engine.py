"""The pure stepping engine: one PyBullet client, one world, one robot, no networking.

Time model. Physics runs at ``physics_hz`` (240 by default), control at ``control_hz`` (50).
One control tick advances physics by a whole number of steps chosen by an integer accumulator
so that, after ``k`` ticks, exactly ``ceil(k * physics_hz / control_hz)`` physics steps have run.
At 240/50 Hz the ticks get 5, 5, 5, 5, 4 steps and repeat, so 5 ticks (0.1 s) are exactly
24 steps (0.1 s): the physics clock never drifts from the control clock by more than one step,
and the schedule is deterministic. Simulated time is ``tick / control_hz``.

Per tick the engine applies the held wheel command, steps physics, checks robot contacts after
every physics step (one ``getContactPoints(bodyA=robot)`` query, no all-pairs scan), and reads
the wheel encoders once (odometry at the control rate, like a real robot's driver).
"""

from __future__ import annotations

import logging
import math
import os
import sys
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol

import numpy as np
import pybullet as p

from turnpath_hil.errors import NodeError
from turnpath_hil.robot_model import RobotModel, load_robot_model
from turnpath_hil.sim.kinematics import PlanarPose, wrap_angle
from turnpath_hil.sim.lidar import Lidar, LidarConfig, Scan
from turnpath_hil.sim.robot import (
    DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
    BodyState,
    EncoderModel,
    Odometer,
    SimRobot,
    WheelState,
)
from turnpath_hil.sim.world import Label, WorldBodies, build_world, remove_world
from turnpath_hil.world import World

__all__ = ["Contact", "OdometryState", "PoseLike", "SimEngine", "steps_for_tick"]

log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.81
#: Solver iterations per physics step, PyBullet's default. Fewer are faster but let a robot whose
#: wheels are commanded to zero creep: 0.01 mm/s at 50, 0.05 at 30, 0.4 at 10 (docs/simulator.md).
DEFAULT_SOLVER_ITERATIONS = 50
#: PyBullet's default. A looser residual (1e-4 and up) is faster but makes the creep worse.
SOLVER_RESIDUAL_THRESHOLD = 1e-7


class PoseLike(Protocol):
    """Anything with ``x``, ``y`` [m] and ``yaw`` [rad] (the scenario's Pose2D, PlanarPose, ...)."""

    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def yaw(self) -> float: ...


@dataclass(frozen=True)
class Contact:
    """The robot touching a wall or an obstacle."""

    label: Label  # obstacle index in World.obstacles, or "wall"
    x: float  # [m] contact point on the obstacle, world frame
    y: float  # [m]
    z: float  # [m]
    normal_force_n: float  # [N]


@dataclass(frozen=True)
class OdometryState:
    """Dead-reckoned pose and twist from the wheel encoders."""

    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    v: float  # [m/s] forward
    w: float  # [rad/s]


def steps_for_tick(tick: int, physics_hz: int, control_hz: int) -> int:
    """Physics steps of control tick ``tick`` (0-based): ``ceil((k+1) f/c) - ceil(k f/c)``.

    >>> [steps_for_tick(k, 240, 50) for k in range(6)]
    [5, 5, 5, 5, 4, 5]
    """
    return -((-(tick + 1) * physics_hz) // control_hz) + ((-tick * physics_hz) // control_hz)


def _planar(pose: PoseLike) -> PlanarPose:
    x, y, yaw = float(pose.x), float(pose.y), float(pose.yaw)
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ValueError(f"pose must be finite, got ({x}, {y}, {yaw})")
    return PlanarPose(x, y, wrap_angle(yaw))


class SimEngine:
    """A world and a robot in their own PyBullet client; a context manager that disconnects it.

    >>> from turnpath_hil.world import Bounds
    >>> with SimEngine(World(Bounds(0, 0, 2, 2)), PlanarPose(1, 1, 0)) as sim:
    ...     sim.apply_wheel_command(5.0, 5.0)
    ...     for _ in range(50):
    ...         _ = sim.step_tick()
    ...     round(sim.sim_time_s, 3), sim.physics_steps, sim.ground_truth().x > 1.1
    (5.0, 5.0)
    (1.0, 240, True)
    """

    def __init__(
        self,
        world: World,
        start_pose: PoseLike,
        model: RobotModel | None = None,
        *,
        physics_hz: int = 240,
        control_hz: int = 50,
        encoder: EncoderModel | None = None,
        lidar: LidarConfig | None = None,
        rng: np.random.Generator | None = None,
        solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
        max_wheel_accel_rad_s2: float = DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
        gui: bool = False,
    ) -> None:
        if not (isinstance(physics_hz, int) and isinstance(control_hz, int) and 0 < control_hz <= physics_hz):
            raise ValueError(
                f"need integer rates with 0 < control_hz <= physics_hz, got {control_hz}, {physics_hz}"
            )
        self.model = model or load_robot_model()
        self.max_wheel_accel_rad_s2 = max_wheel_accel_rad_s2
        self.physics_hz = physics_hz
        self.control_hz = control_hz
        self.encoder = encoder or EncoderModel()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.gui = gui
        if (
            gui
            and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        ):
            # PyBullet would print "cannot connect to X server" and end the whole process.
            raise NodeError("--gui needs a display, but DISPLAY is not set (run headless without --gui)")
        self._cid = p.connect(p.GUI if gui else p.DIRECT)
        if self._cid < 0:
            raise RuntimeError("cannot connect to PyBullet")
        try:
            p.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=self._cid)
            p.setTimeStep(1.0 / physics_hz, physicsClientId=self._cid)
            p.setPhysicsEngineParameter(
                numSolverIterations=solver_iterations,
                solverResidualThreshold=SOLVER_RESIDUAL_THRESHOLD,
                physicsClientId=self._cid,
            )
            self.tick = 0
            self.physics_steps = 0
            self._world_bodies: WorldBodies | None = None
            self._robot: SimRobot | None = None
            self._load(world, start_pose)
            self._lidar = Lidar(self._cid, lidar or LidarConfig())
        except BaseException:
            p.disconnect(self._cid)
            raise

    # -- lifecycle --------------------------------------------------------------------------
    def _load(self, world: World, start_pose: PoseLike) -> None:
        start = _planar(start_pose)
        if self._robot is not None:
            self._robot.remove()
        if self._world_bodies is not None:
            remove_world(self._cid, self._world_bodies)
        self.world = world
        self.start_pose = start
        self._world_bodies = build_world(self._cid, world, gui=self.gui)
        self._labels = self._world_bodies.labels
        self._robot = SimRobot(self._cid, self.model, start, self.max_wheel_accel_rad_s2)
        wheels = self._robot.wheels()
        self._odometer = Odometer(
            start,
            self.model.wheel_radius_m,
            self.model.wheel_separation_m,
            self.encoder,
            self._rng,
            (wheels.left_angle_rad, wheels.right_angle_rad),
        )
        self._wheels = wheels
        self._truth: BodyState | None = None
        self._touching: frozenset[Label] = frozenset()
        self._contacts: tuple[Contact, ...] = ()

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self._cid >= 0:
            try:
                p.disconnect(self._cid)
            finally:
                self._cid = -1

    def __enter__(self) -> SimEngine:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def client_id(self) -> int:
        return self._cid

    @property
    def robot_body(self) -> int:
        assert self._robot is not None
        return self._robot.body

    @property
    def world_bodies(self) -> WorldBodies:
        assert self._world_bodies is not None
        return self._world_bodies

    @property
    def sim_time_s(self) -> float:
        return self.tick / self.control_hz

    @property
    def physics_time_s(self) -> float:
        """Time the physics has advanced; within one physics step ahead of :attr:`sim_time_s`."""
        return self.physics_steps / self.physics_hz

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_hz

    # -- stepping ---------------------------------------------------------------------------
    def apply_wheel_command(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """Hold these wheel speed targets from now on; returns them after motor saturation."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel command must be finite, got ({left_rad_s}, {right_rad_s})")
        assert self._robot is not None
        return self._robot.command(left_rad_s, right_rad_s)

    @property
    def wheel_target(self) -> tuple[float, float]:
        """The (saturated) wheel speed targets [rad/s] currently held."""
        assert self._robot is not None
        return self._robot.target

    def step_tick(self) -> tuple[Contact, ...]:
        """Advance exactly one control tick. Returns contacts that began during it (new labels)."""
        robot = self._robot
        assert robot is not None
        cid, body, labels = self._cid, robot.body, self._labels
        touching = set(self._touching)
        begun: list[Contact] = []
        contacts: list[Contact] = []
        steps = steps_for_tick(self.tick, self.physics_hz, self.control_hz)
        dt = 1.0 / self.physics_hz
        for _ in range(steps):
            robot.advance(dt)
            p.stepSimulation(physicsClientId=cid)
            now: set[Label] = set()
            contacts = []
            for point in p.getContactPoints(bodyA=body, physicsClientId=cid):
                label = labels.get(point[2])
                if label is None:
                    continue  # the ground
                on_b = point[6]
                contact = Contact(label, on_b[0], on_b[1], on_b[2], point[9])
                contacts.append(contact)
                if label not in now:
                    now.add(label)
                    if label not in touching:
                        begun.append(contact)
            touching = now
        self.physics_steps += steps
        self.tick += 1
        self._touching = frozenset(touching)
        self._contacts = tuple(contacts)
        self._wheels = wheels = robot.wheels()
        # Speeds over the physics time that really elapsed (4 or 5 steps), not the nominal tick.
        self._odometer.read(wheels.left_angle_rad, wheels.right_angle_rad, steps / self.physics_hz)
        self._truth = None
        return tuple(begun)

    # -- reading ----------------------------------------------------------------------------
    def odometry(self) -> OdometryState:
        """Encoder dead reckoning as of the last tick."""
        o = self._odometer
        return OdometryState(o.pose.x, o.pose.y, o.pose.yaw, o.v_m_s, o.w_rad_s)

    def ground_truth(self) -> BodyState:
        """True pose and twist of the axle midpoint as of the last tick."""
        if self._truth is None:
            assert self._robot is not None
            self._truth = self._robot.state()
        return self._truth

    def wheels(self) -> WheelState:
        """Wheel joint angles and measured speeds as of the last tick."""
        return self._wheels

    def contacts(self) -> tuple[Contact, ...]:
        """Robot contacts with walls and obstacles after the last physics step."""
        return self._contacts

    def scan(self) -> Scan:
        """A lidar sweep from the current true pose."""
        return self._lidar.scan(self.ground_truth().pose)

    # -- placing ----------------------------------------------------------------------------
    def reset(self, pose: PoseLike | None = None) -> None:
        """Robot at rest at ``pose`` (default: the start pose), wheels commanded to zero,
        odometry restarted there, contact state cleared, tick and time back to zero."""
        target = self.start_pose if pose is None else _planar(pose)
        self.tick = 0
        self.physics_steps = 0
        self._place(target)
        assert self._robot is not None
        self._robot.command(0.0, 0.0)
        w = self._wheels
        self._odometer.reset(target, (w.left_angle_rad, w.right_angle_rad))

    def teleport(self, pose: PoseLike, *, reset_odometry: bool = False) -> None:
        """Move the robot to ``pose`` at rest, keeping its wheel command. The encoders do not see a
        teleport, so odometry keeps its old estimate unless ``reset_odometry``."""
        target = _planar(pose)
        self._place(target)
        if reset_odometry:
            w = self._wheels
            self._odometer.reset(target, (w.left_angle_rad, w.right_angle_rad))

    def _place(self, pose: PlanarPose) -> None:
        assert self._robot is not None
        self._robot.place(pose)
        self._wheels = self._robot.wheels()
        self._truth = None
        self._touching = frozenset()
        self._contacts = ()

    def load(self, world: World, start_pose: PoseLike) -> None:
        """Replace the world and start pose in the same client; the robot restarts at the start."""
        self._load(world, start_pose)
