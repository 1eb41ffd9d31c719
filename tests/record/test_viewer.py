"""`run --view` during a real closed loop (sim, planner, controller, viewer as processes), read by
plain WebSocket clients (`websockets`) that speak the Foxglove WebSocket protocol themselves and
decode the CDR with mcap_ros2's decoder (not ours), and by Debian's Chromium showing our page.

One run serves every assertion: the clock is held (`--controller external`) until the first
client (subprotocol `foxglove.websocket.v1`) and the page are connected; a second client
(`foxglove.sdk.v1`) joins in the middle of the drive; a page from a foreign Origin is refused.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import shutil
import signal
import struct
import subprocess
import time
import urllib.request
import uuid
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SCENARIOS, free_port
from tests.record.test_record_run import cli, stop_all

websockets = pytest.importorskip("websockets")
pytest.importorskip("mcap_ros2")

pytestmark = pytest.mark.slow
FIG9A = SCENARIOS / "paper" / "fig9a.yaml"
MESSAGE_DATA, TIME = 0x01, 0x02
PLAN_RGB, TRAIL_RGB, ROBOT_RGB = (0, 80, 255), (0, 170, 60), (220, 0, 0)  # page.html's COLORS
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def decoder_for(channel: dict[str, Any]) -> Any:
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                    data=channel["schema"].encode())  # fmt: skip
    return DecoderFactory().decoder_for(channel["encoding"], schema)


@dataclass
class Client:
    """A Foxglove WebSocket client that subscribes to every channel as soon as it is advertised."""

    subprotocol: str
    ws: Any = None
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    subs: dict[int, str] = field(default_factory=dict)  # subscription id -> topic
    got: dict[str, list[bytes]] = field(default_factory=dict)  # topic -> payloads
    times: list[int] = field(default_factory=list)
    status: list[dict[str, Any]] = field(default_factory=list)
    closed: asyncio.Event = field(default_factory=asyncio.Event)
    reader: Any = None

    async def connect(self, url: str, deadline: float) -> Client:
        while True:
            try:
                self.ws = await websockets.connect(url, subprotocols=[self.subprotocol], max_size=None)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)  # polling a port that is not open yet, not synchronisation
        self.reader = asyncio.ensure_future(self._read())
        return self

    async def _read(self) -> None:
        try:
            async for frame in self.ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        new = []
                        for ch in msg["channels"]:
                            self.channels[ch["id"]] = ch
                            sub_id = len(self.subs) + 1
                            self.subs[sub_id] = ch["topic"]
                            new.append({"id": sub_id, "channelId": ch["id"]})
                        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    elif msg["op"] == "status":
                        self.status.append(msg)
                elif frame[0] == MESSAGE_DATA:
                    sub_id, _log_ns = struct.unpack_from("<IQ", frame, 1)
                    self.got.setdefault(self.subs[sub_id], []).append(bytes(frame[13:]))
                elif frame[0] == TIME:
                    self.times.append(struct.unpack_from("<Q", frame, 1)[0])
        except websockets.ConnectionClosed:
            pass
        finally:
            self.closed.set()

    def topic_channel(self, topic: str) -> dict[str, Any]:
        return next(ch for ch in self.channels.values() if ch["topic"] == topic)

    def decoded(self, topic: str) -> list[Any]:
        decode = decoder_for(self.topic_channel(topic))
        return [decode(b) for b in self.got.get(topic, [])]

    def json(self, topic: str) -> list[Any]:
        return [json.loads(b) for b in self.got.get(topic, [])]


async def until(cond: Any, deadline: float, what: str) -> None:
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)  # polling state that arrives on another task


class Browser:
    """Debian's Chromium, headless, driven over the DevTools protocol (a websockets client)."""

    def __init__(self, url: str, profile: Path) -> None:
        self.proc = subprocess.Popen(
            [CHROMIUM or "chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={profile}", "--remote-debugging-port=0",
             "--window-size=800,600", url],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        self.profile, self.ws, self.n = profile, None, 0

    async def attach(self, deadline: float) -> None:
        port_file = self.profile / "DevToolsActivePort"
        await until(lambda: port_file.exists() and len(port_file.read_text().split()) >= 2, deadline,
                    "chromium's DevTools port")  # fmt: skip
        port = int(port_file.read_text().split()[0])
        listing = await asyncio.to_thread(
            lambda: urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list").read()
        )
        page = next(t for t in json.loads(listing) if t["type"] == "page")
        self.ws = await websockets.connect(page["webSocketDebuggerUrl"], max_size=None)

    async def call(self, method: str, **params: Any) -> Any:
        self.n += 1
        await self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.recv())
            if msg.get("id") == self.n:
                if "error" in msg:
                    raise AssertionError(f"{method}: {msg['error']}")
                return msg["result"]

    async def eval(self, expr: str) -> Any:
        result = await self.call("Runtime.evaluate", expression=expr, returnByValue=True)
        return result["result"].get("value")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        with contextlib.suppress(ProcessLookupError):  # its helpers, in the session we gave it
            os.killpg(self.proc.pid, signal.SIGKILL)


