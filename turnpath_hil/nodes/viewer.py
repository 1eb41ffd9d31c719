"""``turnpath-hil view``: the bus, live, over the Foxglove WebSocket protocol, and a page of our own.

Serves the channels a recording has (:mod:`turnpath_hil.record.ros` as ROS 2 CDR, and every bus
message raw as JSON on its key) and the page's channels (:mod:`turnpath_hil.record.scene`) on
``ws://127.0.0.1:8765`` by default, with :mod:`turnpath_hil.nodes.foxglove_server` (subprotocols
``foxglove.websocket.v1`` and ``foxglove.sdk.v1``); the same port answers ``http://127.0.0.1:8765/``
with a self-contained page that draws the run. Loopback only unless ``--host`` says otherwise;
WebSocket clients from a web page are accepted only from loopback origins unless
``--allow-origin`` adds one. The server broadcasts sim time (the latest ``t`` on the clock, ground
truth or odometry); a new subscriber of a latched topic (``/world``, ``/goals``, ``/N/plan``, the
world, RunInfo and path keys, ``/page/...``) gets its latest message, and no one else does.

It subscribes to ``P/**``, asks the world service for the world, and only then declares its
liveliness token ``P/alive/viewer`` (``run --view`` starts the clock once it sees it, as for the
recorder), so a client connected before the clock misses nothing. Runs until SIGTERM/SIGINT,
across runs; with ``--until-run-end`` it exits 0 once RunEnd has been handed to every client.
The Zenoh callback and the server's callbacks only enqueue; the main loop converts.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
from importlib import resources
from pathlib import Path
from typing import Any

from turnpath_hil.argtypes import port_number
from turnpath_hil.bus import Keys, add_bus_arguments, bus_config_from_args, open_session
from turnpath_hil.errors import Interrupted, NodeError
from turnpath_hil.nodes.common import install_stop_signals
from turnpath_hil.nodes.recorder import BusTap, fetch_world
from turnpath_hil.text import printable

__all__ = ["add_parser", "origin_arg", "run_view"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"
END_FLUSH_S = 20.0  # wall seconds --until-run-end waits for slow clients to take the last messages
_LATCHED_LEAVES = ("sim/srv/world", "run/info", "path")


def origin_arg(text: str) -> str:
    """An ``--allow-origin`` value: ``scheme://host[:port]``, or ``scheme://host:*`` for any port."""
    import re

    if not re.fullmatch(r"[a-z][a-z0-9+.-]*://[^/\s?#]+", text):
        raise argparse.ArgumentTypeError(
            f"must be an origin such as https://app.foxglove.dev or http://robot.lan:* , got {text!r}"
        )
    return text


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "view",
        help="serve the bus live to Foxglove / Lichtblick and to a page of our own",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--port", type=port_number, default=DEFAULT_PORT, help=f"default {DEFAULT_PORT}")
    p.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help=f"address to serve on (default {DEFAULT_HOST}: this machine only; another address exposes"
        " the live bus to that network, unauthenticated)",
    )
    p.add_argument(
        "--allow-origin",
        type=origin_arg,
        action="append",
        default=[],
        metavar="ORIGIN",
        help="also accept WebSocket clients from this web origin (repeatable; default: loopback"
        " origins and clients that send none), e.g. https://app.foxglove.dev",
    )
    p.add_argument(
        "--until-run-end",
        action="store_true",
        help="exit once the run's RunEnd has been handed to every client (how run --view starts it)",
    )
    add_bus_arguments(p, listen_by_default=False, robot=False)
    p.set_defaults(handler=run_view)
    return p


def _page(path: str) -> tuple[str, bytes] | None:
    if path in ("/", "/index.html"):
        page = resources.files("turnpath_hil.nodes").joinpath("page.html")
        return "text/html; charset=utf-8", page.read_bytes()
    return None


class _Outlet:
    """Our topics as server channels, made on first use."""

    def __init__(self, server: Any, prefix: str) -> None:
        self.server, self.prefix = server, prefix
        self.channels: dict[str, int] = {}

    def _channel(self, topic: str, encoding: str, schema: str | None, latched: bool) -> int:
        ch = self.channels.get(topic)
        if ch is None:
            if schema is not None:
                from turnpath_hil.record import cdr

                ch = self.server.add_channel(topic, encoding, schema_name=schema, schema=cdr.msgdef(schema),
                                             schema_encoding="ros2msg", latched=latched)  # fmt: skip
            else:
                ch = self.server.add_channel(topic, encoding, latched=latched)
            self.channels[topic] = ch
        return ch

    def raw(self, key: str, payload: bytes, log_ns: int) -> None:
        from turnpath_hil.record.ros import kind_of

        kind = kind_of(self.prefix, key)
        latched = kind is not None and kind[1] in _LATCHED_LEAVES
        self.server.publish(self._channel(key, "json", None, latched), payload, log_ns)

    def ros(self, msg: Any, log_ns: int) -> None:
        from turnpath_hil.record import cdr
        from turnpath_hil.record.scene import scene_of

        data = cdr.serialize(msg.schema, msg.message)
        self.server.publish(self._channel(msg.topic, "cdr", msg.schema, msg.latched), data, log_ns)
        scene = scene_of(msg)
        if scene is not None:
            self.page(scene, log_ns)

    def page(self, msg: Any, log_ns: int) -> None:
        data = json.dumps(msg.body, allow_nan=False, separators=(",", ":")).encode()
        self.server.publish(self._channel(msg.topic, "json", None, msg.latched), data, log_ns)

    def unlatch(self, topic: str) -> None:
        ch = self.channels.get(topic)
        if ch is not None:
            self.server.unlatch(ch)


