"""An in-memory bus with a virtual clock for unit tests of :class:`~turnpath_hil.planner.service.PlannerLoop`.

It is the loop's inbox, outbox and clock at once, and the simulator's world service (it answers
each world request with :attr:`MemoryBus.serving` after ``world_latency_s``, or never when that
is None). Time moves only when the loop waits on an empty inbox: a wait jumps the clock to the
next scheduled delivery or by its timeout, whichever comes first; handling takes no time. The
:class:`VirtualWorker` plans with the real planner but on virtual time: each job takes
``plan_s(job)`` virtual seconds (and reports that as its ``planning_ms``), one job at a time, so
a test can assert the exact time of every path and status, and two runs are identical.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from tests.virtual_time import VirtualInbox
from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.messages import GoalRequest, Odometry, PathMessage, PathPart, PlannerStatus, RunEnd
from turnpath_hil.planner.service import (
    GoalIn,
    InboxItem,
    OdomIn,
    PlanDone,
    PlanJob,
    PlanRunner,
    QueryIn,
    RunEndIn,
    Topic,
    WorldReply,
)


def intersects(a: str, b: str) -> bool:
    """Whether two key expressions of plain chunks, ``*`` (one chunk) and ``**`` (any number of
    chunks) meet: Zenoh's rule for these, which is all the tests ask.

    >>> intersects("t/r/path/part/*", "t/r/path/part/2"), intersects("t/**", "t/r/path")
    (True, True)
    >>> intersects("t/r/path", "t/r"), intersects("t/r/path/part/*", "t/r/path")
    (False, False)
    """
    return _meet(tuple(a.split("/")), tuple(b.split("/")))


def _meet(a: tuple[str, ...], b: tuple[str, ...]) -> bool:
    if not a or not b:
        return all(chunk == "**" for chunk in a + b)
    if a[0] == "**":
        return _meet(a[1:], b) or _meet(a, b[1:])
    if b[0] == "**":
        return _meet(a, b[1:]) or _meet(a[1:], b)
    return (a[0] == b[0] or "*" in (a[0], b[0])) and _meet(a[1:], b[1:])


@dataclass(frozen=True)
class Published:
    """One message the loop published: when (virtual seconds), where and what."""

    at: float
    topic: Topic
    message: Any


@dataclass(frozen=True)
class Answer:
    """One reply to a query (``error`` None) or an error reply (``key`` and ``message`` None)."""

    at: float
    query: QueryIn
    key: str | None
    message: Any
    error: str | None = None


class MemoryBus(VirtualInbox):
    """Inbox + outbox + virtual clock + world service. Past ``horizon_s`` the bus sets ``stop``."""

    def __init__(
        self, *, horizon_s: float = 30.0, serving: bytes | None = None, world_latency_s: float = 0.0
    ) -> None:
        super().__init__(horizon_s=horizon_s)
        self.serving = serving  # what the world service answers (None: nobody answers)
        self.world_latency_s = world_latency_s
        self.published: list[Published] = []
        self.answers: list[Answer] = []
        self.finished: list[tuple[float, QueryIn]] = []
        self.asks: list[tuple[float, int]] = []  # (virtual time, request) of each world request

    # -- the loop's inbox and outbox -------------------------------------------------------------
    def _arrive(self, item: InboxItem | Callable[[], None]) -> None:
        if callable(item):
            item()  # a worker's step: it delivers with deliver_now() and schedules the next one
        else:
            self._ready.append(item)

    def publish(self, topic: Topic, message: Any) -> None:
        self.published.append(Published(self.now, topic, message))

    def reply(self, query: QueryIn, key: str, message: Any) -> None:
        self.answers.append(Answer(self.now, query, key, message))

    def reject(self, query: QueryIn, text: str) -> None:
        self.answers.append(Answer(self.now, query, None, None, text))

    def finish(self, query: QueryIn) -> None:
        self.finished.append((self.now, query))

    def ask_world(self, request: int) -> None:
        self.asks.append((self.now, request))
        if self.serving is not None:
            self.send(WorldReply(request, self.serving), self.world_latency_s)

    # -- what a test sends (also send() and at(), a callable being run when due) ---------------
    def deliver_now(self, item: InboxItem) -> None:
        self._ready.append(item)

    def goal(self, x: float, y: float, seq: int, *, at: float) -> None:
        self.at(at, GoalIn(encode(GoalRequest(x, y, seq))))

    def odom(self, x: float, y: float, *, at: float, tick: int = 1) -> None:
        self.at(at, OdomIn(encode(Odometry(tick, tick * 0.02, x, y, 0.0, 0.0, 0.0, 0.0, 0.0))))

    def run_end(self, *, at: float) -> None:
        self.at(at, RunEndIn(encode(RunEnd("", "", (), 0))))

    def query(self, key: str, payload: bytes = b"", *, at: float) -> QueryIn:
        """A query on ``key``; its answers land in :attr:`answers`, its end in :attr:`finished`."""
        query = QueryIn(key, payload, next(self._seq), lambda other: intersects(key, other))
        self.at(at, query)
        return query

    # -- reading what came out -------------------------------------------------------------------
    def of(self, topic: Topic) -> list[Any]:
        return [p.message for p in self.published if p.topic == topic]

    def paths(self) -> list[PathMessage]:
        return self.of("path")

    def parts(self) -> list[PathPart]:
        return self.of("path_part")

    def statuses(self) -> list[tuple[float, str, int]]:
        """(virtual time, state, plans) of every status published."""
        out: list[PlannerStatus] = self.of("status")
        times = [p.at for p in self.published if p.topic == "status"]
        return [(t, s.state, s.plans) for t, s in zip(times, out, strict=True)]

    def answers_to(self, query: QueryIn) -> list[Answer]:
        return [a for a in self.answers if a.query is query]

    def times_finished(self, query: QueryIn) -> list[float]:
        return [t for t, q in self.finished if q is query]


class VirtualWorker:
    """The loop's worker on the bus's virtual clock: jobs in order, one at a time, each planned by
    the real :class:`PlanRunner` and delivered ``plan_s(job)`` virtual seconds after it started;
    a job ``skip`` says is stale when its turn comes is delivered unplanned at once (as the
    process's worker thread does). ``started`` lists (virtual time, goal_seq) of every job planned."""

    def __init__(self, bus: MemoryBus, plan_s: Callable[[PlanJob], float] = lambda job: 0.25) -> None:
        self.bus = bus
        self.plan_s = plan_s
        self.runner = PlanRunner()
        self.loaded: list[str] = []
        self.started: list[tuple[float, int]] = []
        self._queue: deque[tuple[PlanJob, Callable[[PlanJob], bool]]] = deque()
        self._busy = False

    def load(self, world: Any) -> None:
        self.loaded.append(world.name)
        self.runner.load(world)

    def submit(self, job: PlanJob, skip: Callable[[PlanJob], bool]) -> None:
        self._queue.append((job, skip))
        if not self._busy:
            self._next()

    def _next(self) -> None:
        self._busy = False
        while self._queue:
            job, skip = self._queue.popleft()
            if skip(job):
                self.bus.deliver_now(PlanDone(job, None))
                continue
            self.started.append((self.bus.now, job.goal_seq))
            done = self.runner.run(job, lambda _job: False)
            took = self.plan_s(job)
            if done.result is not None:  # the virtual duration, so that two runs are identical
                result = dataclasses.replace(done.result, planning_ms=took * 1e3)
                done = dataclasses.replace(done, result=result)
            self._busy = True

            def deliver(done: PlanDone = done) -> None:
                self.bus.deliver_now(done)
                self._next()

            self.bus.at(self.bus.now + took, deliver)
            return
