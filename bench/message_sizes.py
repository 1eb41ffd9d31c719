#!/usr/bin/env python3
"""The largest message of each type a controller reads or sends, and Zenoh's framing around it.

The table behind docs/protocol.md, "Embedded clients". For every shipped scenario
(``scenarios/paper``, ``scenarios/families``) and a generated 20-bar slalom (a path of over 200
segments), it plans every robot's path as ``run`` does and measures the encoded bytes of the whole
path, of its parts and of each robot's description; for the fixed-shape messages (odometry, wheel
and twist commands, the controller's status) it gives the bound the field rules allow (every
float at its longest, 24 characters, every integer 2^53, every string at its longest).

``--wire`` also measures Zenoh's framing on loopback: a TCP relay between a client session and a
peer counts the bytes the client receives for one message with a key of the form a run uses and
with the longest prefix and robot names allowed, so overhead = bytes on the wire - payload. The
wire count holds the transport frame too, so it bounds what zenoh-pico's defragmentation buffer
(``Z_FRAG_MAX_SIZE``, 4096 by default) must hold.

    python bench/message_sizes.py [--wire]
"""

from __future__ import annotations

import argparse
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

from _machine import machine_line  # bench/_machine.py (the script folder is on sys.path)

from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.convert import path_message
from turnpath_hil.bus.messages import (
    ControllerStatus,
    Odometry,
    RobotDescription,
    RobotUrdf,
    TwistCommand,
    WheelCommand,
)
from turnpath_hil.bus.paging import path_parts
from turnpath_hil.limits import CONSTRAINED_MESSAGE_BYTES, MAX_INT, MAX_NAME_CHARS, PATH_PART_BYTES
from turnpath_hil.planner import plan_path
from turnpath_hil.scenario import load_scenario
from turnpath_hil.scenegen import slalom, write_scenario

REPO = Path(__file__).resolve().parents[1]
LONGEST_FLOAT = -2.2250738585072014e-308  # repr is 24 characters, the most a float takes
SEQ = 1_797_069_600_250_000  # a microsecond time, as the planner's seq in 2026


def scenario_files(tmp: Path) -> list[Path]:
    files = sorted((REPO / "scenarios" / "paper").glob("*.yaml"))
    files += sorted((REPO / "scenarios" / "families").glob("*.yaml"))
    return [*files, write_scenario(tmp / "slalom-20.yaml", slalom(20, name="slalom-20"))]


def measured(files: list[Path]) -> dict[str, tuple[int, str]]:
    """Largest encoded size per message kind over the scenarios' robots: (bytes, where)."""
    best: dict[str, tuple[int, str]] = {}

    def keep(kind: str, size: int, where: str) -> None:
        if size > best.get(kind, (-1, ""))[0]:
            best[kind] = (size, where)

    most_segments = (0, "")
    for f in files:
        sc = load_scenario(f)
        for robot in sc.robots:
            m = robot.model
            desc = RobotDescription(
                name=robot.name,
                wheel_radius_m=m.wheel_radius_m,
                wheel_separation_m=m.wheel_separation_m,
                max_wheel_speed_rad_s=m.max_wheel_speed_rad_s,
                max_wheel_accel_rad_s2=75.0,
                max_wheel_torque_nm=m.max_wheel_torque_nm,
                footprint_radius_m=m.footprint_radius_m,
                control_hz=50,
            )
            keep("RobotDescription", len(encode(desc)), f.name)
            urdf = RobotUrdf(name=robot.name, urdf=m.urdf_path.read_text(encoding="utf-8"))
            keep("RobotUrdf (not for controllers)", len(encode(urdf)), f.name)
            if robot.goal is None:
                continue
            start = (robot.start.x, robot.start.y)
            msg = path_message(
                plan_path(sc.world, start, robot.goal, sc.safety_radius),
                seq=SEQ,
                goal_seq=1,
                start=start,
                goal=robot.goal,
                safety_radius=sc.safety_radius,
            )
            parts = path_parts(msg)
            keep("PathMessage (whole, not for controllers)", len(encode(msg)), f.name)
            keep("PathPart", max(len(encode(p)) for p in parts), f.name)
            most_segments = max(most_segments, (len(msg.segments), f"{f.name}: {len(parts)} parts"))
    best["(most segments)"] = most_segments
    return best


