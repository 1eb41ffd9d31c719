"""Every Zenoh key expression, in one place. ``docs/protocol.md`` lists them with rates and QoS.

Robot-specific keys carry the robot's namespace so several robots can share one network::

    <prefix>/<robot>/cmd/wheels       <prefix>/sim/clock
    <prefix>/<robot>/odom             <prefix>/sim/srv/<service>
    ...                               <prefix>/alive/sim
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from turnpath_hil.limits import MAX_NAME_CHARS

__all__ = ["DEFAULT_PREFIX", "DEFAULT_ROBOT", "Keys", "bus_namespace"]

DEFAULT_PREFIX = "turnpath"
DEFAULT_ROBOT = "robot"
_CHUNK = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")


def bus_namespace(name: str, rename: str = DEFAULT_ROBOT) -> str:
    """The bus namespace ``N`` of a scenario's robot called ``name``: its name, except that the
    robot a file does not name (called ``robot``, :data:`DEFAULT_ROBOT`) is served as ``rename``
    (``--robot``). The one rule of the simulator, the launcher and ``run``.

    >>> bus_namespace("robot", "r9"), bus_namespace("r2", "r9")
    ('r9', 'r2')
    """
    return rename if name == DEFAULT_ROBOT else name


@dataclass(frozen=True)
class Keys:
    """Key names for one robot under one prefix.

    >>> Keys("t1", "r2").odom
    't1/r2/odom'
    """

    prefix: str = DEFAULT_PREFIX
    robot: str = DEFAULT_ROBOT

    def __post_init__(self) -> None:
        for name, value in (("prefix", self.prefix), ("robot", self.robot)):
            if not _CHUNK.match(value):
                raise ValueError(f"{name} must be letters, digits, '_', '-' separated by '/', got {value!r}")
            if len(value) > MAX_NAME_CHARS:
                raise ValueError(f"{name} must be at most {MAX_NAME_CHARS} characters, got {len(value)}")

    def _r(self, leaf: str) -> str:
        return f"{self.prefix}/{self.robot}/{leaf}"

    def for_robot(self, robot: str) -> Keys:
        return Keys(self.prefix, robot)

    # controller -> simulator
    @property
    def cmd_wheels(self) -> str:
        return self._r("cmd/wheels")

    @property
    def cmd_twist(self) -> str:
        return self._r("cmd/twist")

    # simulator -> all
    @property
    def odom(self) -> str:
        return self._r("odom")

    @property
    def ground_truth(self) -> str:
        return self._r("ground_truth")

    @property
    def contacts(self) -> str:
        return self._r("contacts")

    @property
    def scan(self) -> str:
        return self._r("scan")

    @property
    def watchdog(self) -> str:
        return self._r("watchdog")

    @property
    def disturbance(self) -> str:
        return self._r("disturbance")

    @property
    def teleport(self) -> str:
        return self._r("srv/teleport")

    @property
    def robot_service(self) -> str:
        """The robot's description (RobotDescription), served by the simulator."""
        return self._r("srv/robot")

    @property
    def robot_urdf_service(self) -> str:
        """The robot's URDF text (RobotUrdf), served by the simulator on request."""
        return self._r("srv/robot/urdf")

    @property
    def clock(self) -> str:
        return f"{self.prefix}/sim/clock"

    def sim_service(self, name: str) -> str:
        """reset, pause, resume, step, load, status, world."""
        return f"{self.prefix}/sim/srv/{name}"

    @property
    def alive_sim(self) -> str:
        return f"{self.prefix}/alive/sim"

    # planner
    @property
    def goal(self) -> str:
        return self._r("goal")

    @property
    def path(self) -> str:
        return self._r("path")

    def path_part(self, part: int) -> str:
        """Where part ``part`` of the path is published (PathPart).

        >>> Keys("t1", "r2").path_part(3)
        't1/r2/path/part/3'
        """
        return self._r(f"path/part/{part}")

    @property
    def path_parts(self) -> str:
        """Every part of the path: subscribe to it, or query it for the latest path's parts."""
        return self._r("path/part/*")

    @property
    def plan_service(self) -> str:
        return f"{self.prefix}/planner/srv/plan"

    @property
    def planner_status(self) -> str:
        return f"{self.prefix}/planner/status"

    @property
    def alive_planner(self) -> str:
        return f"{self.prefix}/alive/planner"

    # the launcher (turnpath-hil run) and its recorder
    @property
    def run_info(self) -> str:
        return f"{self.prefix}/run/info"

    @property
    def run_end(self) -> str:
        return f"{self.prefix}/run/end"

    @property
    def alive_recorder(self) -> str:
        return f"{self.prefix}/alive/recorder"

    @property
    def alive_viewer(self) -> str:
        return f"{self.prefix}/alive/viewer"

    # controller
    @property
    def controller_status(self) -> str:
        return self._r("controller/status")

    @property
    def alive_controller(self) -> str:
        return self._r("alive/controller")
