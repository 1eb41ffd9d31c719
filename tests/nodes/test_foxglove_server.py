"""The Foxglove WebSocket server of `view`, in-process, against real `websockets` clients on
loopback: subprotocols, the Origin and Host checks, latched messages to one subscriber, counted
drops for a client that does not read."""

from __future__ import annotations

import asyncio
import json
import logging
import struct
from collections.abc import Iterator
from typing import Any

import pytest

from turnpath_hil.nodes.foxglove_server import FoxgloveServer, origin_pattern

websockets = pytest.importorskip("websockets")


def page(path: str) -> tuple[str, bytes] | None:
    return ("text/html", b"<p>hi</p>") if path == "/" else None


@pytest.fixture
def server() -> Iterator[FoxgloveServer]:
    s = FoxgloveServer("127.0.0.1", 0, name="test", origins=[origin_pattern("http://robot.lan:*"),
                       origin_pattern("https://app.foxglove.dev")], backlog=8, http_get=page)  # fmt: skip
    s.start()
    try:
        yield s
    finally:
        s.stop()


async def _connect(port: int, subprotocols: list[str] | None, origin: str | None = None) -> Any:
    return await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=subprotocols, origin=origin)


async def _handshake_status(port: int, subprotocols: list[str] | None, origin: str | None = None) -> int:
    try:
        ws = await _connect(port, subprotocols, origin)
    except websockets.InvalidStatus as exc:
        return int(exc.response.status_code)
    proto = ws.subprotocol
    await ws.close()
    return {"foxglove.websocket.v1": 1, "foxglove.sdk.v1": 2}[proto]


@pytest.mark.parametrize(
    ("offered", "origin", "expected"),
    [
        (["foxglove.websocket.v1"], None, 1),
        (["foxglove.sdk.v1"], None, 2),
        (["foxglove.sdk.v1", "foxglove.websocket.v1"], None, 1),
        (None, None, 400),
        (["chat"], None, 400),
        (["foxglove.websocket.v1"], "http://127.0.0.1:5173", 1),
        (["foxglove.websocket.v1"], "http://localhost:8080", 1),
        (["foxglove.websocket.v1"], "http://[::1]:3000", 1),
        (["foxglove.websocket.v1"], "http://robot.lan:3000", 1),
        (["foxglove.websocket.v1"], "https://app.foxglove.dev", 1),
        (["foxglove.websocket.v1"], "https://evil.example", 403),
        (["foxglove.websocket.v1"], "http://127.0.0.1.evil.example", 403),
        (["foxglove.websocket.v1"], "https://app.foxglove.dev.evil.example", 403),
        (["foxglove.websocket.v1"], "null", 403),
    ],
    ids=[
        "classic",
        "sdk",
        "both",
        "none",
        "other",
        "loopback",
        "localhost",
        "ipv6",
        "allowed-port",
        "allowed",
        "foreign",
        "lookalike",
        "suffix",
        "null",
    ],
)
def test_subprotocols_and_origins(server: FoxgloveServer, offered: Any, origin: Any, expected: int) -> None:
    assert asyncio.run(_handshake_status(server.port, offered, origin)) == expected


def _http(port: int, host: str, path: str = "/") -> bytes:
    import socket

    with socket.create_connection(("127.0.0.1", port)) as s:
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
        out = b""
        while chunk := s.recv(65536):
            out += chunk
    return out


def test_the_page_is_served_to_our_hosts_only(server: FoxgloveServer) -> None:
    ok = _http(server.port, f"127.0.0.1:{server.port}")
    assert ok.startswith(b"HTTP/1.1 200") and ok.endswith(b"<p>hi</p>")
    assert _http(server.port, f"localhost:{server.port}").startswith(b"HTTP/1.1 200")
    assert _http(server.port, "rebound.evil.example").startswith(b"HTTP/1.1 403")  # DNS rebinding
    assert _http(server.port, f"127.0.0.1:{server.port}", "/other").startswith(b"HTTP/1.1 404")


