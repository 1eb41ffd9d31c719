"""The planner core is pure: importing it (and planning) loads neither pybullet nor zenoh."""

from __future__ import annotations

import subprocess
import sys


def test_planner_imports_neither_pybullet_nor_zenoh():
    code = (
        "import sys, turnpath_hil.planner, turnpath_hil.geometry, turnpath_hil.scenegen, turnpath_hil.viz\n"
        "from turnpath_hil.world import Bounds, World\n"
        "turnpath_hil.planner.plan_path(World(Bounds(0, 0, 2, 2)), (0.5, 0.5), (1.5, 1.5), 0.2)\n"
        "bad = [m for m in ('pybullet', 'zenoh', 'matplotlib') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
