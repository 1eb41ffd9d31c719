"""The controller core is pure: importing it and running a control step loads neither pybullet nor zenoh."""

from __future__ import annotations

import subprocess
import sys


def test_controller_core_imports_neither_pybullet_nor_zenoh() -> None:
    code = (
        "import sys\n"
        "from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step\n"
        "from turnpath_hil.planner.path import LineSegment\n"
        "from turnpath_hil.robot_model import load_robot_model\n"
        "track = PathTrack.of([LineSegment((0.0, 0.0), (1.0, 0.0))])\n"
        "params = ControlParams.for_robot(load_robot_model())\n"
        "from turnpath_hil.kinematics import PlanarPose\n"
        "out, _ = control_step(ControllerState(), PlanarPose(0.0, 0.0, 0.0), track, params)\n"
        "assert out.left_rad_s > 0 and out.right_rad_s > 0\n"
        "bad = [m for m in ('pybullet', 'zenoh') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
