"""The simulator process: :class:`~turnpath_hil.sim.loop.SimLoop` on the Zenoh bus, so that a
controller cannot tell it from a robot.

Thin shell: it declares the keys, services and the liveliness token, and moves bytes. Zenoh
callbacks only put raw payloads and queries on the loop's bounded :class:`~turnpath_hil.sim.loop.Inbox`;
the loop (``turnpath_hil.sim.loop``: tick gating, deadlines, watchdog, services, decoding and
rejection counting) runs in the main thread and hands its typed outputs back here, where they
are encoded and published or sent as replies. :func:`main` is the process (stop signals, the
session, the ready-fd announce); its flags are in :mod:`turnpath_hil.commands.sim`
(``turnpath-hil sim SCENARIO``, or ``python -m turnpath_hil.nodes.sim_node SCENARIO``).

Every robot of the scenario is served under its own namespace
(:func:`~turnpath_hil.sim.loop.robot_namespaces`).

See ``docs/simulator.md`` for the time model and ``docs/protocol.md`` for keys and messages.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from turnpath_hil.bus import BusConfig, Keys, encode, open_session
from turnpath_hil.bus.session import listening_endpoints
from turnpath_hil.errors import Interrupted, NodeError
from turnpath_hil.nodes.common import install_stop_signals
from turnpath_hil.scenario import Scenario
from turnpath_hil.sim.loop import (
    ROBOT_SERVICES,
    SERVICES,
    TOPIC_ENCODERS,
    CommandIn,
    Inbox,
    PlanIn,
    ServiceCall,
    SimConfig,
    SimLoop,
    Topic,
)

__all__ = ["SimNode", "main"]

log = logging.getLogger(__name__)


class SimNode:
    """A :class:`SimLoop` on one Zenoh session: declares its keys, services and token, and is the
    loop's outbox. Use as a context manager; call :meth:`run`.

    ``inbox`` and ``stop`` may be made first, so that a signal handler can set the stop and wake
    the loop before the node exists (:func:`run_sim`).
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        scenario: Scenario,
        config: SimConfig,
        *,
        inbox: Inbox | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.inbox = inbox if inbox is not None else Inbox()
        self.loop = SimLoop(scenario, config, keys, self.inbox, self, stop=stop)
        self._sinks: dict[Topic, list[zenoh.Publisher]] = {topic: [] for topic in TOPIC_ENCODERS}
        self._declared: list[Any] = []
        try:
            self._declare()
        except BaseException:
            self.close()
            raise

    def _declare(self) -> None:
        s, put = self.session, self.inbox.put

        def publisher(key: str, *, droppable: bool = False, express: bool = True) -> zenoh.Publisher:
            pub = s.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.DROP
                if droppable
                else zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                express=express,  # no batching delay: the lockstep round trip waits on the tick's messages
            )
            self._declared.append(pub)
            return pub

        def on_query(name: str, robot: int) -> Callable[[zenoh.Query], None]:
            def run(query: zenoh.Query) -> None:
                raw = query.payload.to_bytes() if query.payload is not None else b""
                put(ServiceCall(name, raw, robot, query))

            return run

        def on_command(kind: Any, robot: int) -> Callable[[zenoh.Sample], None]:
            return lambda sample: put(CommandIn(kind, sample.payload.to_bytes(), robot))

        def on_plan(robot: int) -> Callable[[zenoh.Sample], None]:
            return lambda sample: put(PlanIn(sample.payload.to_bytes(), robot))

        # QoS as in docs/protocol.md: clock and scan may be dropped under congestion.
        self._sinks["clock"].append(publisher(self.loop.keys.clock, droppable=True))
        for robot in self.loop.robots:
            rk, i = robot.keys, robot.index
            self._sinks["odom"].append(publisher(rk.odom))
            self._sinks["ground_truth"].append(publisher(rk.ground_truth))
            self._sinks["contacts"].append(publisher(rk.contacts))
            self._sinks["scan"].append(publisher(rk.scan, droppable=True, express=False))
            self._sinks["watchdog"].append(publisher(rk.watchdog))
            self._sinks["disturbance"].append(publisher(rk.disturbance))
            self._declared.append(s.declare_subscriber(rk.cmd_wheels, on_command("wheels", i)))
            self._declared.append(s.declare_subscriber(rk.cmd_twist, on_command("twist", i)))
            if self.loop.config.gui:  # the plan is drawn, never used
                self._declared.append(s.declare_subscriber(rk.path, on_plan(i)))
            for name in ROBOT_SERVICES:
                self._declared.append(s.declare_queryable(self.loop.service_key(name, i), on_query(name, i)))
        for name in SERVICES:
            if name not in ROBOT_SERVICES:
                self._declared.append(s.declare_queryable(self.loop.service_key(name), on_query(name, 0)))
        # Last: whoever sees the token can use every key at once.
        self._declared.append(s.liveliness().declare_token(self.loop.keys.alive_sim))

    def run(self) -> int:
        """Run the loop until stopped, ``max_ticks`` or ``duration``; returns the exit code (0)."""
        return self.loop.run()

    def close(self) -> None:
        """Undeclare everything, answer a pending step, disconnect PyBullet (the session is the caller's)."""
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception as exc:  # already gone with a closing session
                log.debug("undeclare: %s", exc)
        self._declared.clear()
        self.loop.close()

    def __enter__(self) -> SimNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop's outbox ---------------------------------------------------------------------
    def publish(self, topic: Topic, robot: int, message: Any) -> None:
        self._sinks[topic][robot].put(TOPIC_ENCODERS[topic](message))

    def listened(self, topic: Topic, robot: int) -> bool:
        status = self._sinks[topic][robot].matching_status  # ~1 us: from Zenoh's own routing tables
        # a MatchingStatus at run time (eclipse-zenoh 1.x), typed bool in the package's stubs
        return bool(getattr(status, "matching", status))

    def reply(self, call: ServiceCall, message: Any) -> None:
        query = call.token
        try:
            query.reply(query.key_expr, encode(message))
        except Exception as exc:  # the querier gave up or the session is closing
            log.debug("reply to %s failed: %s", query.key_expr, exc)
        finally:
            query.drop()

    def reject(self, call: ServiceCall, text: str) -> None:
        query = call.token
        try:
            query.reply_err(text.encode())
        except Exception as exc:  # the querier gave up or the session is closing
            log.debug("error reply to %s failed: %s", query.key_expr, exc)
        finally:
            query.drop()


