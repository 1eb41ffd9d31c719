"""The models behind a scenario's ``disturbances:`` block, without PyBullet (the engine applies them).

Randomness. Every draw comes from numpy Generators made from the run's seed (``--seed``): the
encoder model draws from the engine's generator (one for all robots, robot by robot each tick, as
without this block), and each robot has one generator per stream (commands, odometry, lidar),
spawned from it in a fixed order. Separate streams keep a run reproducible where one shared
generator could not be: several robots' commands reach the simulator in any order, and a lidar
sweep is only cast while something listens to it; neither changes another stream's draws.

Per robot and tick (docs/scenarios.md has the reference):

* a wheel command draws its loss (``command_loss``), then its jitter (0..``command_delay_jitter_ticks``),
  both whenever the item is set, lost or not, so one command's fate never shifts the next one's;
  it takes effect ``command_delay_ticks`` + jitter ticks after the tick it arrived at, never before
  an earlier command (:class:`CommandChannel`);
* the odometry of every tick but tick 0 (the one that starts a run) is withheld with probability
  ``odometry_loss`` (:class:`OdometryGate`);
* a push is an interval of physics steps (:func:`push_steps`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from turnpath_hil.disturbances import DISTURBANCE_COUNTS

__all__ = ["CommandChannel", "OdometryGate", "Tally", "push_steps"]


@dataclass
class Tally:
    """What one robot's disturbances did: since the last :meth:`take` and in total."""

    commands_delayed: int = 0
    commands_lost: int = 0
    odometry_lost: int = 0
    pushes: int = 0
    floor_patch_ticks: int = 0

    def add(self, name: str, n: int = 1) -> None:
        setattr(self, name, getattr(self, name) + n)

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in DISTURBANCE_COUNTS}

    def any(self) -> bool:
        return any(getattr(self, name) for name in DISTURBANCE_COUNTS)

    def take(self) -> Tally:
        """These counts, and zero them (what happened since the last take)."""
        out = Tally(**self.as_dict())
        for name in DISTURBANCE_COUNTS:
            setattr(self, name, 0)
        return out


class CommandChannel:
    """One robot's wheel commands between their arrival and their effect: delay, jitter, loss.

    >>> ch = CommandChannel(delay_ticks=2, jitter_ticks=0, loss=0.0, rng=np.random.default_rng(0))
    >>> ch.arrive(0, 1.0, 1.0), ch.due(1), ch.due(2)
    ('delayed', None, (1.0, 1.0))
    """

    def __init__(self, delay_ticks: int, jitter_ticks: int, loss: float, rng: np.random.Generator) -> None:
        self._delay = delay_ticks
        self._jitter = jitter_ticks
        self._loss = loss
        self._rng = rng
        self._queue: deque[tuple[int, float, float]] = deque()  # (effect tick, left, right), in order
        self._last_effect = -1

    def arrive(self, tick: int, left: float, right: float) -> str:
        """A command arriving at ``tick``: ``lost``; ``now``: nothing waits before it, the caller
        applies it at once; ``due``: queued behind earlier ones, it takes effect at this tick's
        physics steps; ``delayed``: queued for a later tick. :meth:`due` hands queued ones out."""
        lost = bool(self._loss) and float(self._rng.random()) < self._loss
        jitter = int(self._rng.integers(0, self._jitter + 1)) if self._jitter else 0
        if lost:
            return "lost"
        effect = max(tick + self._delay + jitter, self._last_effect)  # never before an earlier one
        self._last_effect = effect
        if effect <= tick and not self._queue:
            return "now"
        self._queue.append((effect, left, right))
        return "delayed" if effect > tick else "due"

    def due(self, tick: int) -> tuple[float, float] | None:
        """The command taking effect at ``tick`` (the latest one due), or None."""
        out = None
        queue = self._queue
        while queue and queue[0][0] <= tick:
            _, left, right = queue.popleft()
            out = (left, right)
        return out

    def clear(self) -> None:
        """Forget every queued command (the simulator was reset: time starts again at tick 0)."""
        self._queue.clear()
        self._last_effect = -1


class OdometryGate:
    """Whether a tick's odometry goes out: withheld with probability ``loss``, never at tick 0."""

    def __init__(self, loss: float, rng: np.random.Generator) -> None:
        self._loss = loss
        self._rng = rng

    def withheld(self, tick: int) -> bool:
        if not self._loss or tick == 0:
            return False
        return float(self._rng.random()) < self._loss


def push_steps(at_s: float, duration_s: float, physics_hz: int) -> tuple[int, int]:
    """The physics steps ``[first, end)`` a push acts in: step n (0-based, starting at time
    n / physics_hz) is pushed when ``at_s <= n / physics_hz < at_s + duration_s``.

    >>> push_steps(3.0, 0.2, 240)
    (720, 768)
    """
    first = math.ceil(at_s * physics_hz - 1e-9)
    end = math.ceil((at_s + duration_s) * physics_hz - 1e-9)
    return first, max(end, first + 1)
