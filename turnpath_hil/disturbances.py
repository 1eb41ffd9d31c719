"""What a scenario's ``disturbances:`` block asks the simulator to do to a run (pure data, SI units).

Every item is optional and off by default; :class:`Disturbances` with its defaults changes nothing
(a scenario without the block runs bit for bit as before). The simulator applies them
(:mod:`turnpath_hil.sim.disturb`, the models; docs/scenarios.md, the reference), so a controller
outside this package is disturbed exactly like ours.

>>> Disturbances().active, Disturbances(command_loss=0.05).active
(False, True)
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DISTURBANCE_COUNTS", "Disturbances", "FloorPatch", "Push"]

#: What the simulator counts as applied, per robot (the summary's ``disturbances`` object, the
#: fields of a DisturbanceEvent), in this order.
DISTURBANCE_COUNTS = (
    "commands_delayed",
    "commands_lost",
    "odometry_lost",
    "pushes",
    "floor_patch_ticks",
)


@dataclass(frozen=True)
class Push:
    """An external force on one robot's base, in the world frame, for ``duration_s`` from ``at_s``."""

    robot: int  # index in Scenario.robots
    at_s: float  # [s] sim time the push begins
    force_n: tuple[float, float]  # [N] world frame (x, y)
    duration_s: float  # [s]


@dataclass(frozen=True)
class FloorPatch:
    """A region of the floor with its own friction coefficient (tyre on floor, Coulomb)."""

    polygon: tuple[tuple[float, float], ...]  # [m] open ring
    friction: float  # [-]


@dataclass(frozen=True)
class Disturbances:
    """The ``disturbances:`` block, validated (docs/scenarios.md). Every robot gets the same
    delay, loss and noise values (each with its own random draws); a push names its robot; floor
    patches belong to the world."""

    command_delay_ticks: int = 0  # a wheel command takes effect this many control ticks late
    command_delay_jitter_ticks: int = 0  # plus 0..N more, drawn per command; order kept
    command_loss: float = 0.0  # [0, 1] fraction of wheel commands never applied
    odometry_loss: float = 0.0  # [0, 1] fraction of odometry messages not published
    encoder_noise_rad: float = 0.0  # [rad] std of white noise per wheel per tick
    wheel_slip: float = 0.0  # [-] std of the relative slip the encoders do not see
    lidar_noise_m: float = 0.0  # [m] std of white noise on each lidar return
    pushes: tuple[Push, ...] = ()
    floor: tuple[FloorPatch, ...] = ()

    @property
    def commands_disturbed(self) -> bool:
        """Whether wheel commands go through the delay/loss model (else they apply at once)."""
        return bool(self.command_delay_ticks or self.command_delay_jitter_ticks or self.command_loss)

    @property
    def random(self) -> bool:
        """Whether any item draws random numbers (the run then depends on the seed)."""
        return bool(
            self.command_delay_jitter_ticks
            or self.command_loss
            or self.odometry_loss
            or self.encoder_noise_rad
            or self.wheel_slip
            or self.lidar_noise_m
        )

    @property
    def active(self) -> bool:
        """Whether any item is set."""
        return self != Disturbances()
