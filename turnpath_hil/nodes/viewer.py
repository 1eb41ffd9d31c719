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

The process is :func:`main` with a :class:`ViewerConfig`; its flags are
:mod:`turnpath_hil.commands.view`'s.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from turnpath_hil.bus import DEFAULT_ENDPOINT, BusConfig, Keys, open_session
from turnpath_hil.errors import Interrupted, NodeError
from turnpath_hil.nodes.common import install_stop_signals
from turnpath_hil.nodes.recorder import BusTap, fetch_world
from turnpath_hil.text import printable

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "ViewerConfig", "main"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"
END_FLUSH_S = 20.0  # wall seconds --until-run-end waits for slow clients to take the last messages
_LATCHED_LEAVES = ("sim/srv/world", "run/info", "path")


@dataclass(frozen=True)
class ViewerConfig:
    """What ``turnpath-hil view`` is told (:mod:`turnpath_hil.commands.view` builds it)."""

    host: str = DEFAULT_HOST  # address to serve on; loopback unless told otherwise
    port: int = DEFAULT_PORT  # TCP port of the WebSocket server and the page; 0: any free one
    allow_origins: tuple[str, ...] = ()  # web origins accepted beside loopback (``--allow-origin``)
    until_run_end: bool = False  # exit once RunEnd has been handed to every client
    keys: Keys = field(default_factory=Keys)  # the prefix it serves (every robot under it)
    bus: BusConfig = field(default_factory=lambda: BusConfig(connect=(DEFAULT_ENDPOINT,)))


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


def main(config: ViewerConfig) -> int:
    """Serve until a signal (or the run's end with ``until_run_end``): 0 then, 1 when the bus or
    the server failed. Needs the ``view`` extra (the command says so before it gets here)."""
    from turnpath_hil.nodes.foxglove_server import FoxgloveServer, origin_pattern
    from turnpath_hil.record.mcapfile import SimStamper
    from turnpath_hil.record.ros import Translator

    keys = config.keys
    stop = install_stop_signals()
    origins = [origin_pattern(o) for o in config.allow_origins]
    server = FoxgloveServer(config.host, config.port, name="turnpath-hil", origins=origins, http_get=_page)
    try:
        server.start()
    except OSError as exc:  # a port in use or a bad address
        print(
            f"turnpath-hil view: cannot serve on {printable(config.host)}:{config.port}:"
            f" {exc.strerror or exc}",
            file=sys.stderr,
        )
        return 1
    try:
        with open_session(config.bus, stop=stop) as session:
            host = f"[{config.host}]" if ":" in config.host else config.host
            print(
                f"turnpath-hil view: serving prefix {keys.prefix!r} on ws://{host}:{server.port}"
                " (Foxglove / Lichtblick: Open connection -> Foxglove WebSocket); the page:",
                file=sys.stderr,
            )
            print(f"http://{host}:{server.port}/", file=sys.stderr, flush=True)
            _serve(session, keys, stop, _Outlet(server, keys.prefix), server, SimStamper, Translator,
                   config.until_run_end)  # fmt: skip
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
