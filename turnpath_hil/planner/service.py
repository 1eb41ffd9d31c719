"""The planner service's semantics without a network: goals, superseding, statuses, queries.

:class:`PlannerLoop` is everything the planner process (``turnpath-hil planner``) does for one
robot (the namespace of its ``keys``) between bytes arriving and bytes leaving. It reads raw
payloads from an inbox (:class:`GoalIn`, :class:`OdomIn`, :class:`RunEndIn`, :class:`QueryIn`,
:class:`WorldReply`, :class:`PlanDone`, :data:`WAKE`), decodes them strictly (a malformed one is
rejected and counted, ``rejected:<key>:<reason>`` in the status), and hands typed outputs to an
:class:`Outbox`: messages to publish (a :data:`Topic`), replies to queries, and world requests.
Plans run on a :class:`Worker` (the process's :class:`PlanWorker` thread, or a test's virtual
one); their results come back through the inbox. The clock is injected, so the world poll, the
world request's time-out and the status period run on a virtual clock in tests
(tests/planner/test_service.py) and on ``time.monotonic`` in the Zenoh shell
``turnpath_hil.nodes.planner_node``, which only moves bytes.

The rules (docs/planner.md, "The planner service"):

* **Generations.** Each goal, each replan after a world change and each run end takes the next
  generation. A goal job's result is published only while its generation is the current one; a
  goal job that reaches the worker after a newer goal came is skipped unplanned
  (:meth:`PlannerLoop.is_stale`). Plan-service jobs are never stale.
* **Statuses.** ``waiting_world`` without a world, else ``planning`` while any job is with the
  worker, else ``ready``; published at start, on every change, after every finished job, and
  every ``poll_s``.
* **The world from the simulator** is asked every ``poll_s`` and for every new goal; the goal is
  planned once that request is answered (or given up after ``world_timeout_s``), on the world
  known then. The answer of a request makes the older requests moot; a late answer is ignored.

This module imports no zenoh (a test checks it).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Final, Literal, Protocol

from turnpath_hil.bus.codec import RejectCounter, decode
from turnpath_hil.bus.convert import path_message, world_of
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import (
    GoalRequest,
    Odometry,
    PathMessage,
    PathPart,
    PlannerStatus,
    PlanRequest,
    RunEnd,
    WorldMessage,
)
from turnpath_hil.bus.paging import path_parts
from turnpath_hil.errors import MessageError, TurnpathError
from turnpath_hil.planner.path import NoPath, PlannedPath

__all__ = [
    "WAKE",
    "GoalIn",
    "Inbox",
    "InboxItem",
    "OdomIn",
    "Outbox",
    "PlanDone",
    "PlanJob",
    "PlanRunner",
    "PlanWorker",
    "PlannerConfig",
    "PlannerLoop",
    "QueryIn",
    "RunEndIn",
    "Topic",
    "Worker",
    "WorldReply",
    "start_of",
]

log = logging.getLogger(__name__)

Point = tuple[float, float]
#: Where a published message goes: ``path`` (P/N/path), ``path_part`` (P/N/path/part/K, K the
#: part's ``part``), ``status`` (P/planner/status).
Topic = Literal["path", "path_part", "status"]


@dataclass(frozen=True)
class PlannerConfig:
    """The service's timing and limits (the command line's defaults)."""

    poll_s: float = 1.0  # [wall s] the world service is asked, and the status published, this often
    world_timeout_s: float = 0.5  # [wall s] a world request unanswered this long is given up
    service_backlog: int = 64  # plan-service requests with the worker at most; more answered busy
    query_limit: int = 64  # queries waiting for the loop at most (Inbox); more answered busy

    def __post_init__(self) -> None:
        for name in ("poll_s", "world_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value}")
        for name in ("service_backlog", "query_limit"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


# -- inputs ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GoalIn:
    """A payload of ``P/N/goal`` (GoalRequest)."""

    payload: bytes


@dataclass(frozen=True)
class OdomIn:
    """A payload of ``P/N/odom`` (Odometry)."""

    payload: bytes


@dataclass(frozen=True)
class RunEndIn:
    """A payload of ``P/run/end`` (RunEnd)."""

    payload: bytes


@dataclass(frozen=True, eq=False)
class QueryIn:
    """A query on ``P/planner/srv/plan``, ``P/N/path`` or ``P/N/path/part/*``: the key expression
    asked, its payload (``b""`` for none), whatever the shell needs to answer it (``token``, handed
    back untouched) and ``intersects(key)``: whether the asked expression meets ``key`` (Zenoh's
    rule, from the shell). Compared by identity: two queries are never the same one."""

    key: str
    payload: bytes = b""
    token: Any = None
    intersects: Callable[[str], bool] = lambda key: False


@dataclass(frozen=True)
class WorldReply:
    """An answer of the simulator's world service to world request ``request``
    (:meth:`Outbox.ask_world`): its payload, or ``payload`` None and the error reply's text."""

    request: int
    payload: bytes | None
    error: str = ""


@dataclass(frozen=True)
class PlanJob:
    """One plan for the worker: a goal of the robot (``query`` None) or a plan-service request."""

    world: WorldMessage
    start: Point  # [m]
    goal: Point  # [m]
    goal_seq: int
    generation: int  # goal jobs: the loop's generation when submitted (service jobs: 0)
    query: QueryIn | None = None


@dataclass(frozen=True)
class PlanDone:
    """A job back from the worker: its result, or None when it was skipped as stale or failed."""

    job: PlanJob
    result: PlannedPath | NoPath | None
    error: str = ""  # set when planning raised (result None)


class _Wake:
    """Put on the inbox to make a blocked loop look at its stop event (the stop signal)."""

    def __repr__(self) -> str:
        return "WAKE"


WAKE: Final = _Wake()
InboxItem = GoalIn | OdomIn | RunEndIn | QueryIn | WorldReply | PlanDone | _Wake


class InboxLike(Protocol):
    """What the loop reads from: the shell's :class:`Inbox`, or a test's in-memory bus."""

    def get(self, timeout: float) -> InboxItem | None: ...


class Inbox:
    """A queue between the bus callbacks and the worker (any thread) and the loop (its owner).

    At most ``query_limit`` queries wait in it: :meth:`put` refuses one more (False; the shell
    then calls :meth:`PlannerLoop.busy`). Payloads and plans are always queued; :meth:`wake` is
    safe from a signal handler.

    >>> box = Inbox(query_limit=1)
    >>> box.put(QueryIn("p/r/path")), box.put(QueryIn("p/r/path")), box.put(GoalIn(b"{}"))
    (True, False, True)
    >>> box.get(0.0).key, box.get(0.0), box.get(0.0)
    ('p/r/path', GoalIn(payload=b'{}'), None)
    """

    def __init__(self, query_limit: int = PlannerConfig.query_limit) -> None:
        self._queue: queue.SimpleQueue[InboxItem] = queue.SimpleQueue()
        self._query_limit = query_limit
        self._queries = 0
        self._lock = threading.Lock()

    def put(self, item: InboxItem) -> bool:
        if isinstance(item, QueryIn):
            with self._lock:
                if self._queries >= self._query_limit:
                    return False
                self._queries += 1
        self._queue.put(item)
        return True

    def wake(self) -> None:
        self._queue.put(WAKE)

    def get(self, timeout: float) -> InboxItem | None:
        """The next item, waiting up to ``timeout`` seconds; None when none came."""
        try:
            item = self._queue.get(timeout=timeout) if timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            return None
        if isinstance(item, QueryIn):
            with self._lock:
                self._queries -= 1
        return item


# -- outputs --------------------------------------------------------------------------------------
class Outbox(Protocol):
    """Where the loop's outputs go; the shell encodes and sends them, a test records them."""

    def publish(self, topic: Topic, message: Any) -> None:
        """Publish ``message`` (PathMessage, PathPart, PlannerStatus) on ``topic``."""

    def reply(self, query: QueryIn, key: str, message: Any) -> None:
        """Answer ``query`` with ``message`` on ``key`` (a query may get several replies)."""

    def reject(self, query: QueryIn, text: str) -> None:
        """Answer ``query`` with an error reply ``text``."""

    def finish(self, query: QueryIn) -> None:
        """End ``query``: the querier's get() returns now, not at its time-out. Once per query."""

    def ask_world(self, request: int) -> None:
        """Ask the simulator's world service; its answer comes back as :class:`WorldReply`
        ``request`` (nothing at all when nobody answers)."""


class Worker(Protocol):
    """Where plans run, off the loop: :class:`PlanWorker`, or a test's worker on virtual time.
    Each submitted job comes back as exactly one :class:`PlanDone` through the loop's inbox."""

    def load(self, world: WorldMessage) -> None:
        """Prepare ``world`` now, before any plan needs it."""

    def submit(self, job: PlanJob, skip: Callable[[PlanJob], bool]) -> None:
        """Plan ``job`` after the jobs before it; unplanned (result None) if ``skip(job)`` says so
        when its turn comes."""


# -- planning -------------------------------------------------------------------------------------
class PlanRunner:
    """Plans jobs on the :class:`~turnpath_hil.planner.PreparedWorld` of the last world message it
    saw, built once per message (by identity: no hashing of a big world), so every plan on that
    world reuses its caches (danger circles, free arcs, legs). Not thread-safe: one owner."""

    def __init__(self) -> None:
        self._loaded: WorldMessage | None = None
        self._prepared: Any = None  # a PreparedWorld (imported on first use: it loads shapely)

    def _prepared_for(self, world: WorldMessage) -> Any:
        if world is not self._loaded or self._prepared is None:
            from turnpath_hil.planner.turning_points import PreparedWorld

            t0 = time.perf_counter()
            # A PreparedWorld of its own (not prepare()'s cache of 16), so the last world's is freed.
            self._prepared = PreparedWorld(world_of(world), world.safety_radius)
            self._loaded = world
            log.info("prepared world %r in %.1f ms", world.name, (time.perf_counter() - t0) * 1e3)
        return self._prepared

    def load(self, world: WorldMessage) -> None:
        try:
            self._prepared_for(world)
        except (TurnpathError, ValueError) as exc:  # reported again by the first plan on it
            log.error("world %r: %s", world.name, exc)

    def run(self, job: PlanJob, skip: Callable[[PlanJob], bool]) -> PlanDone:
        if skip(job):
            return PlanDone(job, None)
        from turnpath_hil.planner.turning_points import plan_path

        try:
            pw = self._prepared_for(job.world)
            result = plan_path(pw.world, job.start, job.goal, pw.R, prepared=pw)
        except (TurnpathError, ValueError) as exc:
            log.error("plan %s -> %s failed: %s", job.start, job.goal, exc)
            return PlanDone(job, None, str(exc))
        return PlanDone(job, result)


class PlanWorker:
    """One daemon thread that runs a :class:`PlanRunner`, one job at a time, and hands each
    :class:`PlanDone` to ``deliver`` (the loop's :meth:`Inbox.put`). The thread is a daemon: a
    stop signal need not wait for a long plan to end (the planner core has no cancellation)."""

    def __init__(self, deliver: Callable[[PlanDone], object]) -> None:
        self._deliver = deliver
        self._runner = PlanRunner()
        self._jobs: queue.SimpleQueue[tuple[PlanJob, Callable[[PlanJob], bool]] | WorldMessage | None]
        self._jobs = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="planner-worker", daemon=True)
        self._thread.start()

    def load(self, world: WorldMessage) -> None:
        self._jobs.put(world)

    def submit(self, job: PlanJob, skip: Callable[[PlanJob], bool]) -> None:
        self._jobs.put((job, skip))

    def close(self) -> None:
        """Stop after the running job (the jobs still queued are not run)."""
        self._jobs.put(None)

    def _run(self) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                return
            if isinstance(item, WorldMessage):
                self._runner.load(item)
            else:
                self._deliver(self._runner.run(*item))


def start_of(world: WorldMessage, robot: str) -> Point:
    """Where robot ``robot`` starts in ``world``: its own entry in ``robots`` (a world whose list
    names no robot of that name but holds exactly one: that one), else the world's ``start``.

    >>> from turnpath_hil.bus.messages import PoseMsg, RobotStart
    >>> r1 = RobotStart("r1", PoseMsg(1.0, 1.0, 0.0), None)
    >>> r2 = RobotStart("r2", PoseMsg(3.0, 2.0, 0.0), None)
    >>> w = WorldMessage("w", (0.0, 0.0, 4.0, 4.0), (), 0.2, PoseMsg(1.0, 1.0, 0.0), None, (r1, r2))
    >>> start_of(w, "r2"), start_of(w, "r9")
    ((3.0, 2.0), (1.0, 1.0))
    """
    mine = next((r for r in world.robots if r.name == robot), None)
    if mine is None and len(world.robots) == 1:
        (mine,) = world.robots  # a one-robot world served under another namespace
    start = world.start if mine is None else mine.start
    return (start.x, start.y)


# -- the loop -------------------------------------------------------------------------------------
class PlannerLoop:
    """The planner service of robot ``keys.robot`` over an inbox, an outbox and a worker; call
    :meth:`run`, or feed items to :meth:`handle` and timers to :meth:`tick` one by one.

    ``world`` given (a scenario file): planned on it for good, the world service is never asked.
    ``world`` None: the world comes from the simulator's world service (and a run's end forgets
    it). ``clock`` gives monotonic seconds (poll, time-outs); ``first_seq`` the first path's
    ``seq`` minus one (None: the wall time in µs, so path numbers grow across restarts too).
    """

    def __init__(
        self,
        keys: Keys,
        inbox: InboxLike,
        outbox: Outbox,
        worker: Worker,
        *,
        config: PlannerConfig | None = None,
        world: WorldMessage | None = None,
        stop: threading.Event | None = None,
        clock: Callable[[], float] = time.monotonic,
        first_seq: int | None = None,
    ) -> None:
        self.keys = keys
        self.config = config if config is not None else PlannerConfig()
        self.stop = stop if stop is not None else threading.Event()
        self._inbox, self._out, self._worker, self._clock = inbox, outbox, worker, clock
        self.rejects = RejectCounter("planner")
        self.world = world
        self.world_from_sim = world is None
        self._world_raw = b""  # the world service's last answer: an unchanged world is not decoded
        self.goal: GoalRequest | None = None
        self.odom: Odometry | None = None
        self.latest: PathMessage | None = None
        self.latest_parts: tuple[PathPart, ...] = ()
        self.seq = time.time_ns() // 1000 if first_seq is None else first_seq
        self.plans = 0  # jobs planned (skipped and failed ones not)
        self.last_ms = 0.0
        self.superseded = 0  # goal plans dropped because a newer goal came
        self._generation = 0  # of the current goal; a goal job of an older one is stale
        self._goal_in_flight = False  # a job for the current goal is with the worker
        self._jobs_in_flight = 0  # goal and service jobs with the worker, stale ones included
        self._service_queries: list[QueryIn] = []  # plan-service queries with the worker
        self._state = ""  # the last status published
        self._asks: dict[int, float] = {}  # world requests unanswered: request -> deadline
        self._last_ask = 0
        self._goal_ask: int | None = None  # the world request the current goal waits for
        self._next_poll = -math.inf
        if world is not None:
            worker.load(world)

    # -- the loop ---------------------------------------------------------------------------
    def run(self) -> int:
        """Run until stopped (the first pass polls and publishes the status); the exit code (0)."""
        while not self.stop.is_set():
            item = self._inbox.get(max(self.tick() - self._clock(), 0.0))
            if item is not None:
                self.handle(item)
        return 0

    def tick(self) -> float:
        """Run what is due now (the poll, world requests' time-outs); the clock time of the next
        one due."""
        now = self._clock()
        if now >= self._next_poll:
            self._next_poll = now + self.config.poll_s
            if self.world_from_sim:
                self._ask_world()
            self.publish_status()  # once a poll too, so rejection counts show without a plan
        for request, deadline in sorted(self._asks.items()):
            if deadline <= now:
                del self._asks[request]
                log.debug("world service: no answer to request %d", request)
                if request == self._goal_ask:
                    self._goal_ask = None
                    self.replan()  # on the world known now
        return min([self._next_poll, *self._asks.values()])

    def handle(self, item: InboxItem) -> None:
        """Handle one inbox item (WAKE: nothing; the caller looks at its stop event)."""
        handler = _HANDLERS.get(type(item))
        if handler is not None:
            handler(self, item)

    def is_stale(self, job: PlanJob) -> bool:
        """Whether ``job`` need not be planned any more: a goal job of an older generation (the
        worker asks when the job's turn comes, on its own thread: one int read)."""
        return job.query is None and job.generation < self._generation

    def busy(self, query: QueryIn) -> None:
        """Refuse ``query`` at once because the inbox is full: counted ``busy``, answered with an
        error. Called by the shell from a bus callback (the counter is thread-safe)."""
        self.rejects.add(query.key, "busy", "query queue full")
        self._out.reject(query, "busy")
        self._out.finish(query)

    def close(self) -> None:
        """End the plan-service queries still with the worker, unanswered (idempotent)."""
        queries, self._service_queries = self._service_queries, []
        for query in queries:
            self._out.finish(query)

    # -- inputs -----------------------------------------------------------------------------
    def _decode(self, cls: type[Any], payload: bytes, key: str) -> Any:
        try:
            return decode(cls, payload)
        except MessageError as exc:
            self.rejects.add(key, exc.reason, exc.detail)
            return None

    def _on_goal(self, item: GoalIn) -> None:
        goal: GoalRequest | None = self._decode(GoalRequest, item.payload, self.keys.goal)
        if goal is None:
            return
        in_work = self.latest is not None or self._goal_in_flight or self._goal_ask is not None
        if goal == self.goal and in_work:
            return  # a repeat of the goal already answered or in work (a launcher's resend)
        self.goal = goal
        self._generation += 1  # an older goal's plan still with the worker is stale from now on
        self._goal_in_flight = False
        if self.world_from_sim:
            # Planned on the world the simulator serves now (it may have loaded another scenario
            # since the last poll): one world request per new goal, planned when it is answered.
            self._goal_ask = self._ask_world()
        else:
            self.replan()

    def _on_odom(self, item: OdomIn) -> None:
        odom = self._decode(Odometry, item.payload, self.keys.odom)
        if odom is not None:
            self.odom = odom

    def _on_run_end(self, item: RunEndIn) -> None:
        if self._decode(RunEnd, item.payload, self.keys.run_end) is not None:
            self.end_run()

    def _on_world(self, item: WorldReply) -> None:
        if item.request not in self._asks:
            return  # given up already, or older than an answered one
        for request in [r for r in self._asks if r <= item.request]:
            del self._asks[request]  # an older request's answer would be older still
        goal_waits = self._goal_ask is not None and self._goal_ask <= item.request
        changed = False
        if item.payload is None:
            log.warning("world service: %s", item.error)
        else:
            changed = self._take_world(item.payload)
        if goal_waits:
            self._goal_ask = None
            self.replan()
        elif changed and self._goal_ask is None:
            self.replan()
        if changed:
            self._publish_status_if_changed()

    def _on_query(self, query: QueryIn) -> None:
        kept = False
        try:
            kept = self._answer(query)
        finally:
            if not kept:
                self._out.finish(query)

    def _on_done(self, done: PlanDone) -> None:
        self._finish(done)

    # -- the work ---------------------------------------------------------------------------
    def _ask_world(self) -> int:
        self._last_ask += 1
        self._asks[self._last_ask] = self._clock() + self.config.world_timeout_s
        self._out.ask_world(self._last_ask)
        return self._last_ask

    def _take_world(self, raw: bytes) -> bool:
        """Take the world service's answer; True when the world changed (or first arrived)."""
        if raw == self._world_raw and self.world is not None:
            return False  # the same bytes as last time: no decode (a big world costs seconds)
        world: WorldMessage | None = self._decode(WorldMessage, raw, self.keys.sim_service("world"))
        if world is None:
            return False
        self._world_raw = raw
        if world == self.world:
            return False
        self.world = world
        self._worker.load(world)
        log.info("world %r: %d obstacles, R = %.3f m", world.name, len(world.obstacles), world.safety_radius)
        return True

    def robot_xy(self) -> Point:
        """Where the next goal plan starts: the robot's latest odometry, else its start in the world."""
        if self.odom is not None:
            return (self.odom.x, self.odom.y)
        assert self.world is not None
        return start_of(self.world, self.keys.robot)

    def _submit(self, job: PlanJob) -> None:
        self._jobs_in_flight += 1
        self._worker.submit(job, self.is_stale)
        self._publish_status_if_changed()

    def replan(self) -> None:
        """Plan the current goal from the robot's pose (on the worker); supersedes any older plan."""
        if self.goal is None or self.world is None:
            return
        self._generation += 1
        self._goal_in_flight = True
        goal = (self.goal.x, self.goal.y)
        self._submit(PlanJob(self.world, self.robot_xy(), goal, self.goal.seq, self._generation))

    def end_run(self) -> None:
        """A run ended (RunEnd): forget its goal, its path, the robot's pose and, when the world
        comes from the simulator, the world, so the next run's goal is planned from scratch on what
        the simulator serves then (a sweep's warm worker ``load``s the next scenario in between).
        A plan still running for the old goal is dropped."""
        self.goal = None
        self.latest = None
        self.latest_parts = ()
        self.odom = None
        self._goal_in_flight = False
        self._goal_ask = None
        self._generation += 1
        if self.world_from_sim:
            self.world = None
        log.info("run ended: goal, path and pose forgotten")

    def _finish(self, done: PlanDone) -> None:
        """Publish or answer what the worker planned (or drop it, when a newer goal superseded it)."""
        job = done.job
        self._jobs_in_flight -= 1
        if done.result is not None:
            self.plans += 1
            self.last_ms = done.result.planning_ms
        R = job.world.safety_radius
        if job.query is not None:
            if job.query in self._service_queries:
                self._service_queries.remove(job.query)
                try:
                    if done.result is None:
                        self._out.reject(job.query, f"planning failed: {done.error}")
                    else:
                        msg = path_message(
                            done.result, seq=0, goal_seq=0, start=job.start, goal=job.goal, safety_radius=R
                        )
                        self._out.reply(job.query, self.keys.plan_service, msg)
                finally:
                    self._out.finish(job.query)
        elif job.generation != self._generation:
            self.superseded += 1
            log.info("dropped the plan for goal seq %d: a newer goal superseded it", job.goal_seq)
        else:
            self._goal_in_flight = False
            if done.result is not None:
                self.seq += 1
                msg = path_message(
                    done.result,
                    seq=self.seq,
                    goal_seq=job.goal_seq,
                    start=job.start,
                    goal=job.goal,
                    safety_radius=R,
                )
                self.latest = msg
                self.latest_parts = path_parts(msg)
                for part in self.latest_parts:  # the parts, in order, before the whole path
                    self._out.publish("path_part", part)
                self._out.publish("path", msg)
                log.info(
                    "published path seq %d: %s %s %.3f m in %.2f ms",
                    msg.seq,
                    msg.status,
                    msg.reason,
                    msg.length,
                    msg.planning_ms,
                )
        self.publish_status()

    def status_state(self) -> Literal["waiting_world", "ready", "planning"]:
        if self.world is None:
            return "waiting_world"
        return "planning" if self._jobs_in_flight > 0 else "ready"

    def status(self) -> PlannerStatus:
        """What ``P/planner/status`` carries now: state, world, plans, last planning time, counters."""
        name = self.world.name if self.world is not None else ""
        counters = self.rejects.status_counters()
        return PlannerStatus(self.status_state(), name, self.plans, self.last_ms, counters)

    def publish_status(self) -> None:
        status = self.status()
        self._state = status.state
        self._out.publish("status", status)

    def _publish_status_if_changed(self) -> None:
        if self.status_state() != self._state:
            self.publish_status()

    def _answer(self, query: QueryIn) -> bool:
        """Answer a query now, or hand it to the worker (True: the query is kept, not to be ended)."""
        if query.key == self.keys.path:
            if self.latest is not None:
                self._out.reply(query, self.keys.path, self.latest)
            return False
        if query.intersects(self.keys.path_parts):
            for part in self.latest_parts:  # one reply per part, each on its own key
                part_key = self.keys.path_part(part.part)
                if query.intersects(part_key):
                    self._out.reply(query, part_key, part)
            return False
        if self.world is None:
            self._out.reject(query, "no world yet")
            return False
        try:
            request = decode(PlanRequest, query.payload)
        except MessageError as exc:
            self.rejects.add(query.key, exc.reason, exc.detail)
            self._out.reject(query, f"rejected: {exc}")
            return False
        if len(self._service_queries) >= self.config.service_backlog:
            self.rejects.add(query.key, "busy", "plan requests backlog full")
            self._out.reject(query, "busy")
            return False
        self._service_queries.append(query)
        self._submit(PlanJob(self.world, request.start, request.goal, 0, 0, query))
        return True


#: What the loop does with each kind of inbox item (WAKE: nothing).
_HANDLERS: Mapping[type, Callable[[PlannerLoop, Any], None]] = MappingProxyType(
    {
        GoalIn: PlannerLoop._on_goal,
        OdomIn: PlannerLoop._on_odom,
        RunEndIn: PlannerLoop._on_run_end,
        QueryIn: PlannerLoop._on_query,
        WorldReply: PlannerLoop._on_world,
        PlanDone: PlannerLoop._on_done,
    }
)
