"""A Foxglove WebSocket server (``foxglove.websocket.v1`` and ``foxglove.sdk.v1``) on ``websockets``.

What ``view`` needs and ``foxglove-sdk`` 0.30 cannot give: both subprotocol names (the SDK
accepts only ``foxglove.sdk.v1``, so the published ws-protocol client and Lichtblick before
December 2025 get HTTP 400), an Origin check (the SDK takes any web page's connection), the latched
topics sent to one new subscriber only, and a slow client's drops counted. The protocol is small
(JSON control messages, two binary opcodes), so this is a thin layer over the maintained
``websockets`` package, which does the HTTP and WebSocket parts (handshake, subprotocol
negotiation, Origin check, framing, back-pressure).

Threads: the server's asyncio loop runs in its own thread. The owner (``view``'s main loop)
calls :meth:`FoxgloveServer.add_channel`, :meth:`~FoxgloveServer.publish` and
:meth:`~FoxgloveServer.broadcast_time` from its thread; they only append to an inbox that the
loop drains, in order, so a channel is always advertised before its first message and a
subscription made on an advertisement always finds its channel.

A channel's first messages come before anyone can have subscribed to it: for each client, the
messages of a channel advertised while it is connected are held (up to ``PENDING_MAX``, for
``PENDING_S``) and handed over with its subscription, so a client that subscribes on the
advertisement misses none. Per client: control messages (server info, advertisements, status)
and the latched messages a subscription asks for are never dropped; live messages wait in a
queue of ``backlog`` frames, and when it is full the oldest one goes and is counted: the client
gets a ``status`` warning with the count (at most once a second), the log a warning, and
:meth:`FoxgloveServer.stats` the total.
"""

from __future__ import annotations

import asyncio
import collections
import itertools
import json
import logging
import re
import struct
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["SUBPROTOCOLS", "Channel", "FoxgloveServer", "ServerStats", "loopback_origins", "origin_pattern"]

log = logging.getLogger(__name__)

#: Both names of the protocol (one protocol: see the Lichtblick and ros-foxglove-bridge trackers).
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA, TIME = 0x01, 0x02
DEFAULT_BACKLOG = 4096  # live frames queued per client before the oldest is dropped
WRITE_LIMIT = 1 << 20  # [bytes] websockets' write buffer before a send waits for the client
STATUS_EVERY_S = 1.0  # at most one "dropped" status per client per second
PENDING_S = 5.0  # [s] a new channel's messages wait this long for a client to subscribe ...
PENDING_MAX = 256  # ... up to this many
_INFO, _WARNING, _ERROR = 0, 1, 2
_LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")


def origin_pattern(origin: str) -> re.Pattern[str]:
    """The pattern one ``--allow-origin`` value stands for: exact, or any port for ``:*``.

    >>> bool(origin_pattern("http://robot.lan:*").fullmatch("http://robot.lan:3000"))
    True
    >>> bool(origin_pattern("https://app.foxglove.dev").fullmatch("https://app.foxglove.dev.evil"))
    False
    """
    if origin.endswith(":*"):
        return re.compile(re.escape(origin[:-2]) + r"(:\d+)?")
    return re.compile(re.escape(origin))


def loopback_origins() -> list[re.Pattern[str]]:
    """``http://127.0.0.1``, ``http://localhost`` and ``http://[::1]``, any port."""
    return [origin_pattern(f"http://{h}:*") for h in _LOOPBACK_HOSTS]


@dataclass(frozen=True)
class Channel:
    """One advertised channel (the protocol's ``advertise`` entry)."""

    id: int
    topic: str
    encoding: str  # "cdr" or "json"
    schema_name: str
    schema: str
    schema_encoding: str  # "ros2msg", or "" for schemaless JSON
    latched: bool  # a new subscriber gets the latest message at once

    def advert(self) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id, "topic": self.topic, "encoding": self.encoding,
                               "schemaName": self.schema_name, "schema": self.schema}  # fmt: skip
        if self.schema_encoding:
            out["schemaEncoding"] = self.schema_encoding
        return out


@dataclass(frozen=True)
class ServerStats:
    clients_now: int
    clients_total: int
    sent: int  # message and time frames handed to clients
    dropped: int  # live frames dropped because a client read too slowly


