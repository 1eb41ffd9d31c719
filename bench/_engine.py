"""What the benchmarks that time the engine share: the wheel command they drive, and the timing."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

#: Wheel speeds [rad/s] of every engine run: a right-hand circle of R = 0.24 m at 0.2 m/s that stays
#: clear of the walls and obstacles from fig9a's start (contacts would cost extra time per step).
CIRCLE = (8.0, 4.0)


def fastest_s(sim: Any, run: Callable[[], None], clock: Callable[[], float] = time.perf_counter) -> float:
    """Seconds (by ``clock``) of the fastest of 3 calls of ``run()``, each from ``sim.reset()``
    with every robot's wheels commanded to :data:`CIRCLE`."""
    best = math.inf
    for _ in range(3):
        sim.reset()
        for robot in sim.robots:
            robot.apply_wheel_command(*CIRCLE)
        t0 = clock()
        run()
        best = min(best, clock() - t0)
    return best
