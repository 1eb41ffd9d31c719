"""What ``turnpath-hil run`` (and :func:`turnpath_hil.launch`) can be told: :class:`RunConfig`,
frozen and validated on construction, the defaults in one place (the CLI's argparse defaults
are read from here). Pure: no zenoh, no processes."""

from __future__ import annotations

import math
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from turnpath_hil.bus.keys import DEFAULT_ROBOT, Keys, bus_namespace

__all__ = ["RunConfig"]


@dataclass(frozen=True)
class RunConfig:
    """Everything ``run`` can be told, validated on construction; the CLI's defaults come from here."""

    speed_m_s: float = 0.25  # cruise speed of our controller [m/s]; also the time limit's speed
    goal: tuple[float, float] | None = None  # overrides the scenario's goal [m]
    timeout_s: float | None = None  # [sim s] of the drive; None: expect.max_time, else from the plan
    wall_timeout_s: float = 300.0  # [wall s] for the whole run
    start_timeout_s: float = 30.0  # [wall s] for every part to come up
    path_grace_s: float = 1.0  # [wall s] for a controller that publishes no status to take its path
    tick_deadline_s: float = 2.0  # [wall s] lockstep wait for a tick's command (the sim's --tick-deadline)
    on_miss: Literal["hold", "zero"] = "hold"  # a missed tick holds the last command, or zeroes it
    port: int | None = None  # hub port on 127.0.0.1; None: the OS picks one as it binds
    prefix: str | None = None  # key prefix; None: a fresh one for this run
    robot: str = DEFAULT_ROBOT  # the namespace of the robot a scenario file does not name (bus_name)
    realtime: bool = False
    gui: bool = False
    sim: Literal["internal", "external"] = "internal"
    planner: Literal["internal", "external"] = "internal"
    controller: Literal["internal", "external"] = "internal"
    external_controllers: tuple[str, ...] = ()  # robots whose controller is outside code
    log_dir: Path | None = None  # each child's log as DIR/<role>.log (else a private temp dir)
    record: Path | None = None  # write the run to this MCAP file (turnpath-hil record as a child)
    view_port: int | None = None  # serve the run live over the Foxglove WebSocket protocol on 127.0.0.1
    child_log_level: str = "WARNING"
    progress: bool = False  # a progress line on stderr
    seed: int = 0  # seed of the scenario's random disturbances (turnpath-hil sim --seed)

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "wall_timeout_s", "start_timeout_s", "path_grace_s", "tick_deadline_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"RunConfig.{name} must be a positive finite number, got {value!r}")
        if self.timeout_s is not None and not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"RunConfig.timeout_s must be positive and finite, got {self.timeout_s!r}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**63):
            raise ValueError(f"RunConfig.seed must be an integer in 0..2**63-1, got {self.seed!r}")
        if self.view_port is not None and not 1 <= self.view_port <= 65535:
            raise ValueError(f"RunConfig.view_port must be in 1..65535, got {self.view_port!r}")
        if self.port is not None and not 1 <= self.port <= 65535:
            raise ValueError(f"RunConfig.port must be in 1..65535, got {self.port!r}")
        if self.goal is not None and not all(math.isfinite(v) for v in self.goal):
            raise ValueError(f"RunConfig.goal must be finite, got {self.goal!r}")
        if self.on_miss not in ("hold", "zero"):
            raise ValueError(f"RunConfig.on_miss must be hold or zero, got {self.on_miss!r}")
        for name in ("sim", "planner", "controller"):
            if getattr(self, name) not in ("internal", "external"):
                raise ValueError(
                    f"RunConfig.{name} must be internal or external, got {getattr(self, name)!r}"
                )
        Keys(self.prefix or "p", self.robot)  # raises ValueError for a bad prefix or robot name

    def bus_name(self, name: str) -> str:
        """The namespace on the bus of a scenario's robot called ``name``: the robot a file does
        not name is called ``robot`` (:data:`~turnpath_hil.bus.keys.DEFAULT_ROBOT`) and runs as
        ``self.robot`` (``--robot``); a named robot keeps its name.

        >>> cfg = RunConfig(robot="r9")
        >>> cfg.bus_name("robot"), cfg.bus_name("r2")
        ('r9', 'r2')
        """
        return bus_namespace(name, self.robot)

    def goal_of(self, name: str, goal: tuple[float, float] | None) -> tuple[float, float] | None:
        """The goal of the scenario's robot ``name`` (file name, before :meth:`bus_name`):
        ``self.goal`` (``--goal``) replaces the goal of the robot the file does not name."""
        return self.goal if self.goal is not None and name == DEFAULT_ROBOT else goal

    def run_keys(self) -> Keys:
        """The keys of a run with this configuration: ``prefix``, or a fresh ``turnpath-<8 hex>``."""
        return Keys(self.prefix or f"turnpath-{secrets.token_hex(4)}", self.robot)
