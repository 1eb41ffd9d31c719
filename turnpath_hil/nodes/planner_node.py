"""The planner service process: :class:`~turnpath_hil.planner.service.PlannerLoop` on the Zenoh bus.

Thin shell: it declares the robot's subscriptions (goal, odometry, run end), the queryables (plan
service, path, path parts), the publishers and the liveliness token, and moves bytes. Zenoh
callbacks only put raw payloads and queries on the loop's bounded
:class:`~turnpath_hil.planner.service.Inbox`; the loop (goal generations, superseding, statuses,
the world poll, decoding and rejection counting) runs in the main thread and hands its typed
outputs back here, where they are encoded and published or sent as replies. Plans run on the
loop's :class:`~turnpath_hil.planner.service.PlanWorker` thread. The command line is
:mod:`turnpath_hil.commands.planner`; docs/planner.md ("The planner service") has the rules.
"""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from turnpath_hil.bus import BusConfig, Keys, encode, open_session
from turnpath_hil.bus.messages import WorldMessage
from turnpath_hil.errors import Interrupted, NodeError, ServiceError
from turnpath_hil.nodes.common import declare_publisher, install_stop_signals
from turnpath_hil.planner.service import (
    GoalIn,
    Inbox,
    OdomIn,
    PlannerConfig,
    PlannerLoop,
    PlanWorker,
    QueryIn,
    RunEndIn,
    Topic,
    WorldReply,
)

__all__ = ["PlannerNode", "main"]

log = logging.getLogger(__name__)


class PlannerNode:
    """A :class:`PlannerLoop` on one Zenoh session, and the loop's outbox. Use as a context
    manager; call :meth:`run`. ``inbox`` and ``stop`` are made first, for the signal handler."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, config: PlannerConfig, world: WorldMessage | None,
        *, inbox: Inbox, stop: threading.Event,
    ) -> None:  # fmt: skip
        self.session, self.inbox = session, inbox
        self.worker = PlanWorker(self.inbox.put)
        self.loop = PlannerLoop(keys, self.inbox, self, self.worker, config=config, world=world, stop=stop)
        self._declared: list[Any] = []
        self._parts: list[Callable[[bytes], None]] = []  # part K's publisher, declared on first use
        try:
            s, k = session, keys
            for key, kind in ((k.goal, GoalIn), (k.odom, OdomIn), (k.run_end, RunEndIn)):
                self._declared.append(s.declare_subscriber(key, self._on_sample(kind)))
            for key in (k.plan_service, k.path, k.path_parts):
                self._declared.append(s.declare_queryable(key, self._on_query))
            self._sinks = {
                "path": declare_publisher(s, k.path),
                "status": declare_publisher(s, k.planner_status, droppable=True),
            }
            self._declared.append(s.liveliness().declare_token(k.alive_planner))
        except BaseException:
            self.close()
            raise

    def _on_sample(self, kind: Callable[[bytes], Any]) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            self.inbox.put(kind(sample.payload.to_bytes()))

        return on_sample

    def _on_query(self, query: zenoh.Query) -> None:
        asked = zenoh.KeyExpr(str(query.key_expr))
        raw = query.payload.to_bytes() if query.payload is not None else b""
        item = QueryIn(str(asked), raw, query, lambda key: asked.intersects(zenoh.KeyExpr(key)))
        if not self.inbox.put(item):
            self.loop.busy(item)

    def run(self) -> int:
        return self.loop.run()

    def close(self) -> None:
        """End the queries still with the worker, stop it, undeclare everything (idempotent)."""
        self.loop.close()
        self.worker.close()
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except zenoh.ZError as exc:  # already gone with a closing session
                log.debug("undeclare: %s", exc)
        self._declared.clear()

    def __enter__(self) -> PlannerNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop's outbox ---------------------------------------------------------------------
    def publish(self, topic: Topic, message: Any) -> None:
        if topic != "path_part":
            self._sinks[topic](encode(message))
            return
        while len(self._parts) <= message.part:
            self._parts.append(declare_publisher(self.session, self.loop.keys.path_part(len(self._parts))))
        self._parts[message.part](encode(message))

    def reply(self, query: QueryIn, key: str, message: Any) -> None:
        self._answer(query, lambda: query.token.reply(key, encode(message)))

    def reject(self, query: QueryIn, text: str) -> None:
        self._answer(query, lambda: query.token.reply_err(text.encode()))

    @staticmethod
    def _answer(query: QueryIn, send: Callable[[], None]) -> None:
        try:
            send()
        except zenoh.ZError as exc:  # the querier gave up or the session is closing
            log.debug("reply to %s failed: %s", query.key, exc)

    def finish(self, query: QueryIn) -> None:
        query.token.drop()

    def ask_world(self, request: int) -> None:
        key, put = self.loop.keys.sim_service("world"), self.inbox.put

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                put(WorldReply(request, reply.ok.payload.to_bytes()))
            elif reply.err is not None:
                text = reply.err.payload.to_bytes().decode("utf-8", "replace")
                put(WorldReply(request, None, str(ServiceError(key, text))))

        try:
            self.session.get(key, on_reply, timeout=self.loop.config.world_timeout_s)
        except zenoh.ZError as exc:  # the session is closing: the loop gives the request up
            log.debug("world service: %s", exc)


def main(
    keys: Keys, bus: BusConfig, config: PlannerConfig | None = None, world: WorldMessage | None = None
) -> int:
    """Serve ``keys.robot``'s plans until SIGTERM/SIGINT; the exit code. ``world`` None: the
    world comes from the simulator's world service."""
    config = config if config is not None else PlannerConfig()
    inbox = Inbox(config.query_limit)
    stop = install_stop_signals(wake=inbox.wake)
    try:
        with (
            open_session(bus, stop=stop) as session,
            PlannerNode(session, keys, config, world, inbox=inbox, stop=stop) as node,
        ):
            return node.run()
    except Interrupted:
        return 0
    except NodeError as exc:
        print(f"turnpath-hil planner: {exc}", file=sys.stderr)
        return 1