async def _subscribe_all(ws: Any) -> dict[int, str]:
    """Read until an advertisement, subscribe to each channel, return subscription id -> topic."""
    while True:
        msg = json.loads(await ws.recv())
        if msg["op"] == "advertise":
            subs = {i + 1: ch["topic"] for i, ch in enumerate(msg["channels"])}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i + 1, "channelId": ch["id"]} for i, ch in enumerate(msg["channels"])]}))  # fmt: skip
            return subs


async def _frames(ws: Any, n: int) -> list[tuple[int, bytes]]:
    out = []
    while len(out) < n:
        f = await asyncio.wait_for(ws.recv(), 10)
        if isinstance(f, bytes) and f[0] == 1:
            out.append((struct.unpack_from("<I", f, 1)[0], f[13:]))
    return out


def test_latched_messages_go_to_each_new_subscriber_only(server: FoxgloveServer) -> None:
    world = server.add_channel("/world", "json", latched=True)
    live = server.add_channel("/live", "json")
    server.publish(world, b'{"w":1}', 0)

    async def main() -> tuple[list[Any], list[Any]]:
        a = await _connect(server.port, ["foxglove.websocket.v1"])
        subs_a = await _subscribe_all(a)
        got_a = await _frames(a, 1)  # the latched world, at once
        b = await _connect(server.port, ["foxglove.sdk.v1"])
        subs_b = await _subscribe_all(b)
        got_b = await _frames(b, 1)
        server.publish(live, b'{"n":1}', 1)
        got_a += await _frames(a, 1)  # the next live message, not the world again
        got_b += await _frames(b, 1)
        await a.close()
        await b.close()
        return [(subs_a[s], d) for s, d in got_a], [(subs_b[s], d) for s, d in got_b]

    got_a, got_b = asyncio.run(main())
    assert got_a == [("/world", b'{"w":1}'), ("/live", b'{"n":1}')]
    assert got_b == got_a


def test_a_subscription_sent_on_the_advertisement_finds_its_channel(server: FoxgloveServer) -> None:
    async def main() -> list[Any]:
        ws = await _connect(server.port, ["foxglove.websocket.v1"])
        json.loads(await ws.recv())  # serverInfo
        ch = server.add_channel("/new", "json")  # advertised after the client joined ...
        server.publish(ch, b"[1]", 5)  # ... and its first messages out before it can subscribe
        server.publish(ch, b"[2]", 6)
        subs = await _subscribe_all(ws)
        server.publish(ch, b"[3]", 7)
        got = await _frames(ws, 3)
        await ws.close()
        return [(subs[s], d) for s, d in got]

    assert asyncio.run(main()) == [("/new", b"[1]"), ("/new", b"[2]"), ("/new", b"[3]")]


def test_a_client_that_does_not_read_has_its_drops_counted_and_told(
    server: FoxgloveServer, caplog: pytest.LogCaptureFixture
) -> None:
    ch = server.add_channel("/flood", "json")
    payload = b"x" * 20_000

    async def main() -> list[dict[str, Any]]:
        ws = await websockets.connect(f"ws://127.0.0.1:{server.port}", subprotocols=["foxglove.sdk.v1"],
                                      max_queue=1, max_size=None)  # fmt: skip
        await _subscribe_all(ws)
        await asyncio.sleep(0.2)  # the subscription reaches the server (not a result check)
        for i in range(400):  # 8 MB: past the socket buffers, websockets' write limit and 8 frames
            server.publish(ch, payload, i)
        for _ in range(200):
            if (await asyncio.to_thread(server.stats)).dropped > 0:
                break
            await asyncio.sleep(0.05)  # polling the server's counter
        status = []
        while True:  # now read: the warning is among the control messages
            f = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(f, str) and json.loads(f)["op"] == "status":
                status.append(json.loads(f))
                break
        await ws.close()
        return status

    with caplog.at_level(logging.WARNING, logger="turnpath_hil.nodes.foxglove_server"):
        status = asyncio.run(main())
    assert status[0]["level"] == 1 and "dropped" in status[0]["message"]
    assert "reads too slowly" in caplog.text
    assert server.stats().dropped > 0