def bounds() -> dict[str, int]:
    """Largest encoding the field rules allow for the fixed-shape messages."""
    x, big = LONGEST_FLOAT, MAX_INT
    name = "n" * MAX_NAME_CHARS
    return {
        "RobotDescription": len(encode(RobotDescription(name, x, x, x, x, x, x, big))),
        "Odometry": len(encode(Odometry(big, x, x, x, x, x, x, x, x))),
        "WheelCommand": len(encode(WheelCommand(big, x, x))),
        "TwistCommand": len(encode(TwistCommand(big, x, x))),
        "ControllerStatus (no counters)": len(encode(ControllerStatus(big, "align", 2**31, x, x, x, big))),
    }


# ---- framing on the wire -------------------------------------------------------------------------


class Relay:
    """A loopback TCP relay counting the bytes it forwards towards the client."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.to_client = 0
        self._lock = threading.Lock()
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        client, _ = self.server.accept()
        upstream = socket.create_connection(("127.0.0.1", self.target_port))
        threading.Thread(target=self._pump, args=(client, upstream, False), daemon=True).start()
        threading.Thread(target=self._pump, args=(upstream, client, True), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, count: bool) -> None:
        while data := src.recv(65536):
            if count:
                with self._lock:
                    self.to_client += len(data)
            dst.sendall(data)

    def count(self) -> int:
        with self._lock:
            return self.to_client


def wire_overhead(prefix: str, robot: str, size: int = 1000, trials: int = 5) -> tuple[int, int]:
    """(push overhead, query reply overhead) in bytes for a ``size``-byte payload on
    ``prefix/robot/path/part/0``: the fewest bytes over ``trials`` minus the payload."""
    import zenoh

    from turnpath_hil.bus import BusConfig, open_session

    free = socket.create_server(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    key = f"{prefix}/{robot}/path/part/0"
    payload = b"x" * size
    with open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",))) as peer:
        relay = Relay(port)
        queryable = peer.declare_queryable(key, lambda q: (q.reply(key, payload), q.drop()))
        with open_session(BusConfig(connect=(f"tcp/127.0.0.1:{relay.port}",))) as client:
            got = threading.Event()
            sub = client.declare_subscriber(f"{prefix}/{robot}/path/part/*", lambda s: got.set())
            pub = peer.declare_publisher(key, express=True)
            time.sleep(0.5)  # the declarations settle (a bench, not a test: no assertion on time)
            push, reply = [], []
            for _ in range(trials):
                got.clear()
                before = relay.count()
                pub.put(payload)
                got.wait(2.0)
                time.sleep(0.05)
                push.append(relay.count() - before - size)
                before = relay.count()
                list(client.get(key, timeout=2.0, consolidation=zenoh.ConsolidationMode.NONE))
                time.sleep(0.05)
                reply.append(relay.count() - before - size)
            sub.undeclare()
            queryable.undeclare()
    return min(push), min(reply)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wire", action="store_true", help="also measure Zenoh's framing on loopback")
    args = ap.parse_args()
    print(f"# {machine_line()}")
    with tempfile.TemporaryDirectory() as tmp:
        files = scenario_files(Path(tmp))
        best = measured(files)
    print(f"# {len(files)} scenario files: scenarios/paper, scenarios/families, a 20-bar slalom")
    print(f"{'message':44} {'largest [B]':>12}  where")
    for kind, (size, where) in best.items():
        print(f"{kind:44} {size:>12}  {where}")
    print(f"\n{'message (bound from the field rules)':44} {'bound [B]':>12}")
    for kind, size in bounds().items():
        print(f"{kind:44} {size:>12}")
    print(f"{'PathPart (packed by the planner)':44} {PATH_PART_BYTES:>12}")
    print(
        f"{'any message a controller reads or sends':44} {CONSTRAINED_MESSAGE_BYTES:>12}  (decoders' limit)"
    )
    if args.wire:
        print(f"\n{'key':44} {'push [B]':>9} {'reply [B]':>9}  (framing bytes beyond the payload)")
        for prefix, robot in (("turnpath-3f9a0c1d", "robot"), ("p" * MAX_NAME_CHARS, "r" * MAX_NAME_CHARS)):
            push, reply = wire_overhead(prefix, robot)
            shown = (
                f"{prefix[:20]}.../{robot[:8]}.../path/part/0"
                if len(prefix) > 20
                else f"{prefix}/{robot}/path/part/0"
            )
            print(f"{shown:44} {push:>9} {reply:>9}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
