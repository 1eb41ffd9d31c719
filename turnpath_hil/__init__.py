"""turnpath-hil: turning-point path planning with a PyBullet robot in the loop over Eclipse Zenoh.

The library (``import turnpath_hil as th``; docs/api.md)::

    sc = th.load_scenario("paper/fig9a")                    # Scenario (SI units): bundled name or file
    path = th.plan(sc)                                      # PlannedPath | NoPath
    summary = th.simulate(sc)                               # RunSummary, in one process, no network
    summary = th.simulate(sc, controller=my_step)           # your controller as a Python callable
    with th.launch(sc, controller="external") as run:       # the processes of `turnpath-hil run`
        start_my_controller(run.endpoint, run.prefix)
        summary = run.wait(timeout=120)

Layout (each part its own OS process under ``run``, talking only over Zenoh):

- :mod:`turnpath_hil.world`, :mod:`turnpath_hil.scenario`: the shared world model and its YAML files;
- :mod:`turnpath_hil.kinematics`: the differential-drive kinematics of §2 (eq. 8-12),
  ``PlanarPose`` and ``Twist``, the one planar pose and the one twist type, pure;
- :mod:`turnpath_hil.run_config`: ``RunConfig``, every option of ``run``/``launch``, pure;
- :mod:`turnpath_hil.geometry`, :mod:`turnpath_hil.planner`: the turning-point planner (pure);
- :mod:`turnpath_hil.control`: the turning-mode controller (pure);
- :mod:`turnpath_hil.verdict`: the verdict and metrics of a run from ground truth (pure);
- :mod:`turnpath_hil.sim`: the PyBullet world and robot, and the simulator's loop (no networking);
- :mod:`turnpath_hil.bus`: Zenoh sessions, key names and the typed wire messages;
- :mod:`turnpath_hil.nodes`: the thin process shells (simulator, planner, controller, recorder, ...);
- :mod:`turnpath_hil.launcher`: the launcher side of ``run`` (child processes, bus monitors, the
  stack, one scenario's drive, warm workers, the ``Launch`` handle);
- :mod:`turnpath_hil.cli`: the ``turnpath-hil`` command.

Names are imported when first used, so ``import turnpath_hil`` loads neither pybullet nor zenoh.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: The one source of the version: pyproject.toml reads it (``[tool.setuptools.dynamic]``), and
#: ``turnpath-hil --version`` prints it. CHANGELOG.md lists what each version changed.
__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    "Bounds": "turnpath_hil.world",
    "CircleObstacle": "turnpath_hil.world",
    "ControlParams": "turnpath_hil.control",
    "ControllerInput": "turnpath_hil.inprocess",
    "ControllerState": "turnpath_hil.control",
    "Expect": "turnpath_hil.verdict",
    "Interrupted": "turnpath_hil.errors",
    "Launch": "turnpath_hil.launcher.handle",
    "MessageError": "turnpath_hil.errors",
    "NoPath": "turnpath_hil.planner",
    "NodeError": "turnpath_hil.errors",
    "PathTrack": "turnpath_hil.control",
    "PlanarPose": "turnpath_hil.kinematics",
    "PlannedPath": "turnpath_hil.planner",
    "PolygonObstacle": "turnpath_hil.world",
    "RecordingError": "turnpath_hil.errors",
    "RobotModel": "turnpath_hil.robot_model",
    "RobotModelError": "turnpath_hil.errors",
    "RobotSummary": "turnpath_hil.verdict",
    "RunConfig": "turnpath_hil.run_config",
    "RunSummary": "turnpath_hil.verdict",
    "Scenario": "turnpath_hil.scenario",
    "ScenarioError": "turnpath_hil.errors",
    "ServiceError": "turnpath_hil.errors",
    "SimEngine": "turnpath_hil.sim.engine",
    "TurnpathError": "turnpath_hil.errors",
    "Twist": "turnpath_hil.kinematics",
    "WheelSpeeds": "turnpath_hil.inprocess",
    "World": "turnpath_hil.world",
    "control_step": "turnpath_hil.control",
    "launch": "turnpath_hil.launcher.handle",
    "load_robot_model": "turnpath_hil.robot_model",
    "load_scenario": "turnpath_hil.scenario",
    "parse_scenario": "turnpath_hil.scenario",
    "plan": "turnpath_hil._api",
    "simulate": "turnpath_hil.inprocess",
}

__all__ = [
    "Bounds",
    "CircleObstacle",
    "ControlParams",
    "ControllerInput",
    "ControllerState",
    "Expect",
    "Interrupted",
    "Launch",
    "MessageError",
    "NoPath",
    "NodeError",
    "PathTrack",
    "PlanarPose",
    "PlannedPath",
    "PolygonObstacle",
    "RecordingError",
    "RobotModel",
    "RobotModelError",
    "RobotSummary",
    "RunConfig",
    "RunSummary",
    "Scenario",
    "ScenarioError",
    "ServiceError",
    "SimEngine",
    "TurnpathError",
    "Twist",
    "WheelSpeeds",
    "World",
    "__version__",
    "control_step",
    "launch",
    "load_robot_model",
    "load_scenario",
    "parse_scenario",
    "plan",
    "simulate",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'turnpath_hil' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # next time without the hook
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from turnpath_hil._api import plan
    from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step
    from turnpath_hil.errors import (
        Interrupted,
        MessageError,
        NodeError,
        RecordingError,
        RobotModelError,
        ScenarioError,
        ServiceError,
        TurnpathError,
    )
    from turnpath_hil.inprocess import ControllerInput, WheelSpeeds, simulate
    from turnpath_hil.kinematics import PlanarPose, Twist
    from turnpath_hil.launcher.handle import Launch, launch
    from turnpath_hil.planner import NoPath, PlannedPath
    from turnpath_hil.robot_model import RobotModel, load_robot_model
    from turnpath_hil.run_config import RunConfig
    from turnpath_hil.scenario import Scenario, load_scenario, parse_scenario
    from turnpath_hil.sim.engine import SimEngine
    from turnpath_hil.verdict import Expect, RobotSummary, RunSummary
    from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World
