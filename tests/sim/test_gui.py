"""`sim --gui` under Xvfb (Debian's `xvfb`): a real closed loop with the PyBullet window open,
then the X framebuffer (Xvfb's `-fbdir` XWD file) checked for what the window draws."""

from __future__ import annotations

import json
import math
import os
import shutil
import struct
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest
import zenoh

from tests.conftest import SCENARIOS, free_port
from tests.record.test_record_run import cli, stop_all
from turnpath_hil.bus import BusConfig, Keys, open_session

pytestmark = pytest.mark.slow
XVFB = shutil.which("Xvfb")
DANGER_RGB, TRAIL_RGB, PLAN_RGB = (255, 115, 25), (0, 178, 64), (25, 77, 255)  # sim/gui.py's colours


def xwd_pixels(data: bytes) -> tuple[int, int, list[tuple[int, int, int]]]:
    """(width, height, RGB pixels) of Xvfb's 32-bit TrueColor XWD screen dump."""
    h = struct.unpack(">25I", data[:100])
    header_size, width, height, byte_order, bpp, bpl, ncolors = h[0], h[4], h[5], h[7], h[11], h[12], h[19]
    assert bpp == 32, bpp
    off = header_size + ncolors * 12
    px = []
    for y in range(height):
        row = data[off + y * bpl : off + y * bpl + width * 4]
        for x in range(width):
            b0, b1, b2, b3 = row[4 * x : 4 * x + 4]
            px.append((b2, b1, b0) if byte_order == 0 else (b1, b2, b3))
    return width, height, px


def x_accepts(display: str, timeout_s: float = 10.0) -> bool:
    """Whether an X client can open ``display`` (libX11's XOpenDisplay, as PyBullet's window does),
    tried until ``timeout_s``: the window's own attempt is made once, and fails the run if early."""
    import ctypes
    import ctypes.util
    import time

    name = ctypes.util.find_library("X11")
    if name is None:
        return True  # no libX11 to ask here; PyBullet loads its own and says so in its log
    x11 = ctypes.CDLL(name)
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    deadline = time.monotonic() + timeout_s
    while True:
        handle = x11.XOpenDisplay(display.encode())
        if handle:
            x11.XCloseDisplay(handle)
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)


def near(a: tuple[int, int, int], b: tuple[int, int, int], tol: int = 30) -> bool:
    return all(abs(a[i] - b[i]) <= tol for i in range(3))


@pytest.mark.soak  # about 20 s (Xvfb, a software-rendered window): in the soak command, which CI runs too
@pytest.mark.skipif(XVFB is None, reason="Debian's xvfb is not installed (apt-get install xvfb): no X server")
def test_the_gui_frames_the_world_and_draws_danger_circles_plan_and_trail(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fb = tmp_path / "fb"
    fb.mkdir()
    read, write = os.pipe()
    with (tmp_path / "xvfb.log").open("wb") as xvfb_log:
        xvfb = subprocess.Popen(
            [XVFB or "Xvfb", "-displayfd", str(write), "-screen", "0", "1024x768x24", "-fbdir", str(fb),
             "-nolisten", "tcp"],
            pass_fds=(write,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=xvfb_log,
        )  # fmt: skip
    os.close(write)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        # Xvfb writes its display number once it is up, then a newline in a write of its own: the
        # pipe stays open until that came (closed before it, Xvfb dies on "cannot write display").
        said = b""
        while not said.endswith(b"\n"):
            chunk = os.read(read, 64)
            if not chunk:
                break
            said += chunk
        os.close(read)
        display = said.decode().strip()
        assert display, "Xvfb did not start: " + (tmp_path / "xvfb.log").read_text()[-2000:]
        assert x_accepts(f":{display}"), (tmp_path / "xvfb.log").read_text()[-2000:]
        port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
        endpoint, bus = f"tcp/127.0.0.1:{port}", ["--prefix", prefix]
        monkeypatch.setenv("DISPLAY", f":{display}")
        fig9a = str(SCENARIOS / "paper" / "fig9a.yaml")
        procs.append(cli("sim", fig9a, "--gui", "--listen", endpoint, *bus, log=tmp_path / "sim.log"))
        procs.append(cli("planner", "--connect", endpoint, *bus, log=tmp_path / "planner.log"))
        procs.append(cli("controller", "--connect", endpoint, *bus, log=tmp_path / "controller.log"))
        goal = subprocess.run(
            [sys.executable, "-m", "turnpath_hil.cli", "goal", "1.5", "2.5", "--connect", endpoint, *bus,
             "--timeout", "120"],
            stdin=subprocess.DEVNULL, capture_output=True, timeout=180,
        )  # fmt: skip
        assert goal.returncode == 0, (tmp_path / "sim.log").read_text()[-2000:]
        moved = threading.Event()

        def on_truth(sample: zenoh.Sample) -> None:
            g = json.loads(sample.payload.to_bytes())
            if math.hypot(g["x"] - 0.5, g["y"] - 0.5) > 1.5:  # well on its way from the start
                moved.set()

        with open_session(BusConfig(connect=(endpoint,), connect_timeout_s=30.0)) as session:
            sub = session.declare_subscriber(Keys(prefix).ground_truth, on_truth)
            assert moved.wait(120), "the robot never drove 1.5 m from its start"
            sub.undeclare()
        shot = (fb / "Xvfb_screen0").read_bytes()
        (tmp_path / "screen.xwd").write_bytes(shot)  # Xvfb removes its file when it exits
        width, height, px = xwd_pixels(shot)
    finally:
        stop_all(procs)
        xvfb.terminate()
        xvfb.wait(10)
    danger = [i % width for i, c in enumerate(px) if near(c, DANGER_RGB)]
    trail = [c for c in px if near(c, TRAIL_RGB)]
    plan = [c for c in px if near(c, PLAN_RGB)]
    assert len(danger) > 200 and len(trail) > 20 and len(plan) > 50, (len(danger), len(trail), len(plan))
    # framed: the danger circles, spread over the whole world, span most of the window's width
    assert max(danger) - min(danger) > 0.3 * width
    # no panels: the left third is not PyBullet's grey side panel
    left = [px[y * width + x] for y in range(100, height - 100, 10) for x in range(5, 200, 10)]
    panel = [c for c in left if near(c, (228, 228, 228), 12) or near(c, (240, 240, 240), 8)]
    assert len(panel) < 0.5 * len(left)
