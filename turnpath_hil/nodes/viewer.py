"""``turnpath-hil view``: the bus, live, over the Foxglove WebSocket protocol (``foxglove-sdk``).

Serves the channels a recording has (:mod:`turnpath_hil.record.ros` as ROS 2 CDR, and every bus
message raw as JSON on its key) on ``ws://127.0.0.1:8765`` by default: loopback only unless
``--host`` says otherwise. Open it in Foxglove or Lichtblick with "Open connection" ->
"Foxglove WebSocket". The server broadcasts sim time (the latest ``t`` on the clock, ground truth
or odometry). ``/world`` and the other latched topics are sent again to each new subscriber.
Runs until SIGTERM/SIGINT, across runs. The Zenoh callback and the server's callbacks only
enqueue; the main loop converts and logs.
"""

from __future__ import annotations

import argparse
import logging
import queue
import sys
import threading
from typing import Any

from turnpath_hil.argtypes import port_number
from turnpath_hil.bus import Keys, add_bus_arguments, bus_config_from_args, open_session
from turnpath_hil.errors import Interrupted, NodeError
from turnpath_hil.nodes.common import install_stop_signals
from turnpath_hil.nodes.recorder import BusTap, fetch_world
from turnpath_hil.text import printable

__all__ = ["add_parser", "run_view"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "view",
        help="serve the bus live to Foxglove / Lichtblick (Foxglove WebSocket protocol)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--port", type=port_number, default=DEFAULT_PORT, help=f"default {DEFAULT_PORT}")
    p.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help=f"address to serve on (default {DEFAULT_HOST}: this machine only; another address exposes"
        " the live bus to that network, unauthenticated)",
    )
    add_bus_arguments(p, listen_by_default=False, robot=False)
    p.set_defaults(handler=run_view)
    return p


class _Channels:
    """One foxglove channel per topic, made on first use; latched topics kept for new subscribers."""

    def __init__(self, foxglove: Any, context: Any) -> None:
        self.fx, self.context = foxglove, context
        self.channels: dict[str, Any] = {}
        self.latched: dict[str, tuple[bytes, int]] = {}  # topic -> (data, log time)

    def _channel(self, topic: str, encoding: str, schema: str | None) -> Any:
        ch = self.channels.get(topic)
        if ch is None:
            fx_schema = None
            if schema is not None:
                from turnpath_hil.record import cdr

                fx_schema = self.fx.Schema(name=schema, encoding="ros2msg", data=cdr.msgdef(schema).encode())
            ch = self.channels[topic] = self.fx.Channel(
                topic, schema=fx_schema, message_encoding=encoding, context=self.context
            )
        return ch

    def raw(self, key: str, payload: bytes, log_ns: int) -> None:
        self._channel(key, "json", None).log(payload, log_time=log_ns)

    def ros(self, msg: Any, log_ns: int) -> None:
        from turnpath_hil.record import cdr

        data = cdr.serialize(msg.schema, msg.message)
        if msg.latched:
            self.latched[msg.topic] = (data, log_ns)
        self._channel(msg.topic, "cdr", msg.schema).log(data, log_time=log_ns)

    def resend(self, topic: str) -> None:
        held = self.latched.get(topic)
        if held is not None:
            self.channels[topic].log(held[0], log_time=held[1])


def run_view(args: argparse.Namespace) -> int:
    """0 after a signal, 1 when the bus or the server failed, 2 for bad input."""
    try:
        import foxglove
        import foxglove.websocket

        from turnpath_hil.record.mcapfile import SimStamper
        from turnpath_hil.record.ros import Translator
    except ModuleNotFoundError as exc:
        print(f"turnpath-hil view: needs {exc.name}: pip install 'turnpath-hil[view]'", file=sys.stderr)
        return 2
    try:
        keys = Keys(args.prefix)
    except ValueError as exc:
        print(f"turnpath-hil view: --prefix: {exc}", file=sys.stderr)
        return 2
    stop = install_stop_signals()
    subscribed: queue.SimpleQueue[str] = queue.SimpleQueue()

    class Listener(foxglove.websocket.ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            subscribed.put(channel.topic)  # only enqueue: the main loop resends latched topics

    context = foxglove.Context()
    try:
        server = foxglove.start_server(
            name="turnpath-hil",
            host=args.host,
            port=args.port,
            capabilities=[foxglove.Capability.Time],
            server_listener=Listener(),
            context=context,
        )
    except Exception as exc:  # foxglove raises its own error for a port in use or a bad address
        print(
            f"turnpath-hil view: cannot serve on {printable(args.host)}:{args.port}: {exc}", file=sys.stderr
        )
        return 1
    try:
        with open_session(bus_config_from_args(args, listen_by_default=False), stop=stop) as session:
            print(
                f"turnpath-hil view: serving prefix {keys.prefix!r} on ws://{args.host}:{server.port}"
                " (Foxglove / Lichtblick: Open connection -> Foxglove WebSocket)",
                file=sys.stderr,
                flush=True,
            )
            _serve(
                session, keys, stop, _Channels(foxglove, context), server, subscribed, SimStamper, Translator
            )
    except Interrupted:
        return 0
    except NodeError as exc:
        print(f"turnpath-hil view: {printable(str(exc))}", file=sys.stderr)
        return 1
    finally:
        server.stop()
    return 0


def _serve(
    session: Any,
    keys: Keys,
    stop: threading.Event,
    out: _Channels,
    server: Any,
    subscribed: queue.SimpleQueue[str],
    stamper_cls: Any,
    translator_cls: Any,
) -> None:
    stamper, translator = stamper_cls(keys.prefix), translator_cls(keys.prefix)
    tap = BusTap(session, keys.prefix)
    try:
        world = fetch_world(session, keys, stop)
        if world is None:
            return
        out.raw(keys.sim_service("world"), world, 0)
        for msg in translator.world(world):
            out.ros(msg, 0)
        last_ns = -1
        while not stop.is_set():
            while not subscribed.empty():
                out.resend(subscribed.get())
            item = tap.get(0.1)
            if item is None:
                continue
            key, payload = item
            log_ns = stamper.observe(key, payload) or 0
            out.raw(key, payload, log_ns)
            for msg in translator.translate(key, payload):
                out.ros(msg, log_ns)
            if log_ns != last_ns:
                server.broadcast_time(log_ns)
                last_ns = log_ns
    finally:
        tap.close()