def png_pixels(data: bytes) -> tuple[int, int, list[bytes]]:
    """(width, height, rows of RGB(A) bytes) of an 8-bit, non-interlaced PNG (what Chromium writes)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, width = 8, b"", 0
    while pos < len(data):
        n, kind = struct.unpack_from(">I4s", data, pos)
        body = data[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            width, height, depth, color = struct.unpack_from(">IIBB", body)
            assert depth == 8 and color in (2, 6), (depth, color)
            bpp = 3 if color == 2 else 4
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw, rows, prev = zlib.decompress(idat), [], bytes(width * bpp)
    stride = width * bpp + 1
    for y in range(height):
        f, line = raw[y * stride], bytearray(raw[y * stride + 1 : (y + 1) * stride])
        for i in range(len(line)):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], prev[i - bpp] if i >= bpp else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line))
        prev = bytes(line)
    return width, bpp, rows


def count_colour(png: bytes, rgb: tuple[int, int, int], tol: int = 12) -> int:
    width, bpp, rows = png_pixels(png)
    n = 0
    for row in rows:
        for x in range(width):
            px = row[x * bpp : x * bpp + 3]
            if all(abs(px[i] - rgb[i]) <= tol for i in range(3)):
                n += 1
    return n


@dataclass
class LiveRun:
    summary: dict[str, Any]
    prefix: str
    early: Client
    late: Client
    foreign_origin_status: int | None
    page_state: dict[str, Any] | None
    screenshot: bytes | None
    view_log: str


async def _drive(tmp: Path) -> LiveRun:
    port, ws_port, prefix = free_port(), free_port(), f"t{uuid.uuid4().hex[:8]}"
    endpoint, url = f"tcp/127.0.0.1:{port}", f"ws://127.0.0.1:{ws_port}"
    deadline = time.monotonic() + 150
    run = cli("run", str(FIG9A), "--json", "--view", str(ws_port), "--port", str(port), "--prefix", prefix,
              "--controller", "external", "--log-dir", str(tmp / "logs"),
              log=tmp / "run.log", stdout=tmp / "run.json")  # fmt: skip
    procs = [run]
    browser = None
    try:
        early = await Client("foxglove.websocket.v1").connect(url, deadline)
        await until(lambda: "/world" in early.got and "/page/world" in early.got, deadline, "the world")
        if CHROMIUM is not None:
            browser = Browser(f"http://127.0.0.1:{ws_port}/", tmp / "chromium")
            await browser.attach(deadline)
            while not await browser.eval("window.turnpath !== undefined && window.turnpath.world !== null"):
                if time.monotonic() > deadline:
                    raise AssertionError("the page never drew the world")
                await asyncio.sleep(0.1)  # polling the page's state
        foreign = None
        try:  # a page from elsewhere in the user's browser
            ws = await websockets.connect(
                url, subprotocols=["foxglove.websocket.v1"], origin="http://evil.example"
            )
            await ws.close()
        except websockets.InvalidStatus as exc:
            foreign = exc.response.status_code
        # only now may the clock start: the controller is the last token the launcher waits for
        procs.append(cli("controller", "--connect", endpoint, "--prefix", prefix, log=tmp / "controller.log"))
        truth = f"{prefix}/robot/ground_truth"
        await until(lambda: len(early.got.get(truth, [])) > 150, deadline, "150 ticks")
        late = await Client("foxglove.sdk.v1").connect(url, deadline)
        code = await asyncio.to_thread(run.wait, 180)
        assert code in (0, 1), (tmp / "run.log").read_text()
        await until(lambda: early.closed.is_set() and late.closed.is_set(), time.monotonic() + 30,
                    "the viewer to close the connections after the run")  # fmt: skip
        state = shot = None
        if browser is not None:
            while not await browser.eval("window.turnpath.end !== null"):
                if time.monotonic() > deadline:
                    raise AssertionError("the page never showed the run's end")
                await asyncio.sleep(0.1)
            state = await browser.eval(
                "JSON.stringify({end: window.turnpath.end, plans: window.turnpath.plans, poses:"
                " window.turnpath.poses, trails: window.turnpath.trails, text: document.body.innerText})"
            )
            shot = base64.b64decode((await browser.call("Page.captureScreenshot", format="png"))["data"])
            (tmp / "page.png").write_bytes(shot)
    finally:
        if browser is not None:
            browser.close()
        stop_all(procs)
    return LiveRun(
        summary=json.loads((tmp / "run.json").read_text()),
        prefix=prefix,
        early=early,
        late=late,
        foreign_origin_status=foreign,
        page_state=json.loads(state) if state else None,
        screenshot=shot,
        view_log=(tmp / "logs" / "viewer.log").read_text(),
    )


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> LiveRun:
    return asyncio.run(_drive(tmp_path_factory.mktemp("view")))


def test_a_client_connected_before_the_clock_gets_everything_to_the_last_tick(live: LiveRun) -> None:
    c, p = live.early, live.prefix
    assert live.summary["outcome"] == "reached"
    assert c.ws.subprotocol == "foxglove.websocket.v1"
    # ground truth is published reliably and blocking (the clock may be dropped by Zenoh: protocol.md)
    ticks = [json.loads(b)["tick"] for b in c.got[f"{p}/robot/ground_truth"]]
    assert ticks == list(range(ticks[0], ticks[-1] + 1)) and ticks[0] == 0, ticks[:5]  # none missed
    assert ticks[-1] >= live.summary["ticks"]  # to the last tick of the drive
    assert len(c.got[f"{p}/run/end"]) == 1 and len(c.got["/page/end"]) == 1
    for topic in ("/world", "/goals", "/robot/plan", "/page/world", "/page/robots", "/page/plan/robot"):
        assert len(c.got.get(topic, [])) >= 1, topic
    assert not [s for s in c.status if s["level"] > 0], c.status  # no "Unknown channel ID", no drops
    assert c.times and c.times == sorted(c.times)
    end = c.json("/page/end")[0]
    assert end["outcome"] == live.summary["outcome"] and end["truth_sha256"] == live.summary["truth_sha256"]


def test_a_late_client_gets_the_latched_topics_once_and_the_others_get_nothing_again(live: LiveRun) -> None:
    early, late, p = live.early, live.late, live.prefix
    assert late.ws.subprotocol == "foxglove.sdk.v1"
    for topic in ("/world", "/goals", "/robot/plan", f"{p}/sim/srv/world", f"{p}/run/info", f"{p}/robot/path",
                  "/page/world", "/page/robots", "/page/plan/robot"):  # fmt: skip
        assert len(late.got.get(topic, [])) == 1, topic
        assert late.got[topic][-1] == early.got[topic][-1], topic
    assert len(early.got["/world"]) == 1 and len(early.got["/goals"]) == 1  # no re-send to the first
    assert len(early.got["/robot/plan"]) == len(early.got[f"{p}/robot/path"])
    assert len(late.got[f"{p}/run/end"]) == 1  # and the rest of the run to its end


def test_the_ros_channels_decode_with_an_independent_reader_and_stamps_never_go_back(live: LiveRun) -> None:
    c = live.early
    odo = c.decoded("/robot/odom")
    assert odo[0].header.frame_id == "robot/odom" and odo[0].child_frame_id == "robot/base_link"
    assert {m.ns for m in c.decoded("/world")[0].markers} >= {"walls", "danger_circles", "obstacle_outlines"}
    assert len(c.decoded("/robot/scan")[-1].ranges) > 10
    for topic in sorted(t for t in c.got if c.topic_channel(t)["encoding"] == "cdr"):
        msgs = c.decoded(topic)
        if not hasattr(msgs[0], "header"):
            continue
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]
        assert stamps == sorted(stamps), topic


def test_a_foreign_origin_is_refused(live: LiveRun) -> None:
    assert live.foreign_origin_status == 403


def test_the_page_draws_the_run_in_chromium(live: LiveRun) -> None:
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium): no headless browser")
    assert "http://127.0.0.1:" in live.view_log
    state, shot = live.page_state, live.screenshot
    assert state is not None and shot is not None
    assert state["end"]["outcome"] == "reached" and "REACHED" in state["text"]
    assert len(state["plans"]["robot"]) >= 2 and len(state["trails"]["robot"]) > 5
    assert count_colour(shot, PLAN_RGB) > 100  # the plan is drawn
    assert count_colour(shot, TRAIL_RGB) > 50  # and the driven trail
    assert count_colour(shot, ROBOT_RGB) > 10  # and the robot