# -- the process ------------------------------------------------------------------------------
def main(
    scenario: Scenario, config: SimConfig, bus: BusConfig, keys: Keys, *, ready_fd: int | None = None
) -> int:
    """Serve ``scenario`` on the bus until stopped (SIGINT/SIGTERM) or the config's tick limit:
    0 on a clean stop, 1 when the bus cannot start. ``ready_fd``: once serving, write one JSON line
    ``{"endpoints": [...]}`` (the endpoints really listened on) to it and close it. The CLI is
    :mod:`turnpath_hil.commands.sim`."""
    inbox = Inbox()
    with install_stop_signals(wake=inbox.wake) as stop:
        try:
            with (
                open_session(bus, stop=stop) as session,
                SimNode(session, keys, scenario, config, inbox=inbox, stop=stop) as node,
            ):
                if stop.is_set():
                    return 0
                if ready_fd is not None:
                    _announce(session, ready_fd, bus.listen)
                log.info(
                    "sim %s: %s mode, listening %s, connecting %s",
                    scenario.name,
                    config.mode,
                    list(bus.listen),
                    list(bus.connect),
                )
                return node.run()
        except Interrupted:
            return 0
        except NodeError as exc:
            print(f"turnpath-hil sim: {exc}", file=sys.stderr)
            return 1


def _announce(session: zenoh.Session, fd: int, listen: tuple[str, ...]) -> None:
    """Tell the launcher where this simulator really listens (a ``:0`` port resolved)."""
    endpoints = listening_endpoints(session) if any(e.endswith(":0") for e in listen) else list(listen)
    line = json.dumps({"endpoints": endpoints}) + "\n"
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        out.write(line)


if __name__ == "__main__":  # python -m turnpath_hil.nodes.sim_node SCENARIO ...: the `sim` command
    from turnpath_hil.commands.sim import cli

    sys.exit(cli())
