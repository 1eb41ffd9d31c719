"""`turnpath-hil view` during a real closed loop (sim, planner, controller as processes), read by a
plain WebSocket client (`websockets`) that speaks the Foxglove WebSocket protocol itself:
subscribe, then decode the binary message frames' CDR with mcap_ros2's decoder (not ours)."""

from __future__ import annotations

import asyncio
import json
import math
import re
import struct
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SCENARIOS, free_port
from tests.record.test_record_run import cli, stop_all

websockets = pytest.importorskip("websockets")
pytest.importorskip("mcap_ros2")
pytest.importorskip("foxglove")

pytestmark = pytest.mark.slow
FIG9A = SCENARIOS / "paper" / "fig9a.yaml"
SUBPROTOCOL = (
    "foxglove.sdk.v1"  # foxglove-sdk servers accept only this name (same protocol as foxglove.websocket.v1)
)
MESSAGE_DATA, TIME = 0x01, 0x02


def decoder_for(channel: dict[str, Any]) -> Any:
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                    data=channel["schema"].encode())  # fmt: skip
    return DecoderFactory().decoder_for(channel["encoding"], schema)


async def watch(url: str, topics: set[str], until: Any, deadline_s: float) -> dict[str, list[Any]]:
    """Connect (retrying until the server is up), subscribe to ``topics``, decode what comes until
    ``until(got)`` holds or the deadline; returns the decoded messages per topic (and ``"time"``)."""
    deadline = time.monotonic() + deadline_s
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)  # polling a port that is not open yet, not synchronisation
    got: dict[str, list[Any]] = {t: [] for t in topics} | {"time": []}
    subs: dict[int, tuple[str, Any, int]] = {}
    async with ws:
        while not until(got):
            frame = await asyncio.wait_for(ws.recv(), timeout=max(deadline - time.monotonic(), 0.01))
            if isinstance(frame, str):
                msg = json.loads(frame)
                unknown = re.fullmatch(r"Unknown channel ID: (\d+)", msg.get("message", ""))
                if msg["op"] == "status" and unknown:
                    # foxglove-sdk may answer a subscribe sent at once after an advertise so (a race
                    # inside the server): asking again is all a client can do
                    again = [
                        {"id": i, "channelId": c} for i, (_, _, c) in subs.items() if c == int(unknown[1])
                    ]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": again}))
                elif msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        if ch["topic"] in topics and ch["encoding"] == "cdr":
                            sub_id = len(subs) + 1
                            subs[sub_id] = (ch["topic"], decoder_for(ch), ch["id"])
                            new.append({"id": sub_id, "channelId": ch["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif frame[0] == MESSAGE_DATA:
                sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                topic, decode, _ = subs[sub_id]
                got[topic].append(decode(frame[13:]))
            elif frame[0] == TIME:
                got["time"].append(struct.unpack_from("<Q", frame, 1)[0])
    return got


def test_view_serves_the_closed_loop_live_to_a_websocket_client(tmp_path: Path) -> None:
    port, ws_port, prefix = free_port(), free_port(), f"t{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    bus = ["--prefix", prefix]
    procs = [
        cli("sim", str(FIG9A), "--listen", endpoint, *bus, log=tmp_path / "sim.log"),
        cli("planner", "--connect", endpoint, *bus, log=tmp_path / "planner.log"),
        cli("controller", "--connect", endpoint, *bus, log=tmp_path / "controller.log"),
        cli("view", "--port", str(ws_port), "--connect", endpoint, *bus, log=tmp_path / "view.log"),
    ]
    try:
        goal = subprocess.Popen(
            [sys.executable, "-m", "turnpath_hil.cli", "goal", "1.5", "2.5", "--connect", endpoint, *bus,
             "--timeout", "60"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        procs.append(goal)
        start = (0.5, 0.5)

        def moved(got: dict[str, list[Any]]) -> bool:
            odo = got["/robot/odom"]
            if not (got["/world"] and got["/robot/scan"] and got["/tf"] and odo):
                return False
            p = odo[-1].pose.pose.position
            return math.hypot(p.x - start[0], p.y - start[1]) > 0.3

        topics = {"/world", "/robot/odom", "/robot/scan", "/tf"}
        got = asyncio.run(watch(f"ws://127.0.0.1:{ws_port}", topics, moved, deadline_s=120.0))
        assert goal.wait(60) == 0
    finally:
        stop_all(procs)
    world = got["/world"][0]
    assert {m.ns for m in world.markers} >= {"walls", "danger_circles", "obstacle_outlines"}
    odo = got["/robot/odom"]
    assert odo[0].header.frame_id == "robot/odom" and odo[0].child_frame_id == "robot/base_link"
    stamps = [o.header.stamp.sec + o.header.stamp.nanosec * 1e-9 for o in odo]
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    scan = got["/robot/scan"][-1]
    assert len(scan.ranges) > 10 and scan.range_max > 0
    assert got["time"] and got["time"] == sorted(got["time"])  # sim time broadcast to the client
    assert "ws://127.0.0.1:" in (tmp_path / "view.log").read_text()
