#!/usr/bin/env python3
"""Several-robot runs: ``turnpath_hil.launch`` (the processes of ``run``, lockstep) per scenario.

Prints one row per run: robots, which of them outside controllers drive
(``examples/external_controller.py``, one process each), the outcome, the wall time of the whole
run (processes started and stopped included), the longest drive in sim time, and the closest
approach of two robot centres over the run's ground truth (``P/*/ground_truth``) against 2R.

    python bench/fleet_runs.py [SCENARIO[:OUTSIDE,OUTSIDE...] ...]

e.g. ``python bench/fleet_runs.py scenarios/fleet/fleet_8.yaml:f02,f05,f07``; without arguments the
shipped rows of docs/scenarios.md, "Fleets" and "Coordination".
"""

from __future__ import annotations

import argparse
import itertools
import math
import socket
import subprocess
import sys
import threading
import uuid
from collections import defaultdict
from pathlib import Path

from _machine import machine_line  # bench/_machine.py (the script folder is on sys.path)

import turnpath_hil as th
from turnpath_hil.bus import BusConfig, decode, open_session
from turnpath_hil.bus.messages import GroundTruth

REPO = Path(__file__).resolve().parent.parent
FLEET = REPO / "scenarios" / "fleet"
DEFAULT = [
    f"{FLEET / 'four_lanes.yaml'}",
    f"{FLEET / 'fleet_8.yaml'}",
    f"{FLEET / 'fleet_8.yaml'}:f02,f05,f07",
    f"{FLEET / 'fleet_16.yaml'}",
    f"{FLEET / 'fleet_16.yaml'}:f01,f04,f08,f11,f16",
    f"{FLEET / 'crossing.yaml'}",
    f"{FLEET / 'crossing.yaml'}:r1",
    f"{FLEET / 'crossing.yaml'}:r3",
]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one(path: Path, outside: tuple[str, ...]) -> tuple[th.RunSummary, float, float]:
    """The summary, the closest approach of two robots [m] and 2R [m] of one run."""
    sc = th.load_scenario(path)
    names = [r.name for r in sc.robots]
    poses: dict[int, dict[str, tuple[float, float]]] = defaultdict(dict)
    lock = threading.Lock()

    def on_truth(key: str, payload: bytes) -> None:
        truth = decode(GroundTruth, payload)
        with lock:
            poses[truth.tick][key.split("/")[-2]] = (truth.x, truth.y)

    prefix = f"b{uuid.uuid4().hex[:8]}"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        with th.launch(sc, port=_free_port(), prefix=prefix, external_controllers=outside,
                       start_timeout_s=120.0, wall_timeout_s=600.0) as run:  # fmt: skip
            run.ready(120.0)
            with open_session(BusConfig(connect=(run.endpoint,), connect_timeout_s=30.0)) as session:
                sub = session.declare_subscriber(
                    f"{prefix}/*/ground_truth", lambda s: on_truth(str(s.key_expr), s.payload.to_bytes())
                )
                for name in outside:
                    procs.append(subprocess.Popen(
                        [sys.executable, str(REPO / "examples" / "external_controller.py"),
                         "--connect", run.endpoint, "--prefix", prefix, "--robot", name],
                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                    ))  # fmt: skip
                summary = run.wait(600.0)
                sub.undeclare()
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(10)
    complete = [p for p in poses.values() if len(p) == len(names)]
    closest = min(
        (math.dist(p[a], p[b]) for p in complete for a, b in itertools.combinations(names, 2)),
        default=math.nan,
    )
    return summary, closest, 2 * sc.safety_radius


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", help="SCENARIO or SCENARIO:OUTSIDE,OUTSIDE")
    args = ap.parse_args()
    print(f"# machine: {machine_line()}")
    print(f"# command: python bench/fleet_runs.py {' '.join(args.runs)}".rstrip())
    head = ("scenario", "robots", "outside", "outcome", "wall_s", "longest_drive_sim_s", "closest_m", "2R_m")
    print(" | ".join(head))
    for item in args.runs or DEFAULT:
        file, _, rest = item.partition(":")
        outside = tuple(n for n in rest.split(",") if n)
        summary, closest, two_r = one(Path(file), outside)
        print(" | ".join((
            summary.scenario, str(len(summary.robots)), ",".join(outside) or "-", summary.outcome,
            f"{summary.wall_time_s:.1f}", f"{max(r.drive_sim_s for r in summary.robots):.1f}",
            f"{closest:.3f}", f"{two_r:.2f}",
        )), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
