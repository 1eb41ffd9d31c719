"""Turning-mode path following (pure): tracking geometry and the control law."""

from turnpath_hil.control.tracking import PathTrack, Projection, project
from turnpath_hil.control.turning_mode import ControllerState, ControlOutput, ControlParams, control_step

__all__ = [
    "ControlOutput",
    "ControlParams",
    "ControllerState",
    "PathTrack",
    "Projection",
    "control_step",
    "project",
]
