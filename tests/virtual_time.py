"""The virtual clock and inbox that the in-memory buses of the loop tests share
(``tests/sim/membus.py``, ``tests/planner/membus.py``).

Time moves only when the loop waits on an empty inbox: a wait of ``timeout`` seconds jumps the
clock to the next scheduled delivery or by ``timeout``, whichever comes first; handling takes no
time. Past ``horizon_s`` of virtual time the inbox sets ``stop``.
"""

from __future__ import annotations

import heapq
import itertools
import threading
from collections import deque
from typing import Any


class VirtualInbox:
    """A loop's clock and inbox on virtual time; :meth:`_arrive` says what a due item does."""

    def __init__(self, *, horizon_s: float) -> None:
        self.now = 0.0
        self.horizon_s = horizon_s
        self.stop = threading.Event()
        self._ready: deque[Any] = deque()
        self._scheduled: list[tuple[float, int, Any]] = []
        self._seq = itertools.count()

    def clock(self) -> float:
        return self.now

    def at(self, when: float, item: Any) -> None:
        """Deliver ``item`` at virtual time ``when`` (through :meth:`_arrive`)."""
        heapq.heappush(self._scheduled, (when, next(self._seq), item))

    def send(self, item: Any, delay_s: float = 0.0) -> None:
        """Deliver ``item`` ``delay_s`` virtual seconds from now."""
        self.at(self.now + delay_s, item)

    def _arrive(self, item: Any) -> None:
        self._ready.append(item)

    def _release(self) -> None:
        while self._scheduled and self._scheduled[0][0] <= self.now:
            self._arrive(heapq.heappop(self._scheduled)[2])

    def get(self, timeout: float) -> Any:
        self._release()
        if not self._ready:
            until = self.now + timeout
            if self._scheduled and self._scheduled[0][0] <= until:
                self.now = max(self.now, self._scheduled[0][0])
                self._release()
            else:
                self.now = until
                if self.now > self.horizon_s:
                    self.stop.set()
        return self._ready.popleft() if self._ready else None

    def get_nowait(self) -> Any:
        self._release()
        return self._ready.popleft() if self._ready else None

    def pending(self) -> int:
        self._release()
        return len(self._ready)
