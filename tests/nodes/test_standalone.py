"""The standalone set-up of README: sim, planner and controller started by hand, a goal sent with
`turnpath-hil goal`; real processes on loopback Zenoh, no launcher."""

from __future__ import annotations

import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest

from tests.conftest import SCENARIOS, free_port
from turnpath_hil.bus import BusConfig, Keys, open_session
from turnpath_hil.bus import decode as decode_path
from turnpath_hil.bus.codec import RejectCounter
from turnpath_hil.bus.messages import ControllerStatus, PathMessage
from turnpath_hil.nodes.common import wait_for_liveliness

pytestmark = pytest.mark.slow
FIG9A = SCENARIOS / "paper" / "fig9a.yaml"


def cli(*args: str, log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "turnpath_hil.cli", *args],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=out,
        )


def test_sim_planner_controller_by_hand_and_a_goal_from_the_command_line(tmp_path: Path) -> None:
    endpoint, prefix = f"tcp/127.0.0.1:{free_port()}", f"t{uuid.uuid4().hex[:8]}"
    keys = Keys(prefix)
    bus = ["--prefix", prefix]
    procs = [
        cli("sim", str(FIG9A), "--listen", endpoint, *bus, log=tmp_path / "sim.log"),
        cli("planner", "--connect", endpoint, *bus, log=tmp_path / "planner.log"),
        cli("controller", "--connect", endpoint, *bus, log=tmp_path / "controller.log"),
    ]
    try:
        with open_session(BusConfig(connect=(endpoint,), connect_timeout_s=60.0)) as session:
            for key in (keys.alive_sim, keys.alive_planner, keys.alive_controller):
                assert wait_for_liveliness(session, key, 60.0), key
            done = threading.Event()
            decode = RejectCounter("test").decoder(ControllerStatus, keys.controller_status)

            def on_status(sample) -> None:  # type: ignore[no-untyped-def]
                status = decode(sample.payload.to_bytes())
                if status is not None and status.mode == "done":
                    done.set()

            sub = session.declare_subscriber(keys.controller_status, on_status)
            sent = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "turnpath_hil.cli",
                    "goal",
                    "1.5",
                    "2.5",
                    "--connect",
                    endpoint,
                    *bus,
                    "--json",
                ],
                capture_output=True,
                text=True,
                timeout=60,
                stdin=subprocess.DEVNULL,
            )
            assert sent.returncode == 0, sent.stderr
            path = decode_path(PathMessage, sent.stdout.strip())  # strictly, as any peer would
            assert path.status == "ok" and path.goal == (1.5, 2.5) and path.length > 0
            assert done.wait(120.0), "the controller never reported done"  # hang guard, not a timing claim
            sub.undeclare()
        refused = subprocess.run(
            [sys.executable, "-m", "turnpath_hil.cli", "goal", "0.05", "0.05", "--connect", endpoint, *bus],
            capture_output=True,
            text=True,
            timeout=60,
            stdin=subprocess.DEVNULL,
        )
        assert refused.returncode == 1 and refused.stdout.startswith("no path (goal_blocked)"), refused
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
