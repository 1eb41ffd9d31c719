"""The planner service process (``turnpath-hil planner [SCENARIO]``).

Gets the world from the simulator's world service (or a scenario file), listens for goals and
the robot's odometry, publishes turning-point paths on the robot's path key (whole) and on its
path part keys (in parts of at most 1800 bytes, for small clients: :mod:`turnpath_hil.bus.paging`),
answers plan queries, and answers queries on the path key and the part keys with the latest path
(so a controller that starts late gets it without waiting for a replan). Polls the world service
and replans when the world changed.

Plans run on one worker thread (:class:`PlanWorker`), so the owning loop keeps answering path
queries and publishing :class:`PlannerStatus` (state ``planning``) while a long plan runs. The
worker builds one :class:`World` and one :class:`PreparedWorld` per world message, when the world
arrives, and keeps them: every plan on that world reuses their caches (danger circles, free arcs,
legs). A newer goal supersedes an older one: the older plan's result is dropped, never published,
and a goal still waiting behind a newer one is not planned at all.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from turnpath_hil.bus import (
    RejectCounter,
    add_bus_arguments,
    bus_config_from_args,
    decode,
    encode,
    keys_from_args,
    open_session,
)
from turnpath_hil.bus.convert import check_world_message, path_message, world_message, world_of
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
from turnpath_hil.errors import Interrupted, MessageError, NodeError, TurnpathError
from turnpath_hil.nodes.common import (
    LatestSlot,
    ServiceError,
    call_service,
    declare_publisher,
    install_stop_signals,
)
from turnpath_hil.planner import NoPath, PlannedPath, PreparedWorld, plan_path

__all__ = ["PlanWorker", "PlannerNode", "add_parser", "run_planner"]

log = logging.getLogger(__name__)

WORLD_POLL_S = 1.0
#: Plan-service requests waiting for the worker at most; more are answered ``busy``.
SERVICE_BACKLOG = 64

Point = tuple[float, float]


@dataclass(frozen=True)
class PlanJob:
    """One plan for the worker: a goal of the node (``query`` None) or a plan-service request."""

    world: WorldMessage
    start: Point  # [m]
    goal: Point  # [m]
    goal_seq: int
    generation: int  # goal jobs: the node's goal generation when submitted (service jobs: 0)
    query: zenoh.Query | None = None


@dataclass(frozen=True)
class PlanDone:
    """A job back from the worker: its result, or None when it was skipped as superseded."""

    job: PlanJob
    result: PlannedPath | NoPath | None
    error: str = ""  # set when planning raised (result None)


class PlanWorker:
    """One daemon thread that plans, one job at a time, off the node's loop.

    The node's loop puts jobs in and takes :class:`PlanDone` out (:meth:`take_done`); the worker
    never touches Zenoh. It owns the planning state: the :class:`World` and :class:`PreparedWorld`
    of the last world message it saw, built by :meth:`load` as soon as the world arrives (by
    identity of the message: one build per world, so ``prepare``'s per-world caches are kept).
    Goal jobs older than :attr:`latest_generation` are skipped unplanned: a newer goal is waiting.
    The thread is a daemon: a stop signal need not wait for a long plan to end.
    """

    def __init__(self, on_done: Callable[[], None] = lambda: None) -> None:
        self._on_done = on_done  # told after each PlanDone is queued (the node's loop wakes on it)
        self._jobs: queue.Queue[PlanJob | WorldMessage | None] = queue.Queue()
        self._done: queue.Queue[PlanDone] = queue.Queue()
        self._loaded: WorldMessage | None = None
        self._prepared: PreparedWorld | None = None
        #: Written by the node's loop before it submits a goal job; read by the worker.
        self.latest_generation = 0
        self._thread = threading.Thread(target=self._run, name="planner-worker", daemon=True)
        self._thread.start()

    def load(self, world: WorldMessage) -> None:
        """Build the world's :class:`PreparedWorld` now, before any plan needs it."""
        self._jobs.put(world)

    def submit(self, job: PlanJob) -> None:
        self._jobs.put(job)

    def take_done(self, timeout: float = 0.0) -> PlanDone | None:
        try:
            return self._done.get(timeout=timeout) if timeout > 0 else self._done.get_nowait()
        except queue.Empty:
            return None

    def close(self) -> list[PlanJob]:
        """Stop after the running job; returns the jobs that will not run (their queries to drop)."""
        left: list[PlanJob] = []
        while True:
            try:
                item = self._jobs.get_nowait()
            except queue.Empty:
                break
            if isinstance(item, PlanJob):
                left.append(item)
        self._jobs.put(None)
        return left

    def _prepared_for(self, world: WorldMessage) -> PreparedWorld:
        if world is not self._loaded or self._prepared is None:
            t0 = time.perf_counter()
            # A PreparedWorld of its own (not prepare()'s cache of 16), so the last world's is freed.
            self._prepared = PreparedWorld(world_of(world), world.safety_radius)
            self._loaded = world
            log.info("prepared world %r in %.1f ms", world.name, (time.perf_counter() - t0) * 1e3)
        return self._prepared

    def _run(self) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                return
            if isinstance(item, WorldMessage):
                try:
                    self._prepared_for(item)
                except (TurnpathError, ValueError) as exc:  # reported again by the first plan on it
                    log.error("world %r: %s", item.name, exc)
                continue
            self._done.put(self._plan(item))
            self._on_done()

    def _plan(self, item: PlanJob) -> PlanDone:
        if item.query is None and item.generation < self.latest_generation:
            return PlanDone(item, None)
        try:
            pw = self._prepared_for(item.world)
            result = plan_path(pw.world, item.start, item.goal, pw.R, prepared=pw)
        except (TurnpathError, ValueError) as exc:
            log.error("plan %s -> %s failed: %s", item.start, item.goal, exc)
            return PlanDone(item, None, str(exc))
        return PlanDone(item, result)


class PlannerNode:
    """Owns the planner's subscriptions, queryables, the current world and its :class:`PlanWorker`;
    :meth:`spin` runs the loop (all Zenoh traffic stays on the loop's thread)."""

    def __init__(self, session: zenoh.Session, keys: Keys, world: WorldMessage | None) -> None:
        self.session = session
        self.keys = keys
        self.rejects = RejectCounter("planner")
        self.world = world
        self._world_raw = b""  # the world service's last reply, to skip decoding an unchanged world
        self._goal: LatestSlot[GoalRequest] = LatestSlot()
        self._odom: LatestSlot[Odometry] = LatestSlot()
        # Queries to answer, and None: a nudge that something else came (a goal, a RunEnd, a plan).
        self._queries: queue.Queue[zenoh.Query | None] = queue.Queue(maxsize=64)
        self._nudged = threading.Event()  # a nudge is in the queue
        decode_goal = self.rejects.decoder(GoalRequest, keys.goal)
        decode_odom = self.rejects.decoder(Odometry, keys.odom)
        decode_end = self.rejects.decoder(RunEnd, keys.run_end)
        #: Set by a RunEnd on P/run/end: the run is over, the next goal belongs to another one.
        self._run_ended = threading.Event()

        def on_goal(sample: zenoh.Sample) -> None:
            goal = decode_goal(sample.payload.to_bytes())
            if goal is not None:
                self._goal.put(goal)
                self._nudge()

        def on_run_end(sample: zenoh.Sample) -> None:
            if decode_end(sample.payload.to_bytes()) is not None:
                self._run_ended.set()
                self._nudge()

        self._subs = [
            session.declare_subscriber(keys.goal, on_goal),
            session.declare_subscriber(
                keys.odom, lambda s: self._odom.offer(decode_odom(s.payload.to_bytes()))
            ),
            session.declare_subscriber(keys.run_end, on_run_end),
        ]
        self._queryables: list[Any] = [
            session.declare_queryable(keys.plan_service, self._enqueue),
            session.declare_queryable(keys.path, self._enqueue),
            session.declare_queryable(keys.path_parts, self._enqueue),
        ]
        self._publish_path = declare_publisher(session, keys.path)
        # One publisher per part index, declared on first use (a path of k parts uses 0 .. k-1).
        self._publish_part: list[Callable[[bytes], None]] = []
        self._publish_status = declare_publisher(session, keys.planner_status, droppable=True)
        self._token = session.liveliness().declare_token(keys.alive_planner)
        self.latest: PathMessage | None = None
        self.latest_parts: tuple[PathPart, ...] = ()
        self.goal: GoalRequest | None = None
        # Path numbers grow across planner restarts too (they start at the start time in µs), so a
        # controller that follows the highest seq takes a restarted planner's paths.
        self.seq = time.time_ns() // 1000
        self.plans = 0
        self.last_ms = 0.0
        self.superseded = 0
        self._generation = 0  # of the current goal; a goal job of an older one is stale
        self._goal_in_flight = False  # a job for the current goal is with the worker
        self._jobs_in_flight = 0  # goal and service jobs with the worker, stale ones included
        self._service_in_flight = 0
        self._state = ""
        self.worker = PlanWorker(on_done=self._nudge)
        if world is not None:
            self.worker.load(world)

    def _nudge(self) -> None:
        """Wake the loop now (it also looks every 20 ms). One nudge at a time waits in the queue,
        so nudges never crowd out queries; a full queue wakes the loop anyway."""
        if self._nudged.is_set():
            return
        self._nudged.set()
        with contextlib.suppress(queue.Full):
            self._queries.put_nowait(None)

    def _enqueue(self, query: zenoh.Query) -> None:
        try:
            self._queries.put_nowait(query)
        except queue.Full:
            self.rejects.add(str(query.key_expr), "busy", "query queue full")
            query.reply_err(b"busy")

    # ---- work, all on the owning thread ----------------------------------------------------

    def _submit(self, job: PlanJob) -> None:
        self._jobs_in_flight += 1
        self.worker.submit(job)
        self._publish_status_if_changed()

    def _robot_xy(self) -> Point:
        """The robot's latest odometry position, else its start in the world (its own entry in
        ``robots``, the only one there, or the world's ``start``)."""
        odom = self._odom.peek()
        if odom is not None:
            return (odom.x, odom.y)
        assert self.world is not None
        robots = self.world.robots
        mine = next((r for r in robots if r.name == self.keys.robot), robots[0] if len(robots) == 1 else None)
        start = mine.start if mine is not None else self.world.start
        return (start.x, start.y)

    def replan(self) -> None:
        """Plan the current goal from the robot's pose (on the worker); supersedes any older plan."""
        if self.goal is None or self.world is None:
            return
        self._generation += 1
        self.worker.latest_generation = self._generation
        self._goal_in_flight = True
        goal = (self.goal.x, self.goal.y)
        self._submit(PlanJob(self.world, self._robot_xy(), goal, self.goal.seq, self._generation))

    def _finish(self, done: PlanDone) -> None:
        """Publish or answer what the worker planned (or drop it, when a newer goal superseded it)."""
        job = done.job
        self._jobs_in_flight -= 1
        if done.result is not None:
            self.plans += 1
            self.last_ms = done.result.planning_ms
        R = job.world.safety_radius
        if job.query is not None:
            self._service_in_flight -= 1
            try:
                if done.result is None:
                    job.query.reply_err(f"planning failed: {done.error}".encode())
                else:
                    msg = path_message(
                        done.result, seq=0, goal_seq=0, start=job.start, goal=job.goal, safety_radius=R
                    )
                    job.query.reply(self.keys.plan_service, encode(msg))
            finally:
                job.query.drop()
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
                self._publish_parts()
                self._publish_path(encode(msg))
                log.info(
                    "published path seq %d: %s %s %.3f m in %.2f ms",
                    msg.seq,
                    msg.status,
                    msg.reason,
                    msg.length,
                    msg.planning_ms,
                )
        self.publish_status()

    def _publish_parts(self) -> None:
        """The latest path's parts, in order, each on its own key (before the whole path)."""
        for part in self.latest_parts:
            while len(self._publish_part) <= part.part:
                self._publish_part.append(
                    declare_publisher(self.session, self.keys.path_part(len(self._publish_part)))
                )
            self._publish_part[part.part](encode(part))

    def _status_state(self) -> Literal["waiting_world", "ready", "planning"]:
        if self.world is None:
            return "waiting_world"
        return "planning" if self._jobs_in_flight > 0 else "ready"

    def publish_status(self) -> None:
        state = self._status_state()
        self._state = state
        name = self.world.name if self.world is not None else ""
        self._publish_status(
            encode(PlannerStatus(state, name, self.plans, self.last_ms, self.rejects.status_counters()))
        )

    def _publish_status_if_changed(self) -> None:
        if self._status_state() != self._state:
            self.publish_status()

    def _answer(self, query: zenoh.Query) -> bool:
        """Answer a query now, or hand it to the worker (True: the query is kept, not to be dropped)."""
        key = str(query.key_expr)
        if key == self.keys.path:
            if self.latest is not None:
                query.reply(self.keys.path, encode(self.latest))
            return False
        asked = zenoh.KeyExpr(key)
        if asked.intersects(zenoh.KeyExpr(self.keys.path_parts)):
            for part in self.latest_parts:  # one reply per part, each on its own key
                part_key = self.keys.path_part(part.part)
                if asked.intersects(zenoh.KeyExpr(part_key)):
                    query.reply(part_key, encode(part))
            return False
        if self.world is None:
            query.reply_err(b"no world yet")
            return False
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            request = decode(PlanRequest, payload)
        except MessageError as exc:
            self.rejects.add(key, exc.reason, exc.detail)
            query.reply_err(f"rejected: {exc}".encode())
            return False
        if self._service_in_flight >= SERVICE_BACKLOG:
            self.rejects.add(key, "busy", "plan requests backlog full")
            query.reply_err(b"busy")
            return False
        self._service_in_flight += 1
        self._submit(PlanJob(self.world, request.start, request.goal, 0, 0, query))
        return True

    def refresh_world(self, from_sim: bool) -> bool:
        """Re-read the world from the simulator; True when it changed (or first arrived)."""
        if not from_sim:
            return False
        try:
            raw = call_service(self.session, self.keys.sim_service("world"), timeout_s=0.5)
        except ServiceError as exc:
            log.warning("world service: %s", exc)
            return False
        if raw is None:
            return False
        if raw == self._world_raw and self.world is not None:
            return False  # the same bytes as last time: no decode (a big world costs seconds)
        try:
            world = decode(WorldMessage, raw)
        except MessageError as exc:
            self.rejects.add(self.keys.sim_service("world"), exc.reason, exc.detail)
            return False
        self._world_raw = raw
        if world == self.world:
            return False
        self.world = world
        self.worker.load(world)
        log.info("world %r: %d obstacles, R = %.3f m", world.name, len(world.obstacles), world.safety_radius)
        return True

    def end_run(self, world_from_sim: bool) -> None:
        """A run ended (RunEnd): forget its goal, its path, the robot's pose and, when the world
        comes from the simulator, the world, so the next run's goal is planned from scratch on what
        the simulator serves then (a sweep's warm worker ``load``s the next scenario in between).
        A plan still running for the old goal is dropped."""
        self.goal = None
        self.latest = None
        self.latest_parts = ()
        self._goal_in_flight = False
        self._generation += 1
        self.worker.latest_generation = self._generation
        self._odom = LatestSlot()  # the callback looks the slot up on each sample: the old pose is gone
        if world_from_sim:
            self.world = None
        log.info("run ended: goal, path and pose forgotten")

    def spin(self, stop: threading.Event, *, world_from_sim: bool) -> None:
        next_poll = 0.0
        self.publish_status()
        while not stop.is_set():
            if self._run_ended.is_set():
                self._run_ended.clear()
                self.end_run(world_from_sim)
            now = time.monotonic()
            if now >= next_poll:
                next_poll = now + WORLD_POLL_S
                if self.refresh_world(world_from_sim):
                    self.replan()
                self.publish_status()  # once a second too, so rejection counts show without a plan
            goal = self._goal.take(0.0)
            # After the take: a goal that came after the RunEnd is planned after the reset. (The
            # launcher publishes RunEnd before it sends the next run's goal, on the same session.)
            if self._run_ended.is_set():
                self._run_ended.clear()
                self.end_run(world_from_sim)
            if goal is not None and goal == self.goal and (self.latest is not None or self._goal_in_flight):
                goal = None  # a repeat of the goal already answered or in work (a launcher's resend)
            if goal is not None:
                self.goal = goal
                # A new goal is planned on the world the simulator serves now (it may have loaded
                # another scenario since the last poll): one world query per new goal.
                self.refresh_world(world_from_sim)
                self.replan()
            done = self.worker.take_done()
            while done is not None:
                self._finish(done)
                done = self.worker.take_done()
            try:
                query = self._queries.get(timeout=0.02)
            except queue.Empty:
                continue
            if query is None:  # a nudge: the loop's next pass looks at what it is about
                self._nudged.clear()
                continue
            kept = False
            try:
                kept = self._answer(query)
            finally:
                if not kept:
                    query.drop()  # finalise now: the querier's get() ends without waiting for its timeout

    def close(self) -> None:
        for job in self.worker.close():
            if job.query is not None:
                job.query.drop()
        self._token.undeclare()
        for entity in (*self._subs, *self._queryables):
            entity.undeclare()


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "planner", help="the turning-point planner service process", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "scenario",
        nargs="?",
        type=Path,
        default=None,
        help="read the world from this file (or bundled scenario name) instead of the simulator's"
        " world service",
    )
    add_bus_arguments(p, listen_by_default=False)
    p.set_defaults(handler=run_planner)
    return p


def run_planner(args: argparse.Namespace) -> int:
    world = None
    if args.scenario is not None:
        from turnpath_hil.scenario import load_scenario  # only with a file: yaml, URDFs

        try:
            sc = load_scenario(args.scenario)
            check_world_message(sc)
        except TurnpathError as exc:
            print(f"turnpath-hil planner: {exc}", file=sys.stderr)
            return 2
        world = world_message(sc)
    stop = install_stop_signals()
    try:
        with open_session(bus_config_from_args(args, listen_by_default=False), stop=stop) as session:
            node = PlannerNode(session, keys_from_args(args), world)
            try:
                node.spin(stop, world_from_sim=world is None)
            finally:
                node.close()
    except Interrupted:
        return 0
    except NodeError as exc:
        print(f"turnpath-hil planner: {exc}", file=sys.stderr)
        return 1
    return 0
