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

Several robots share the client and the physics step; each has its own motors, encoders,
odometer and contact state, and is addressed by its index (``robot=i``, 0 by default) in the
order it was given. A robot touching another one reports the contact with an :class:`OtherRobot`
label.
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
from turnpath_hil.kinematics import PlanarPose, wrap_to_pi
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

__all__ = ["Contact", "OdometryState", "OtherRobot", "SimEngine", "steps_for_tick"]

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
    robot: int = 0  # index of the robot that touches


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


def _planar(pose: PlanarPose) -> PlanarPose:
    x, y, yaw = float(pose.x), float(pose.y), float(pose.yaw)
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ValueError(f"pose must be finite, got ({x}, {y}, {yaw})")
    return PlanarPose(x, y, wrap_to_pi(yaw))


class _Slot:
    """One robot of the engine: its body and motors, odometer and the state read after a tick."""

    __slots__ = ("contacts", "odometer", "robot", "start", "touching", "truth", "wheels")

    def __init__(self, robot: SimRobot, odometer: Odometer, start: PlanarPose) -> None:
        self.robot = robot
        self.odometer = odometer
        self.start = start
        self.wheels = robot.wheels()
        self.truth: BodyState | None = None
        self.touching: frozenset[Label | OtherRobot] = frozenset()
        self.contacts: tuple[Contact, ...] = ()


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
    per robot, or None for the bundled robot everywhere. A single robot is addressed as
    ``robot=0``, the default of every per-robot method.

    >>> from turnpath_hil.world import Bounds
    >>> with SimEngine(World(Bounds(0, 0, 2, 2)), [PlanarPose(1, 1, 0)]) as sim:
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
            self._slots: list[_Slot] = []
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
        for slot in self._slots:
            slot.robot.remove()
        if self._world_bodies is not None:
            remove_world(self._cid, self._world_bodies)
        self.world = world
        self._world_bodies = build_world(self._cid, world, gui=self.gui)
        self._slots = []
        for start, model in zip(starts, self._models, strict=True):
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
            self._slots.append(_Slot(robot, odometer, start))
        self.start_pose = starts[0]
        if self.gui:
            from turnpath_hil.sim import gui

            b = world.bounds
            gui.frame_world(self._cid, (b.xmin, b.ymin, b.xmax, b.ymax))
            self._trails = [gui.Trail(self._cid) for _ in self._slots]
            self._plans = [gui.Plan(self._cid) for _ in self._slots]
        if self._dist is not None and self.disturbances.floor:
            for slot, dist in zip(self._slots, self._dist, strict=True):
                body = slot.robot.body
                dist.friction = []
                for joint in slot.robot.wheel_joints:
                    urdf_mu = p.getDynamicsInfo(body, joint, physicsClientId=self._cid)[1]
                    dist.friction.append((urdf_mu, urdf_mu))
        # One lookup for every body a robot can touch: walls, obstacles and the other robots.
        self._labels: dict[int, Label | OtherRobot] = dict(self._world_bodies.labels)
        for index, slot in enumerate(self._slots):
            self._labels[slot.robot.body] = OtherRobot(index)
        # What a robot's broadphase query may find without anything being near: itself and the ground.
        self._quiet_of = {
            slot.robot.body: frozenset((slot.robot.body, self._world_bodies.ground)) for slot in self._slots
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
    def robot_count(self) -> int:
        return len(self._slots)

    def robot_body(self, robot: int = 0) -> int:
        """PyBullet body id of robot ``robot``."""
        return self._slots[robot].robot.body

    def model(self, robot: int = 0) -> RobotModel:
        """The robot model (URDF facts) robot ``robot`` is built from."""
        return self._models[robot]

    @property
    def start_poses(self) -> tuple[PlanarPose, ...]:
        return tuple(slot.start for slot in self._slots)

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
    def apply_wheel_command(
        self, left_rad_s: float, right_rad_s: float, robot: int = 0
    ) -> tuple[float, float]:
        """Hold these wheel speed targets from now on; returns them after motor saturation."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel command must be finite, got ({left_rad_s}, {right_rad_s})")
        return self._slots[robot].robot.command(left_rad_s, right_rad_s)

    def receive_wheel_command(self, left_rad_s: float, right_rad_s: float, robot: int = 0) -> str:
        """A wheel command from the controller, through the scenario's command delay and loss:
        ``now`` (held from now on, as :meth:`apply_wheel_command`), ``due`` (at this tick's physics
        steps, after earlier delayed ones), ``delayed`` (at a later tick) or ``lost`` (never)."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel command must be finite, got ({left_rad_s}, {right_rad_s})")
        channel = self._dist[robot].channel if self._dist is not None else None
        if channel is None:
            self._slots[robot].robot.command(left_rad_s, right_rad_s)
            return "now"
        fate = channel.arrive(self.tick, left_rad_s, right_rad_s)
        if fate == "now":
            self._slots[robot].robot.command(left_rad_s, right_rad_s)
        elif fate == "lost":
            self._dist[robot].count("commands_lost")  # type: ignore[index]  # not None: channel is set
        elif fate == "delayed":
            self._dist[robot].count("commands_delayed")  # type: ignore[index]
        return fate

    def odometry_withheld(self, robot: int = 0) -> bool:
        """Whether this tick's odometry of robot ``robot`` is lost (``odometry_loss``): not published."""
        return self._dist is not None and self._dist[robot].withheld

    def take_disturbances(self, robot: int = 0) -> Tally | None:
        """What the disturbances did to robot ``robot`` since the last call (None: nothing)."""
        if self._dist is None or not self._dist[robot].tally.any():
            return None
        return self._dist[robot].tally.take()

    def disturbance_totals(self, robot: int = 0) -> dict[str, int]:
        """What the disturbances did to robot ``robot`` since the engine was made."""
        return self._dist[robot].total.as_dict() if self._dist is not None else Tally().as_dict()

    def wheel_target(self, robot: int = 0) -> tuple[float, float]:
        """The (saturated) wheel speed targets [rad/s] robot ``robot`` currently holds."""
        return self._slots[robot].robot.target

    def step_tick(self) -> tuple[Contact, ...]:
        """Advance exactly one control tick. Returns contacts that began during it (new labels per robot)."""
        cid, slots = self._cid, self._slots
        steps = self._schedule[self.tick % len(self._schedule)]
        tick_s = steps * self._dt
        step_simulation = p.stepSimulation
        pushing = self._disturb_before(steps) if self._dist is not None else None
        # The motors' set-points before each physics step (they depend on nothing the physics does).
        ramps = []
        watched = []  # robots that can touch something this tick: a contact query after every step
        for i, slot in enumerate(slots):
            robot = slot.robot
            if robot.setpoint != robot.target:
                ramps.append((robot, robot.ramp(steps, self._dt)))
            if slot.touching or self._may_touch(slot, tick_s):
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
            slot.wheels = wheels = slot.robot.wheels()
            slot.odometer.read(wheels.left_angle_rad, wheels.right_angle_rad, elapsed_s)
            slot.truth = None
        if self.gui:
            for i, trail in enumerate(self._trails):
                truth = self.ground_truth(i)
                trail.add(truth.x, truth.y)
        if self._dist is not None:
            for dist in self._dist:
                dist.withheld = dist.gate.withheld(self.tick)
                if dist.withheld:
                    dist.count("odometry_lost")
        return tuple(begun)

    def show_plan(self, robot: int, points: Sequence[tuple[float, float]]) -> None:
        """Draw robot ``robot``'s planned path through ``points`` in the GUI in place of the one
        drawn before (nothing without a GUI; an empty sequence clears it)."""
        if self.gui:
            self._plans[robot].show(points)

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
        for slot, dist in zip(self._slots, self._dist, strict=True):
            if dist.channel is not None:
                due = dist.channel.due(self.tick)
                if due is not None:
                    slot.robot.command(*due)
            if dist.friction:
                self._floor_under(slot, dist)
            for start, end, (fx, fy) in dist.pushes:
                if start < first + steps and end > first:
                    if plan is None:
                        plan = [[] for _ in range(steps)]
                    for k in range(max(start - first, 0), min(end - first, steps)):
                        plan[k].append((slot.robot.body, fx, fy))
                    if first <= start:
                        dist.count("pushes")
        return plan

    def _push(self, forces: list[tuple[int, float, float]]) -> None:
        """Apply each push's force at its robot's base (centre of mass) for the next physics step."""
        cid = self._cid
        for body, fx, fy in forces:
            com = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
            p.applyExternalForce(body, -1, (fx, fy, 0.0), com, p.WORLD_FRAME, physicsClientId=cid)

    def _floor_under(self, slot: _Slot, dist: _Disturbed) -> None:
        """Each wheel's friction: the patch's under its centre (the last listed wins), else the URDF's.
        Bullet multiplies the two bodies' coefficients, so a wheel on a patch gets mu / floor's."""
        cid, body = self._cid, slot.robot.body
        states = p.getLinkStates(body, slot.robot.wheel_joints, physicsClientId=cid)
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
                joint = slot.robot.wheel_joints[w]
                p.changeDynamics(body, joint, lateralFriction=mu, physicsClientId=cid)
                dist.friction[w] = (urdf_mu, mu)
        if on_patch:
            dist.count("floor_patch_ticks")

    def _steps_watched(
        self,
        steps: int,
        ramps: list[tuple[SimRobot, list[tuple[float, float] | None]]],
        watched: list[tuple[int, _Slot]],
        pushing: list[list[tuple[int, float, float]]] | None = None,
    ) -> list[Contact]:
        """The physics steps of a tick in which some robots can touch something: after every
        step one ``getContactPoints(bodyA=robot)`` per watched robot; sets their contact state."""
        cid, labels = self._cid, self._labels
        get_contacts, step_simulation = p.getContactPoints, p.stepSimulation
        touching = {i: set(slot.touching) for i, slot in watched}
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
                body = slot.robot.body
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
            slot.touching = frozenset(touching[i])
            slot.contacts = tuple(contacts[i])
        return begun

    def _may_touch(self, slot: _Slot, tick_s: float) -> bool:
        """Whether a wall, an obstacle or another robot lies in the broadphase within reach of this
        robot during the next ``tick_s`` seconds (if not, no contact can arise in the tick)."""
        truth = slot.truth
        if truth is None:  # the state as of the last tick: what ground_truth() would read
            truth = slot.truth = slot.robot.state()
        speed = math.hypot(truth.vx, truth.vy) + CONTACT_SPEED_SLACK_M_S
        r = slot.robot.reach_m + CONTACT_SLACK_M + speed * tick_s
        near = p.getOverlappingObjects(
            (truth.x - r, truth.y - r, -1e3), (truth.x + r, truth.y + r, 1e3), physicsClientId=self._cid
        )
        # The broadphase also lists the robot's own links and the ground: anything else is near.
        return bool(near) and any(uid not in self._quiet_of[slot.robot.body] for uid, _link in near)

    # -- reading ----------------------------------------------------------------------------
    def odometry(self, robot: int = 0) -> OdometryState:
        """Encoder dead reckoning as of the last tick."""
        o = self._slots[robot].odometer
        return OdometryState(o.pose.x, o.pose.y, o.pose.yaw, o.v_m_s, o.w_rad_s)

    def ground_truth(self, robot: int = 0) -> BodyState:
        """True pose and twist of the axle midpoint as of the last tick."""
        slot = self._slots[robot]
        if slot.truth is None:
            slot.truth = slot.robot.state()
        return slot.truth

    def wheels(self, robot: int = 0) -> WheelState:
        """Wheel joint angles and measured speeds as of the last tick."""
        return self._slots[robot].wheels

    def contacts(self, robot: int = 0) -> tuple[Contact, ...]:
        """The robot's contacts with walls, obstacles and other robots after the last physics step."""
        return self._slots[robot].contacts

    def scan(self, robot: int = 0) -> Scan:
        """A lidar sweep from the robot's current true pose."""
        scan = self._lidar.scan(self.ground_truth(robot).pose)
        sigma = self.disturbances.lidar_noise_m
        if sigma and self._dist is not None:
            # every beam draws (a fixed count per sweep); only returns are noisy, misses stay range_max
            noise = self._dist[robot].lidar_rng.normal(0.0, sigma, len(scan.ranges))
            noisy = np.clip(np.asarray(scan.ranges) + noise, scan.range_min_m, scan.range_max_m)
            ranges = np.where(np.asarray(scan.hit), noisy, scan.range_max_m)
            scan = dataclasses.replace(scan, ranges=tuple(ranges.tolist()))
        return scan

    # -- placing ----------------------------------------------------------------------------
    def reset(self, pose: PlanarPose | None = None, robot: int = 0) -> None:
        """Every robot at rest at its start pose (robot ``robot`` at ``pose`` if given), wheels
        commanded to zero, odometry restarted there, contact state cleared, tick and time back to zero."""
        self.tick = 0
        self.physics_steps = 0
        for dist in self._dist or ():
            if dist.channel is not None:
                dist.channel.clear()
            dist.tally.take()
            dist.withheld = False
        for index, slot in enumerate(self._slots):
            target = _planar(pose) if (pose is not None and index == robot) else slot.start
            self._place(slot, target)
            slot.robot.command(0.0, 0.0)
            w = slot.wheels
            slot.odometer.reset(target, (w.left_angle_rad, w.right_angle_rad))

    def teleport(self, pose: PlanarPose, *, reset_odometry: bool = False, robot: int = 0) -> None:
        """Move the robot to ``pose`` at rest, keeping its wheel command. The encoders do not see a
        teleport, so odometry keeps its old estimate unless ``reset_odometry``."""
        target = _planar(pose)
        slot = self._slots[robot]
        self._place(slot, target)
        if reset_odometry:
            w = slot.wheels
            slot.odometer.reset(target, (w.left_angle_rad, w.right_angle_rad))

    @staticmethod
    def _place(slot: _Slot, pose: PlanarPose) -> None:
        slot.robot.place(pose)
        slot.wheels = slot.robot.wheels()
        slot.truth = None
        slot.touching = frozenset()
        slot.contacts = ()

    def load(self, world: World, start_poses: Sequence[PlanarPose]) -> None:
        """Replace the world and start poses (one per robot) in the same client; the robots
        restart at their starts."""
        self._load(world, start_poses)