def run_view(args: argparse.Namespace) -> int:
    """0 after a signal (or the run's end with --until-run-end), 1 when the bus or the server
    failed, 2 for bad input."""
    try:
        import rosbags  # noqa: F401  (the ROS channels' CDR)
        import websockets  # noqa: F401

        from turnpath_hil.nodes.foxglove_server import FoxgloveServer, origin_pattern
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
    server = FoxgloveServer(
        args.host, args.port, name="turnpath-hil", origins=[origin_pattern(o) for o in args.allow_origin],
        http_get=_page,
    )  # fmt: skip
    try:
        server.start()
    except OSError as exc:  # a port in use or a bad address
        print(
            f"turnpath-hil view: cannot serve on {printable(args.host)}:{args.port}: {exc.strerror or exc}",
            file=sys.stderr,
        )
        return 1
    try:
        with open_session(bus_config_from_args(args, listen_by_default=False), stop=stop) as session:
            host = f"[{args.host}]" if ":" in args.host else args.host
            print(
                f"turnpath-hil view: serving prefix {keys.prefix!r} on ws://{host}:{server.port}"
                " (Foxglove / Lichtblick: Open connection -> Foxglove WebSocket); the page:",
                file=sys.stderr,
            )
            print(f"http://{host}:{server.port}/", file=sys.stderr, flush=True)
            _serve(session, keys, stop, _Outlet(server, keys.prefix), server, SimStamper, Translator,
                   args.until_run_end)  # fmt: skip
    except Interrupted:
        return 0
    except NodeError as exc:
        print(f"turnpath-hil view: {printable(str(exc))}", file=sys.stderr)
        return 1
    finally:
        stats = server.stats()
        (log.warning if stats.dropped else log.info)(
            "served %d clients: %d frames sent, %d dropped (slow clients)",
            stats.clients_total, stats.sent, stats.dropped,
        )  # fmt: skip
        server.stop()
    return 0


class _RunWatch:
    """The raw messages of the current run (from RunInfo on), for its summary at RunEnd."""

    def __init__(self, prefix: str, world_key: str, world: bytes) -> None:
        from turnpath_hil.record.mcapfile import RawMessage

        self.prefix, self.world = prefix, RawMessage(world_key, 0, world)
        self.raw: list[Any] | None = None  # None: no RunInfo seen yet

    def feed(self, key: str, payload: bytes, log_ns: int, leaf: str | None) -> dict[str, Any] | None:
        """Keep one message; the page's ``/page/end`` body when it was RunEnd."""
        from turnpath_hil.record.mcapfile import RawMessage

        if leaf == "run/info":
            self.raw = [self.world]
        if self.raw is not None:
            self.raw.append(RawMessage(key, log_ns, payload))
        if leaf != "run/end":
            return None
        body = self._summary()
        self.raw = None
        if body is None:
            try:
                end = json.loads(payload)
                body = {"outcome": str(end.get("outcome") or "ended"), "reason": str(end.get("reason", "")),
                        "passed": None}  # fmt: skip
            except (ValueError, AttributeError):
                body = {"outcome": "ended", "reason": "", "passed": None}
        return body

    def _summary(self) -> dict[str, Any] | None:
        if self.raw is None:
            return None
        from turnpath_hil.record.mcapfile import Recording
        from turnpath_hil.record.summary import summary_of
        from turnpath_hil.verdict import summary_json

        try:
            s = summary_of(Recording(Path("live"), self.prefix, "", tuple(self.raw), {}, {}))
        except Exception as exc:  # a run seen only in part: the page still shows RunEnd
            log.info("no summary of the run: %s", exc)
            return None
        body: dict[str, Any] = json.loads(summary_json(s))
        return body


def _serve(
    session: Any,
    keys: Keys,
    stop: threading.Event,
    out: _Outlet,
    server: Any,
    stamper_cls: Any,
    translator_cls: Any,
    until_run_end: bool = False,
) -> None:
    from turnpath_hil.record.ros import kind_of
    from turnpath_hil.record.scene import PageMessage, page_robots, page_world

    stamper, translator = stamper_cls(keys.prefix), translator_cls(keys.prefix)
    tap = BusTap(session, keys.prefix)
    token = None
    try:
        world = fetch_world(session, keys, stop)
        if world is None:
            return
        out.raw(keys.sim_service("world"), world, 0)
        for msg in translator.world(world):
            out.ros(msg, 0)
        page = page_world(world)
        if page is not None:
            out.page(page, 0)
        watch = _RunWatch(keys.prefix, keys.sim_service("world"), world)
        token = session.liveliness().declare_token(keys.alive_viewer)
        last_ns = -1
        while not stop.is_set():
            item = tap.get(0.1)
            if item is None:
                continue
            key, payload = item
            log_ns = stamper.observe(key, payload) or 0
            kind = kind_of(keys.prefix, key)
            leaf = kind[1] if kind is not None and not kind[0] else None
            if leaf == "run/info":
                out.unlatch("/page/end")
                robots = page_robots(payload)
                if robots is not None:
                    out.page(robots, log_ns)
            out.raw(key, payload, log_ns)
            for msg in translator.translate(key, payload):
                out.ros(msg, log_ns)
            if log_ns != last_ns:
                server.broadcast_time(log_ns)
                last_ns = log_ns
            ended = watch.feed(key, payload, log_ns, leaf)
            if ended is not None:
                for msg in translator.finish():
                    out.ros(msg, log_ns)
                out.page(PageMessage("/page/end", ended), log_ns)
                if until_run_end:
                    if not server.flush(END_FLUSH_S):
                        log.warning("a client still had messages %.0f s after the run's end", END_FLUSH_S)
                    return
    finally:
        if token is not None:
            token.undeclare()
        tap.close()