@dataclass(eq=False)  # one per connection, kept in a set
class _Client:
    ws: Any
    name: str
    subs: dict[int, int] = field(default_factory=dict)  # subscription id -> channel id
    by_channel: dict[int, int] = field(default_factory=dict)  # channel id -> subscription id
    control: collections.deque[str | bytes] = field(default_factory=collections.deque)
    data: collections.deque[bytes] = field(default_factory=collections.deque)
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    sent: int = 0
    dropped: int = 0
    reported: int = 0  # drops told to the client so far
    reported_at: float = 0.0
    # channels advertised while connected, not subscribed yet: what they carried meanwhile
    pending: dict[int, tuple[float, collections.deque[tuple[int, bytes]]]] = field(default_factory=dict)


def _frame(sub_id: int, log_ns: int, data: bytes) -> bytes:
    return struct.pack("<BIQ", MESSAGE_DATA, sub_id, log_ns) + data


class FoxgloveServer:
    """Serve channels to Foxglove WebSocket clients; ``http_get(path)`` answers plain HTTP GETs
    (``(content type, body)`` or None for 404), e.g. a page of our own on the same port."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        name: str,
        origins: Sequence[re.Pattern[str]] = (),
        backlog: int = DEFAULT_BACKLOG,
        http_get: Callable[[str], tuple[str, bytes] | None] | None = None,
    ) -> None:
        self.host, self.name, self.backlog = host, name, backlog
        self._want_port = port
        self._origins = [None, *loopback_origins(), *origins]  # None: a client that sends no Origin
        self._hosts = {*_LOOPBACK_HOSTS, host if ":" not in host else f"[{host}]"}
        self._http_get = http_get
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._inbox: collections.deque[tuple[Any, ...]] = collections.deque()
        self._scheduled = False
        self._channels: dict[int, Channel] = {}
        self._latched: dict[int, tuple[int, bytes]] = {}  # channel id -> (log ns, data)
        self._clients: set[_Client] = set()
        self._clients_total = self._sent_gone = self._dropped_gone = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: Any = None
        self._session = f"turnpath-{time.time_ns()}"
        self.port = 0

    # -- the owner's side (any thread) -----------------------------------------------------------
    def start(self) -> FoxgloveServer:
        """Listen (raises OSError for a port in use or a bad address) and serve in a thread."""
        ready: dict[str, Any] = {}
        started = threading.Event()

        def main() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._listen())
            except BaseException as exc:  # handed to start(): a port in use, a bad address
                ready["error"] = exc
                started.set()
                loop.close()
                return
            started.set()
            try:
                loop.run_forever()
            finally:
                loop.close()

        self._thread = threading.Thread(target=main, name="foxglove-server", daemon=True)
        self._thread.start()
        started.wait()
        if "error" in ready:
            self._thread.join()
            raise ready["error"]
        return self

    def add_channel(
        self, topic: str, encoding: str, *, schema_name: str = "", schema: str = "",
        schema_encoding: str = "", latched: bool = False,
    ) -> int:  # fmt: skip
        """Advertise a channel to every client (now and later); its id."""
        ch = Channel(next(self._ids), topic, encoding, schema_name, schema, schema_encoding, latched)
        self._post(("channel", ch))
        return ch.id

    def publish(self, channel: int, data: bytes, log_ns: int) -> None:
        """One message to every subscriber of ``channel`` (and kept for new ones if it is latched)."""
        self._post(("message", channel, data, log_ns))

    def unlatch(self, channel: int) -> None:
        """Forget the message a latched channel holds (new subscribers get nothing until the next)."""
        self._post(("unlatch", channel))

    def broadcast_time(self, ns: int) -> None:
        self._post(("time", ns))

    def flush(self, timeout_s: float) -> bool:
        """Wait until every client has been handed everything published so far (True), or the
        timeout (False)."""
        done = threading.Event()
        self._post(("flush", done))
        deadline = time.monotonic() + timeout_s
        if not done.wait(timeout_s):
            return False
        while time.monotonic() < deadline:
            if self._call(self._idle):
                return True
            time.sleep(0.02)  # polling the send queues' state: nothing to wait on across threads
        return False

    def stats(self) -> ServerStats:
        return self._call(self._stats)

    def stop(self) -> None:
        loop, thread = self._loop, self._thread
        if loop is None or thread is None or not thread.is_alive():
            return
        fut = asyncio.run_coroutine_threadsafe(self._close(), loop)
        try:
            fut.result(5.0)
        except Exception as exc:  # closing is best effort
            log.debug("closing the server: %s", exc)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5.0)

    def _post(self, item: tuple[Any, ...]) -> None:
        with self._lock:
            self._inbox.append(item)
            if self._scheduled or self._loop is None:
                return
            self._scheduled = True
        self._loop.call_soon_threadsafe(self._drain)

    def _call(self, fn: Callable[[], Any]) -> Any:
        assert self._loop is not None

        async def run() -> Any:
            return fn()

        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(5.0)

    # -- the loop's side -------------------------------------------------------------------------
    async def _listen(self) -> None:
        from websockets.asyncio.server import serve

        self._server = await serve(
            self._handle, self.host, self._want_port, subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
            origins=self._origins, process_request=self._process_request, max_size=1 << 20,
            write_limit=WRITE_LIMIT, compression=None,
        )  # fmt: skip
        self.port = next(iter(self._server.sockets)).getsockname()[1]

    async def _close(self) -> None:
        for c in list(self._clients):
            await c.ws.close(1001, "server stopping")
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    def _process_request(self, connection: Any, request: Any) -> Any:
        """Plain HTTP (no Upgrade header): our page; a WebSocket upgrade goes on to the handshake
        (subprotocol and Origin checks). A Host that is not ours is refused (DNS rebinding)."""
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        host = request.headers.get("Host", "")
        hostname = host.rsplit(":", 1)[0] if not host.endswith("]") else host
        if hostname not in self._hosts and not any(
            p is not None and p.fullmatch(f"http://{host}") for p in self._origins
        ):
            return connection.respond(403, f"Host {host!r} is not served here\n")
        found = self._http_get(request.path.split("?", 1)[0]) if self._http_get is not None else None
        if found is None:
            return connection.respond(404, "not found\n")
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        kind, body = found
        headers = Headers(
            [("Content-Type", kind), ("Content-Length", str(len(body))), ("Cache-Control", "no-store"),
             ("Content-Security-Policy", "default-src 'self'; script-src 'unsafe-inline';"
              " style-src 'unsafe-inline'; connect-src 'self' ws: wss:"), ("Connection", "close")]
        )  # fmt: skip
        return Response(200, "OK", headers, body)

    def _drain(self) -> None:
        with self._lock:
            items = list(self._inbox)
            self._inbox.clear()
            self._scheduled = False
        for item in items:
            kind = item[0]
            if kind == "message":
                self._message(item[1], item[2], item[3])
            elif kind == "time":
                frame = struct.pack("<BQ", TIME, item[1])
                for c in self._clients:
                    self._queue_data(c, frame)
            elif kind == "channel":
                ch = item[1]
                self._channels[ch.id] = ch
                text = json.dumps({"op": "advertise", "channels": [ch.advert()]})
                until = time.monotonic() + PENDING_S
                for c in self._clients:
                    self._queue_control(c, text)
                    c.pending[ch.id] = (until, collections.deque(maxlen=PENDING_MAX))
            elif kind == "unlatch":
                self._latched.pop(item[1], None)
            elif kind == "flush":
                item[1].set()

    def _message(self, channel: int, data: bytes, log_ns: int) -> None:
        ch = self._channels.get(channel)
        if ch is None:
            return
        if ch.latched:
            self._latched[channel] = (log_ns, data)
        for c in self._clients:
            sub = c.by_channel.get(channel)
            if sub is not None:
                self._queue_data(c, _frame(sub, log_ns, data))
            elif channel in c.pending:  # advertised, the subscription may be on its way
                until, held = c.pending[channel]
                if time.monotonic() < until:
                    held.append((log_ns, data))
                else:
                    del c.pending[channel]

    def _queue_control(self, c: _Client, frame: str | bytes) -> None:
        c.control.append(frame)
        c.wake.set()

    def _queue_data(self, c: _Client, frame: bytes) -> None:
        if len(c.data) >= self.backlog:
            c.data.popleft()
            c.dropped += 1
            if c.dropped == 1:
                log.warning("client %s reads too slowly: dropping its oldest messages (counted)", c.name)
        c.data.append(frame)
        c.wake.set()

    def _status(self, c: _Client, level: int, message: str, ident: str | None = None) -> None:
        body: dict[str, Any] = {"op": "status", "level": level, "message": message}
        if ident is not None:
            body["id"] = ident
        self._queue_control(c, json.dumps(body))

    def _idle(self) -> bool:
        return not self._inbox and all(not c.control and not c.data for c in self._clients)

    def _stats(self) -> ServerStats:
        now = list(self._clients)
        return ServerStats(
            clients_now=len(now),
            clients_total=self._clients_total,
            sent=self._sent_gone + sum(c.sent for c in now),
            dropped=self._dropped_gone + sum(c.dropped for c in now),
        )

    async def _handle(self, ws: Any) -> None:
        addr = ws.remote_address
        c = _Client(ws, f"{addr[0]}:{addr[1]} ({ws.subprotocol})" if addr else str(ws.subprotocol))
        self._clients_total += 1
        log.info("client %s connected", c.name)
        info = {"op": "serverInfo", "name": self.name, "capabilities": ["time"], "supportedEncodings": [],
                "metadata": {}, "sessionId": self._session}  # fmt: skip
        self._queue_control(c, json.dumps(info))
        if self._channels:
            adverts = [ch.advert() for ch in self._channels.values()]
            self._queue_control(c, json.dumps({"op": "advertise", "channels": adverts}))
        self._clients.add(c)
        sender = asyncio.ensure_future(self._send_loop(c))
        try:
            async for text in ws:
                self._on_client_message(c, text)
        except Exception as exc:  # a connection closed abruptly, a protocol error
            log.debug("client %s: %s", c.name, exc)
        finally:
            self._clients.discard(c)
            sender.cancel()
            self._sent_gone += c.sent
            self._dropped_gone += c.dropped
            log.info("client %s disconnected: %d frames sent, %d dropped", c.name, c.sent, c.dropped)

    async def _send_loop(self, c: _Client) -> None:
        try:
            while True:
                await c.wake.wait()
                c.wake.clear()
                while c.control or c.data:
                    if c.dropped > c.reported and time.monotonic() - c.reported_at >= STATUS_EVERY_S:
                        c.reported, c.reported_at = c.dropped, time.monotonic()
                        log.warning("client %s: %d messages dropped so far", c.name, c.dropped)
                        text = f"turnpath-hil view: {c.dropped} messages dropped so far"
                        self._status(c, _WARNING, text + " (this client reads too slowly)", "dropped")
                    if c.control:
                        await c.ws.send(c.control.popleft())
                    else:
                        await c.ws.send(c.data.popleft())
                        c.sent += 1
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the client went away while we sent
            log.debug("client %s: send: %s", c.name, exc)

    def _on_client_message(self, c: _Client, text: str | bytes) -> None:
        if isinstance(text, bytes):
            self._status(c, _ERROR, "binary client messages are not supported by this server")
            return
        try:
            msg = json.loads(text)
            op = msg["op"]
        except (ValueError, KeyError, TypeError):
            self._status(c, _ERROR, "not a JSON object with an 'op'")
            return
        if op == "subscribe":
            self._subscribe(c, msg.get("subscriptions"))
        elif op == "unsubscribe":
            for sub_id in _ints(msg.get("subscriptionIds")):
                ch = c.subs.pop(sub_id, None)
                if ch is not None:
                    c.by_channel.pop(ch, None)
        else:
            self._status(c, _WARNING, f"op {str(op)[:40]!r} is not supported by this server")

    def _subscribe(self, c: _Client, subs: Any) -> None:
        if not isinstance(subs, list):
            self._status(c, _ERROR, "subscribe: 'subscriptions' must be a list")
            return
        for s in subs:
            sub_id, ch_id = (s.get("id"), s.get("channelId")) if isinstance(s, dict) else (None, None)
            if not isinstance(sub_id, int) or not isinstance(ch_id, int):
                self._status(c, _ERROR, "subscribe: each subscription needs an integer id and channelId")
                continue
            if ch_id not in self._channels:
                self._status(c, _ERROR, f"Unknown channel ID: {ch_id}")
                continue
            if sub_id in c.subs:
                self._status(c, _ERROR, f"subscription ID {sub_id} is already in use")
                continue
            if ch_id in c.by_channel:
                self._status(c, _WARNING, f"channel {ch_id} is already subscribed")
                continue
            c.subs[sub_id], c.by_channel[ch_id] = ch_id, sub_id
            pending = c.pending.pop(ch_id, None)
            if pending is not None and pending[1]:  # since the advertisement (the latest included)
                for log_ns, data in pending[1]:
                    self._queue_data(c, _frame(sub_id, log_ns, data))
                continue
            held = self._latched.get(ch_id)
            if held is not None:  # to this subscriber only, never dropped
                self._queue_control(c, _frame(sub_id, held[0], held[1]))


def _ints(value: Any) -> Iterable[int]:
    return [v for v in value if isinstance(v, int)] if isinstance(value, list) else []
