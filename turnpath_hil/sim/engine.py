"""The pure stepping engine: one PyBullet client, one world, one or several robots, no networking.

Time model. Physics runs at ``physics_hz`` (240 by default), control at ``control_hz`` (50).
One control tick advances physics by a whole number of steps chosen by an integer accumulator
so that, after ``k`` ticks, exactly ``ceil(k * physics_hz / control_hz)`` physics steps have run.
At 240/50 Hz the ticks get 5, 5, 5, 5, 4 steps and repeat, so 5 ticks (0.1 s) are exactly
24 steps (0.1 s): the physics clock never drifts from the control clock by more than one step,
and the schedule is deterministic. Simulated time is ``tick / control_hz``.

Per tick the engine applies the held wheel commands, steps physics, checks robot contacts after
every physics step (one ``getContactPoints(bodyA=robot)`` query per robot, no all-pairs scan), and
reads the wheel encoders once (odometry at the control rate, like a real robot's driver). A robot
that cannot touch anything during a tick skips those queries: one broadphase query per tick
(``getOverlappingObjects`` around the robot, widened by how far it can move in the tick) finds no
wall, obstacle or other robot near it, so every per-step query would have found nothing but the
floor. The result is the same bit for bit; only the Python calls are saved.

A closed engine does not disconnect a headless (DIRECT) client: it resets it
(``resetSimulation``, an empty world as from a fresh ``connect``) and keeps up to
:data:`IDLE_CLIENTS` of them for the next engine of the process, which saves ``connect``'s 25-30 ms
per engine (``simulate`` builds one per call). A reset client gives the same results bit for bit
as a new one (tests/sim/test_engine.py).

Several robots share the client and the physics step. :attr:`SimEngine.robots` holds one
:class:`EngineRobot` per start pose, in the order given (one robot is a tuple of one): each has
its own motors, encoders, odometer, contact state, lidar noise and disturbances, and is commanded,
read and teleported through its own methods (``engine.robots[i].odometry()``). What the engine
does to the world as a whole (stepping, reset, load) is the engine's. A robot touching another one
reports the contact with an :class:`OtherRobot` label.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType

import numpy as np
import pybullet as p
import shapely

from turnpath_hil.disturbances import Disturbances
from turnpath_hil.errors import NodeError
from turnpath_hil.kinematics import PlanarPose, Twist, wrap_to_pi
from turnpath_hil.robot_model import RobotModel, load_robot_model
from turnpath_hil.sim.bodies import FLOOR_FRICTION, Label, WorldBodies, build_world, remove_world
from turnpath_hil.sim.disturb import CommandChannel, OdometryGate, Tally, push_steps
from turnpath_hil.sim.lidar import Lidar, LidarConfig, Scan
from turnpath_hil.sim.robot import (
    DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
    DEFAULT_WHEEL_ARMATURE_KG_M2,
    BodyState,
    EncoderModel,
    Odometer,
    SimRobot,
    WheelState,
)
from turnpath_hil.world import World

__all__ = ["Contact", "EngineRobot", "OdometryState", "OtherRobot", "SimEngine", "steps_for_tick"]

log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.81
#: Solver iterations per physics step, PyBullet's default. Fewer are faster but let a robot whose
#: wheels are commanded to zero creep: 0.0001 mm/s at 50, 0.0015 at 30, 0.18 at 10 (docs/simulator.md).
DEFAULT_SOLVER_ITERATIONS = 50
#: Stop iterating once the squared impulse changes of a sweep sum to less than this [N² s²].
#: PyBullet's default 1e-7 stops the solver short: the forces of steady driving are millinewtons,
#: and what it leaves unsolved turned into heading-dependent odometry drift (docs/robot.md). With
#: the wheel armature the solver reaches 1e-11 in fewer sweeps (about 35) than it took to reach
#: 1e-7 without (43). A looser residual (1e-4 and up) is faster but lets a robot at rest creep.
SOLVER_RESIDUAL_THRESHOLD = 1e-11
#: Headless clients a process keeps, reset, for its next engines (0: always disconnect).
IDLE_CLIENTS = 2
#: Slack [m] around a robot in the per-tick "can it touch anything" broadphase query: more than
#: Bullet's contact breaking threshold (0.02 m), which both the robot's and the obstacles'
#: broadphase boxes carry, so no contact point can exist outside the queried box.
CONTACT_SLACK_M = 0.05
#: Speed [m/s] added to a robot's current speed for how far it can get within one tick: more than
#: its motors can add in a tick (1.5 N m at 33 mm on 1 kg: about 2 m/s² x 20 ms).
CONTACT_SPEED_SLACK_M_S = 2.0

_idle: list[int] = []  # reset DIRECT clients of this process, ready for the next engine
_idle_lock = threading.Lock()


def _direct_client() -> int:
    """A headless client: a kept one if there is one, else a new connection."""
    with _idle_lock:
        if _idle:
            return _idle.pop()
    return p.connect(p.DIRECT)


def _release_client(cid: int) -> None:
    """Reset a headless client and keep it for the next engine, or disconnect it."""
    try:
        p.resetSimulation(physicsClientId=cid)
    except p.error:  # not connected any more: nothing to keep
        return
    with _idle_lock:
        if len(_idle) < IDLE_CLIENTS:
            _idle.append(cid)
            return
    p.disconnect(cid)


@dataclass(frozen=True)
class OtherRobot:
    """Contact label of another robot of the same engine (its index, as given to the engine)."""

    index: int


def contact_other(label: object, names: Sequence[str]) -> str:
    """A contact label as the simulator publishes it (ContactEvent.other): ``wall``,
    ``obstacle:<index in the scenario>`` or ``robot:<name>`` (``names``: the robots, in order).

    >>> contact_other(3, ["r1"]), contact_other(OtherRobot(0), ["r1"]), contact_other("wall", [])
    ('obstacle:3', 'robot:r1', 'wall')
    """
    if label == "wall":
        return "wall"
    if isinstance(label, OtherRobot):
        return f"robot:{names[label.index]}"
    return f"obstacle:{label}"


@dataclass(frozen=True)
class Contact:
    """A robot touching a wall, an obstacle or another robot."""

    label: Label | OtherRobot  # obstacle index in World.obstacles, "wall", or another robot
    x: float  # [m] contact point on the other body, world frame
    y: float  # [m]
    z: float  # [m]
    normal_force_n: float  # [N]
    robot: int  # index of the robot that touches, in SimEngine.robots


@dataclass(frozen=True)
class OdometryState:
    """Dead-reckoned pose and twist from the wheel encoders (over the last tick's increments)."""

    pose: PlanarPose
    twist: Twist


def steps_for_tick(tick: int, physics_hz: int, control_hz: int) -> int:
    """Physics steps of control tick ``tick`` (0-based): ``ceil((k+1) f/c) - ceil(k f/c)``.

    >>> [steps_for_tick(k, 240, 50) for k in range(6)]
    [5, 5, 5, 5, 4, 5]
    """
    return -((-(tick + 1) * physics_hz) // control_hz) + ((-tick * physics_hz) // control_hz)


def _planar(pose: PlanarPose) -> PlanarPose:
    x, y, yaw = float(pose.x), float(pose.y), float(pose.yaw)
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ValueError(f"pose must be finite, got ({x}, {y}, {yaw})")
    return PlanarPose(x, y, wrap_to_pi(yaw))


class EngineRobot:
    """One robot of a :class:`SimEngine`: its body and motors, odometer, disturbances and the
    state read after each tick. Made by the engine (``engine.robots[i]``), never by hand; a
    :meth:`SimEngine.load` replaces every robot by a new one.

    Readings (:meth:`odometry`, :meth:`ground_truth`, :meth:`wheels`, :meth:`contacts`) are as of
    the engine's last tick; commands (:meth:`apply_wheel_command`, :meth:`receive_wheel_command`)
    act from the next one.
    """

    def __init__(
        self,
        engine: SimEngine,
        index: int,
        sim: SimRobot,
        model: RobotModel,
        odometer: Odometer,
        start: PlanarPose,
        dist: _Disturbed | None,
    ) -> None:
        self._engine = engine
        self.index = index  #: in ``SimEngine.robots`` and in the start poses given
        self.sim = sim  #: the URDF in the client, with its motors
        self.model = model  #: the robot model (URDF facts) it is built from
        self.odometer = odometer
        self.start = start  #: where :meth:`SimEngine.reset` puts it
        self._dist = dist
        self._wheels = sim.wheels()
        self._truth: BodyState | None = None
        self._touching: frozenset[Label | OtherRobot] = frozenset()
        self._contacts: tuple[Contact, ...] = ()

    def __repr__(self) -> str:
        return f"EngineRobot(index={self.index}, body={self.sim.body}, start={self.start})"

    @property
    def body(self) -> int:
        """The robot's PyBullet body id."""
        return self.sim.body

    # -- commands ---------------------------------------------------------------------------
    def apply_wheel_command(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        """Hold these wheel speed targets from now on; returns them after motor saturation."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel command must be finite, got ({left_rad_s}, {right_rad_s})")
        return self.sim.command(left_rad_s, right_rad_s)

    def receive_wheel_command(self, left_rad_s: float, right_rad_s: float) -> str:
        """A wheel command from the controller, through the scenario's command delay and loss:
        ``now`` (held from now on, as :meth:`apply_wheel_command`), ``due`` (at this tick's physics
        steps, after earlier delayed ones), ``delayed`` (at a later tick) or ``lost`` (never)."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel command must be finite, got ({left_rad_s}, {right_rad_s})")
        dist = self._dist
        if dist is None or dist.channel is None:
            self.sim.command(left_rad_s, right_rad_s)
            return "now"
        fate = dist.channel.arrive(self._engine.tick, left_rad_s, right_rad_s)
        if fate == "now":
            self.sim.command(left_rad_s, right_rad_s)
        elif fate == "lost":
            dist.count("commands_lost")
        elif fate == "delayed":
            dist.count("commands_delayed")
        return fate

    def wheel_target(self) -> tuple[float, float]:
        """The (saturated) wheel speed targets [rad/s] the robot currently holds."""
        return self.sim.target

    # -- readings ---------------------------------------------------------------------------
    def odometry(self) -> OdometryState:
        """Encoder dead reckoning as of the last tick."""
        o = self.odometer
        return OdometryState(o.pose, Twist(o.v_m_s, o.w_rad_s))

    def ground_truth(self) -> BodyState:
        """True pose and twist of the axle midpoint as of the last tick."""
        truth = self._truth
        if truth is None:
            truth = self._truth = self.sim.state()
        return truth

    def wheels(self) -> WheelState:
        """Wheel joint angles and measured speeds as of the last tick."""
        return self._wheels

    def contacts(self) -> tuple[Contact, ...]:
        """The robot's contacts with walls, obstacles and other robots after the last physics step."""
        return self._contacts

    def scan(self) -> Scan:
        """A lidar sweep from the robot's current true pose (with the scenario's lidar noise);
        :meth:`SimEngine.scans` casts several robots' at once."""
        return self._engine.scans([self])[0]

    def _noisy(self, scan: Scan, sigma: float) -> Scan:
        """``scan`` with the scenario's lidar noise, drawn from this robot's own generator."""
        if not sigma or self._dist is None:
            return scan
        # every beam draws (a fixed count per sweep); only returns are noisy, misses stay range_max
        noise = self._dist.lidar_rng.normal(0.0, sigma, len(scan.ranges))
        noisy = np.clip(np.asarray(scan.ranges) + noise, scan.range_min_m, scan.range_max_m)
        ranges = np.where(np.asarray(scan.hit), noisy, scan.range_max_m)
        return dataclasses.replace(scan, ranges=tuple(ranges.tolist()))

    def odometry_withheld(self) -> bool:
        """Whether this tick's odometry is lost (``odometry_loss``): not published."""
        return self._dist is not None and self._dist.withheld

    def take_disturbances(self) -> Tally | None:
        """What the disturbances did to this robot since the last call (None: nothing)."""
        if self._dist is None or not self._dist.tally.any():
            return None
        return self._dist.tally.take()

    def disturbance_totals(self) -> dict[str, int]:
        """What the disturbances did to this robot since the engine was made."""
        return self._dist.total.as_dict() if self._dist is not None else Tally().as_dict()

    # -- placing and drawing ----------------------------------------------------------------
    def teleport(self, pose: PlanarPose, *, reset_odometry: bool = False) -> None:
        """Move the robot to ``pose`` at rest, keeping its wheel command. The encoders do not see a
        teleport, so odometry keeps its old estimate unless ``reset_odometry``."""
        target = _planar(pose)
        self._place(target)
        if reset_odometry:
            w = self._wheels
            self.odometer.reset(target, (w.left_angle_rad, w.right_angle_rad))

    def show_plan(self, points: Sequence[tuple[float, float]]) -> None:
        """Draw the robot's planned path through ``points`` in the GUI in place of the one drawn
        before (nothing without a GUI; an empty sequence clears it)."""
        engine = self._engine
        if engine.gui:
            engine._plans[self.index].show(points)

    def _place(self, pose: PlanarPose) -> None:
        self.sim.place(pose)
        self._wheels = self.sim.wheels()
        self._truth = None
        self._touching = frozenset()
        self._contacts = ()

    def _restart(self, pose: PlanarPose) -> None:
        """At rest at ``pose``, wheels commanded to zero, odometry restarted there (reset)."""
        self._place(pose)
        self.sim.command(0.0, 0.0)
        w = self._wheels
        self.odometer.reset(pose, (w.left_angle_rad, w.right_angle_rad))


class _Disturbed:
    """One robot's disturbance state: its command channel, odometry gate, lidar generator, pushes
    (physics step intervals and forces), wheel frictions on the floor, and what was applied."""

    __slots__ = ("channel", "friction", "gate", "lidar_rng", "pushes", "tally", "total", "withheld")

    def __init__(self, d: Disturbances, streams: Sequence[np.random.Generator], robot: int, hz: int) -> None:
        commands, odometry, lidar = streams
        self.channel = (
            CommandChannel(d.command_delay_ticks, d.command_delay_jitter_ticks, d.command_loss, commands)
            if d.commands_disturbed
            else None
        )
        self.gate = OdometryGate(d.odometry_loss, odometry)
        self.lidar_rng = lidar
        self.pushes = [
            (*push_steps(push.at_s, push.duration_s, hz), push.force_n)
            for push in d.pushes
            if push.robot == robot
        ]
        self.friction: list[tuple[float, float]] = []  # per wheel: (URDF value, value now)
        self.tally = Tally()  # since the last take_disturbances
        self.total = Tally()
        self.withheld = False  # this tick's odometry is not published

    def count(self, name: str) -> None:
        self.tally.add(name)
        self.total.add(name)


class SimEngine:
    """A world and its robots in their own PyBullet client; a context manager that disconnects it.

    ``start_poses`` holds one pose per robot (one element for one robot); ``models`` one model
    per robot, or None for the bundled robot everywhere. :attr:`robots` holds the robots in that
    order, each commanded and read through its own :class:`EngineRobot`.

    >>> from turnpath_hil.world import Bounds
    >>> with SimEngine(World(Bounds(0, 0, 2, 2)), [PlanarPose(1, 1, 0)]) as sim:
    ...     (robot,) = sim.robots
    ...     robot.apply_wheel_command(5.0, 5.0)
    ...     for _ in range(50):
    ...         _ = sim.step_tick()
    ...     round(sim.sim_time_s, 3), sim.physics_steps, robot.ground_truth().pose.x > 1.1
    (5.0, 5.0)
    (1.0, 240, True)
    """

    def __init__(
        self,
        world: World,
        start_poses: Sequence[PlanarPose],
        models: Sequence[RobotModel] | None = None,
        *,
        physics_hz: int = 240,
        control_hz: int = 50,
        encoder: EncoderModel | None = None,
        lidar: LidarConfig | None = None,
        rng: np.random.Generator | None = None,
        disturbances: Disturbances | None = None,
        solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
        max_wheel_accel_rad_s2: float = DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
        wheel_armature_kg_m2: float = DEFAULT_WHEEL_ARMATURE_KG_M2,
        gui: bool = False,
    ) -> None:
        if not (isinstance(physics_hz, int) and isinstance(control_hz, int) and 0 < control_hz <= physics_hz):
            raise ValueError(
                f"need integer rates with 0 < control_hz <= physics_hz, got {control_hz}, {physics_hz}"
            )
        poses = list(start_poses)
        if not poses:
            raise ValueError("need at least one robot start pose")
        if models is None:
            models = [load_robot_model()] * len(poses)
        elif len(models) != len(poses):
            raise ValueError(f"need one robot model per start pose, got {len(models)} for {len(poses)}")
        self._models: tuple[RobotModel, ...] = tuple(models)
        self.max_wheel_accel_rad_s2 = max_wheel_accel_rad_s2
        self.wheel_armature_kg_m2 = wheel_armature_kg_m2
        self.physics_hz = physics_hz
        self.control_hz = control_hz
        # Physics steps per tick repeat every control_hz / gcd ticks (5, 5, 5, 5, 4 at 240/50).
        period = control_hz // math.gcd(physics_hz, control_hz)
        self._schedule = tuple(steps_for_tick(k, physics_hz, control_hz) for k in range(period))
        self._dt = 1.0 / physics_hz
        self.encoder = encoder or EncoderModel()
        d = disturbances or Disturbances()
        if d.encoder_noise_rad or d.wheel_slip:  # the scenario's encoder items, on the encoder model
            self.encoder = dataclasses.replace(
                self.encoder, noise_std_rad=d.encoder_noise_rad, slip_std=d.wheel_slip
            )
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.disturbances = disturbances or Disturbances()
        self._dist: list[_Disturbed] | None = None
        if self.disturbances.active:
            # One stream per robot and kind, spawned in a fixed order (sim/disturb.py): spawning
            # leaves the generator's own draws (the encoder model's) as they are.
            streams = self._rng.spawn(3 * len(poses))
            self._dist = [
                _Disturbed(self.disturbances, streams[3 * i : 3 * i + 3], i, physics_hz)
                for i in range(len(poses))
            ]
        self._floor = [shapely.Polygon(patch.polygon) for patch in self.disturbances.floor]
        self.gui = gui
        if (
            gui
            and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        ):
            # PyBullet would print "cannot connect to X server" and end the whole process.
            raise NodeError("--gui needs a display, but DISPLAY is not set (run headless without --gui)")
        self._cid = p.connect(p.GUI) if gui else _direct_client()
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
            self.robots: tuple[EngineRobot, ...] = ()
            self._load(world, poses)
            self._lidar = Lidar(self._cid, lidar or LidarConfig())
        except BaseException:
            self.close()
            raise

    # -- lifecycle --------------------------------------------------------------------------
    def _load(self, world: World, start_poses: Sequence[PlanarPose]) -> None:
        if len(start_poses) != len(self._models):
            raise ValueError(
                f"this engine has {len(self._models)} robot(s), got {len(start_poses)} start poses"
            )
        starts = [_planar(pose) for pose in start_poses]
        for old in self.robots:
            old.sim.remove()
        if self._world_bodies is not None:
            remove_world(self._cid, self._world_bodies)
        self.world = world
        self._world_bodies = build_world(self._cid, world, gui=self.gui)
        robots = []
        for index, (start, model) in enumerate(zip(starts, self._models, strict=True)):
            robot = SimRobot(
                self._cid,
                model,
                start,
                self.max_wheel_accel_rad_s2,
                self.wheel_armature_kg_m2,
                visuals=self.gui,
            )
            wheels = robot.wheels()
            odometer = Odometer(
                start,
                model.wheel_radius_m,
                model.wheel_separation_m,
                self.encoder,
                self._rng,
                (wheels.left_angle_rad, wheels.right_angle_rad),
            )
            dist = self._dist[index] if self._dist is not None else None
            robots.append(EngineRobot(self, index, robot, model, odometer, start, dist))
        self.robots = tuple(robots)
        if self.gui:
            from turnpath_hil.sim import gui

            b = world.bounds
            gui.frame_world(self._cid, (b.xmin, b.ymin, b.xmax, b.ymax))
            self._trails = [gui.Trail(self._cid) for _ in self.robots]
            self._plans = [gui.Plan(self._cid) for _ in self.robots]
        if self._dist is not None and self.disturbances.floor:
            for slot, dist in zip(self.robots, self._dist, strict=True):
                body = slot.body
                dist.friction = []
                for joint in slot.sim.wheel_joints:
                    urdf_mu = p.getDynamicsInfo(body, joint, physicsClientId=self._cid)[1]
                    dist.friction.append((urdf_mu, urdf_mu))
        # One lookup for every body a robot can touch: walls, obstacles and the other robots.
        self._labels: dict[int, Label | OtherRobot] = dict(self._world_bodies.labels)
        for slot in self.robots:
            self._labels[slot.body] = OtherRobot(slot.index)
        # What a robot's broadphase query may find without anything being near: itself and the ground.
        self._quiet_of = {
            slot.body: frozenset((slot.body, self._world_bodies.ground)) for slot in self.robots
        }

    def close(self) -> None:
        """Disconnect the PyBullet client, or reset a headless one and keep it for the process's
        next engine (idempotent)."""
        if self._cid >= 0:
            cid, self._cid = self._cid, -1
            if self.gui:
                p.disconnect(cid)
            else:
                _release_client(cid)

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
    def step_tick(self) -> tuple[Contact, ...]:
        """Advance exactly one control tick. Returns contacts that began during it (new labels per robot)."""
        cid, slots = self._cid, self.robots
        steps = self._schedule[self.tick % len(self._schedule)]
        tick_s = steps * self._dt
        step_simulation = p.stepSimulation
        pushing = self._disturb_before(steps) if self._dist is not None else None
        # The motors' set-points before each physics step (they depend on nothing the physics does).
        ramps = []
        watched = []  # robots that can touch something this tick: a contact query after every step
        for i, slot in enumerate(slots):
            robot = slot.sim
            if robot.setpoint != robot.target:
                ramps.append((robot, robot.ramp(steps, self._dt)))
            if slot._touching or self._may_touch(slot, tick_s):
                watched.append((i, slot))
        begun: list[Contact] = []
        if watched:
            if pushing is None:
                begun = self._steps_watched(steps, ramps, watched)
            else:
                begun = self._steps_watched(steps, ramps, watched, pushing)
        else:
            for k in range(steps):
                for robot, plan in ramps:
                    setpoint = plan[k]
                    if setpoint is not None:
                        robot.send(setpoint)
                if pushing is not None and pushing[k]:
                    self._push(pushing[k])
                step_simulation(physicsClientId=cid)
        self.physics_steps += steps
        self.tick += 1
        # (a robot not watched touched nothing before and after: its contact state stays empty)
        # Speeds over the physics time that really elapsed (4 or 5 steps), not the nominal tick.
        elapsed_s = steps / self.physics_hz
        for slot in slots:
            slot._wheels = wheels = slot.sim.wheels()
            slot.odometer.read(wheels.left_angle_rad, wheels.right_angle_rad, elapsed_s)
            slot._truth = None
        if self.gui:
            for slot, trail in zip(slots, self._trails, strict=True):
                pose = slot.ground_truth().pose
                trail.add(pose.x, pose.y)
        if self._dist is not None:
            for dist in self._dist:
                dist.withheld = dist.gate.withheld(self.tick)
                if dist.withheld:
                    dist.count("odometry_lost")
        return tuple(begun)

    def scans(self, robots: Sequence[EngineRobot]) -> list[Scan]:
        """A lidar sweep of each of ``robots`` from its current true pose, every beam in one
        ``rayTestBatch`` (:meth:`Lidar.scans`): the same sweeps as one :meth:`EngineRobot.scan`
        each, in fewer calls. The lidar noise is drawn per robot, from its own generator."""
        raw = self._lidar.scans([robot.ground_truth().pose for robot in robots])
        sigma = self.disturbances.lidar_noise_m
        return [robot._noisy(scan, sigma) for robot, scan in zip(robots, raw, strict=True)]

    def show_danger_circles(self, circles: Sequence[tuple[float, float, float]]) -> None:
        """Draw (cx, cy, r) rings in the GUI (nothing without one): the danger circles of R, which
        the engine cannot compute (R is the scenario's, not the world's)."""
        if self.gui:
            from turnpath_hil.sim import gui

            gui.draw_circles(self._cid, circles)

    def _disturb_before(self, steps: int) -> list[list[tuple[int, float, float]]] | None:
        """Before a tick's physics: the delayed commands due now take effect, each wheel gets the
        friction of the floor under it; returns the pushes of each physics step (None: none)."""
        assert self._dist is not None
        first = self.physics_steps
        plan: list[list[tuple[int, float, float]]] | None = None
        for slot, dist in zip(self.robots, self._dist, strict=True):
            if dist.channel is not None:
                due = dist.channel.due(self.tick)
                if due is not None:
                    slot.sim.command(*due)
            if dist.friction:
                self._floor_under(slot, dist)
            for start, end, (fx, fy) in dist.pushes:
                if start < first + steps and end > first:
                    if plan is None:
                        plan = [[] for _ in range(steps)]
                    for k in range(max(start - first, 0), min(end - first, steps)):
                        plan[k].append((slot.body, fx, fy))
                    if first <= start:
                        dist.count("pushes")
        return plan

    def _push(self, forces: list[tuple[int, float, float]]) -> None:
        """Apply each push's force at its robot's base (centre of mass) for the next physics step."""
        cid = self._cid
        for body, fx, fy in forces:
            com = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
            p.applyExternalForce(body, -1, (fx, fy, 0.0), com, p.WORLD_FRAME, physicsClientId=cid)

    def _floor_under(self, slot: EngineRobot, dist: _Disturbed) -> None:
        """Each wheel's friction: the patch's under its centre (the last listed wins), else the URDF's.
        Bullet multiplies the two bodies' coefficients, so a wheel on a patch gets mu / floor's."""
        cid, body = self._cid, slot.body
        states = p.getLinkStates(body, slot.sim.wheel_joints, physicsClientId=cid)
        on_patch = False
        for w, (state, (urdf_mu, now)) in enumerate(zip(states, dist.friction, strict=True)):
            x, y = state[0][0], state[0][1]
            mu = urdf_mu
            for patch, poly in zip(reversed(self.disturbances.floor), reversed(self._floor), strict=True):
                if shapely.contains_xy(poly, x, y):
                    mu = patch.friction / FLOOR_FRICTION
                    on_patch = True
                    break
            if mu != now:
                joint = slot.sim.wheel_joints[w]
                p.changeDynamics(body, joint, lateralFriction=mu, physicsClientId=cid)
                dist.friction[w] = (urdf_mu, mu)
        if on_patch:
            dist.count("floor_patch_ticks")

    def _steps_watched(
        self,
        steps: int,
        ramps: list[tuple[SimRobot, list[tuple[float, float] | None]]],
        watched: list[tuple[int, EngineRobot]],
        pushing: list[list[tuple[int, float, float]]] | None = None,
    ) -> list[Contact]:
        """The physics steps of a tick in which some robots can touch something: after every
        step one ``getContactPoints(bodyA=robot)`` per watched robot; sets their contact state."""
        cid, labels = self._cid, self._labels
        get_contacts, step_simulation = p.getContactPoints, p.stepSimulation
        touching = {i: set(slot._touching) for i, slot in watched}
        contacts: dict[int, list[Contact]] = {i: [] for i, _slot in watched}
        begun: list[Contact] = []
        for k in range(steps):
            for robot, plan in ramps:
                setpoint = plan[k]
                if setpoint is not None:
                    robot.send(setpoint)
            if pushing is not None and pushing[k]:
                self._push(pushing[k])
            step_simulation(physicsClientId=cid)
            for i, slot in watched:
                body = slot.body
                now: set[Label | OtherRobot] = set()
                found: list[Contact] = []
                for point in get_contacts(bodyA=body, physicsClientId=cid):
                    label = labels.get(point[2])
                    if label is None or point[2] == body:
                        continue  # the ground (or the robot itself)
                    on_b = point[6]
                    contact = Contact(label, on_b[0], on_b[1], on_b[2], point[9], i)
                    found.append(contact)
                    if label not in now:
                        now.add(label)
                        if label not in touching[i]:
                            begun.append(contact)
                touching[i] = now
                contacts[i] = found
        for i, slot in watched:
            slot._touching = frozenset(touching[i])
            slot._contacts = tuple(contacts[i])
        return begun

    def _may_touch(self, slot: EngineRobot, tick_s: float) -> bool:
        """Whether a wall, an obstacle or another robot lies in the broadphase within reach of this
        robot during the next ``tick_s`` seconds (if not, no contact can arise in the tick)."""
        truth = slot._truth
        if truth is None:  # the state as of the last tick: what ground_truth() would read
            truth = slot._truth = slot.sim.state()
        speed = math.hypot(truth.vx, truth.vy) + CONTACT_SPEED_SLACK_M_S
        r = slot.sim.reach_m + CONTACT_SLACK_M + speed * tick_s
        x, y = truth.pose.x, truth.pose.y
        near = p.getOverlappingObjects((x - r, y - r, -1e3), (x + r, y + r, 1e3), physicsClientId=self._cid)
        # The broadphase also lists the robot's own links and the ground: anything else is near.
        return bool(near) and any(uid not in self._quiet_of[slot.body] for uid, _link in near)

    # -- placing ----------------------------------------------------------------------------
    def reset(self, poses: Sequence[PlanarPose] | None = None) -> None:
        """Every robot at rest at its pose in ``poses`` (one per robot; None: each at its start),
        wheels commanded to zero, odometry restarted there, contact state and disturbance tallies
        cleared, tick and time back to zero. The robots keep their starts for the next reset."""
        if poses is None:
            targets = [robot.start for robot in self.robots]
        else:
            if len(poses) != len(self.robots):
                raise ValueError(f"this engine has {len(self.robots)} robot(s), got {len(poses)} poses")
            targets = [_planar(pose) for pose in poses]
        self.tick = 0
        self.physics_steps = 0
        for dist in self._dist or ():
            if dist.channel is not None:
                dist.channel.clear()
            dist.tally.take()
            dist.withheld = False
        for robot, target in zip(self.robots, targets, strict=True):
            robot._restart(target)

    def load(self, world: World, start_poses: Sequence[PlanarPose]) -> None:
        """Replace the world and start poses (one per robot) in the same client; the robots
        restart at their starts."""
        self._load(world, start_poses)
