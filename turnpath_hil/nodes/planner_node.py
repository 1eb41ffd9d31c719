"""The planner service process (``turnpath-hil planner [SCENARIO]``).

Gets the world from the simulator's world service (or a scenario file), listens for goals and
the robot's odometry, publishes turning-point paths on the robot's path key, answers plan queries,
and answers queries on the path key itself with the latest path (so a controller that starts late
gets it without waiting for a replan). Polls the world service and replans when the world changed.
"""

from __future__ import annotations

import argparse
import logging
import queue
import sys
import threading
import time
from pathlib import Path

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
from turnpath_hil.bus.convert import path_message, world_message, world_of
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import (
    GoalRequest,
    Odometry,
    PathMessage,
    PlannerStatus,
    PlanRequest,
    WorldMessage,
)
from turnpath_hil.errors import Interrupted, MessageError, NodeError, TurnpathError
from turnpath_hil.nodes.common import (
    LatestSlot,
    ServiceError,
    call_service,
    declare_publisher,
    install_stop_signals,
)
from turnpath_hil.planner import plan, prepare
from turnpath_hil.scenario import load_scenario

__all__ = ["PlannerNode", "add_parser", "run_planner"]

log = logging.getLogger(__name__)

WORLD_POLL_S = 1.0


class PlannerNode:
    """Owns the planner's subscriptions, queryables and the current world; :meth:`spin` runs it."""

    def __init__(self, session: zenoh.Session, keys: Keys, world: WorldMessage | None) -> None:
        self.session = session
        self.keys = keys
        self.rejects = RejectCounter("planner")
        self.world = world
        self._goal: LatestSlot[GoalRequest] = LatestSlot()
        self._odom: LatestSlot[Odometry] = LatestSlot()
        self._queries: queue.Queue[zenoh.Query] = queue.Queue(maxsize=64)
        decode_goal = self.rejects.decoder(GoalRequest, keys.goal)
        decode_odom = self.rejects.decoder(Odometry, keys.odom)
        self._subs = [
            session.declare_subscriber(
                keys.goal, lambda s: self._goal.offer(decode_goal(s.payload.to_bytes()))
            ),
            session.declare_subscriber(
                keys.odom, lambda s: self._odom.offer(decode_odom(s.payload.to_bytes()))
            ),
        ]
        self._queryables = [
            session.declare_queryable(keys.plan_service, self._enqueue),
            session.declare_queryable(keys.path, self._enqueue),
        ]
        self._publish_path = declare_publisher(session, keys.path)
        self._publish_status = declare_publisher(session, keys.planner_status, droppable=True)
        self._token = session.liveliness().declare_token(keys.alive_planner)
        self.latest: PathMessage | None = None
        self.goal: GoalRequest | None = None
        # Path numbers grow across planner restarts too (they start at the start time in µs), so a
        # controller that follows the highest seq takes a restarted planner's paths.
        self.seq = time.time_ns() // 1000
        self.plans = 0
        self.last_ms = 0.0

    def _enqueue(self, query: zenoh.Query) -> None:
        try:
            self._queries.put_nowait(query)
        except queue.Full:
            self.rejects.add(str(query.key_expr), "busy", "query queue full")
            query.reply_err(b"busy")

    # ---- work, all on the owning thread ----------------------------------------------------

    def _plan(
        self, start: tuple[float, float], goal: tuple[float, float], goal_seq: int, *, publish: bool = True
    ) -> PathMessage:
        """Plan; published plans take the next ``seq``, service answers carry seq 0."""
        assert self.world is not None
        world = world_of(self.world)
        R = self.world.safety_radius
        result = plan(world, start, goal, R, prepared=prepare(world, R))
        self.plans += 1
        self.last_ms = result.planning_ms
        if publish:
            self.seq += 1
        return path_message(
            result, seq=self.seq if publish else 0, goal_seq=goal_seq, start=start, goal=goal, safety_radius=R
        )

    def _robot_xy(self) -> tuple[float, float]:
        odom = self._odom.peek()
        if odom is not None:
            return (odom.x, odom.y)
        assert self.world is not None
        return (self.world.start.x, self.world.start.y)

    def replan(self) -> None:
        if self.goal is None or self.world is None:
            return
        msg = self._plan(self._robot_xy(), (self.goal.x, self.goal.y), self.goal.seq)
        self.latest = msg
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

    def publish_status(self) -> None:
        state = "ready" if self.world is not None else "waiting_world"
        name = self.world.name if self.world is not None else ""
        self._publish_status(
            encode(PlannerStatus(state, name, self.plans, self.last_ms, self.rejects.status_counters()))
        )

    def _answer(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        if key == self.keys.path:
            if self.latest is not None:
                query.reply(self.keys.path, encode(self.latest))
            return
        if self.world is None:
            query.reply_err(b"no world yet")
            return
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            request = decode(PlanRequest, payload)
        except MessageError as exc:
            self.rejects.add(key, exc.reason, exc.detail)
            query.reply_err(f"rejected: {exc}".encode())
            return
        query.reply(self.keys.plan_service, encode(self._plan(request.start, request.goal, 0, publish=False)))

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
        try:
            world = decode(WorldMessage, raw)
        except MessageError as exc:
            self.rejects.add(self.keys.sim_service("world"), exc.reason, exc.detail)
            return False
        if world == self.world:
            return False
        self.world = world
        log.info("world %r: %d obstacles, R = %.3f m", world.name, len(world.obstacles), world.safety_radius)
        return True

    def spin(self, stop: threading.Event, *, world_from_sim: bool) -> None:
        next_poll = 0.0
        self.publish_status()
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_poll:
                next_poll = now + WORLD_POLL_S
                if self.refresh_world(world_from_sim):
                    self.replan()
                self.publish_status()  # once a second too, so rejection counts show without a plan
            goal = self._goal.take(0.0)
            if goal is not None and goal == self.goal and self.latest is not None:
                goal = None  # a repeat of the goal already answered (a launcher's resend): no replan
            if goal is not None:
                self.goal = goal
                if self.world is None:
                    self.refresh_world(world_from_sim)
                self.replan()
            try:
                query = self._queries.get(timeout=0.02)
            except queue.Empty:
                continue
            try:
                self._answer(query)
            finally:
                query.drop()  # finalise now: the querier's get() ends without waiting for its timeout

    def close(self) -> None:
        self._token.undeclare()
        for entity in (*self._subs, *self._queryables):
            entity.undeclare()


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "planner", help="the turning-point planner service process", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "scenario",
        nargs="?",
        type=Path,
        default=None,
        help="read the world from this file instead of the simulator's world service",
    )
    add_bus_arguments(p, listen_by_default=False)
    p.set_defaults(handler=run_planner)
    return p


def run_planner(args: argparse.Namespace) -> int:
    world = None
    if args.scenario is not None:
        try:
            sc = load_scenario(args.scenario)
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
