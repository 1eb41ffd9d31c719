#!/usr/bin/env python3
"""Closed-loop benchmark: `turnpath-hil run` on every paper scenario, three real processes, lockstep.

Prints one row per scenario: planned vs driven length, max cross-track error and goal error from
the simulator's ground truth, sim time, wall time of the whole run (process start-up included)
and of the drive alone (goal sent to goal reached), and the speed-up over real time of the drive.

    python bench/closed_loop.py [--speed 0.25] [SCENARIO ...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import uuid
from pathlib import Path

from _machine import machine_line  # bench/_machine.py (the script folder is on sys.path)

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", type=Path)
    ap.add_argument("--speed", type=float, default=0.25)
    ap.add_argument("--realtime", action="store_true")
    args = ap.parse_args()
    scenarios = args.scenarios or sorted((REPO / "scenarios" / "paper").glob("fig*.yaml"))
    print(f"# machine: {machine_line()}")
    realtime = " --realtime" if args.realtime else ""
    print(f"# command: python bench/closed_loop.py --speed {args.speed}{realtime}")
    head = (
        "scenario",
        "reached",
        "planned_m",
        "driven_m",
        "max_xtrack_m",
        "goal_err_m",
        "min_clear_m",
        "sim_s",
        "wall_s",
        "drive_wall_s",
        "speedup_x",
    )
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    speedups = []
    for sc in scenarios:
        cmd = [
            sys.executable,
            "-m",
            "turnpath_hil.cli",
            "run",
            str(sc),
            "--json",
            "--quiet",
            "--speed",
            str(args.speed),
            "--prefix",
            f"b{uuid.uuid4().hex[:8]}",
        ]
        if args.realtime:
            cmd.append("--realtime")
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600)
        try:
            s = json.loads(done.stdout)
        except json.JSONDecodeError:
            print(f"| {sc.stem} | ERROR | {done.stderr.strip()[-200:]} |")
            continue
        speedup = s["drive_sim_s"] / s["drive_wall_s"] if s["drive_wall_s"] > 0 else float("nan")
        speedups.append(speedup)
        row = (
            sc.stem,
            "yes" if s["reached"] else s["outcome"],
            f"{s['planned_length_m']:.3f}",
            f"{s['driven_length_m']:.3f}",
            f"{s['max_cross_track_m']:.4f}",
            f"{s['goal_error_m']:.4f}",
            f"{s['min_clearance_m']:.3f}",
            f"{s['sim_time_s']:.2f}",
            f"{s['wall_time_s']:.2f}",
            f"{s['drive_wall_s']:.2f}",
            f"{speedup:.1f}",
        )
        print("| " + " | ".join(row) + " |", flush=True)
    if speedups:
        print(f"\nmedian speed-up over real time (drive): {statistics.median(speedups):.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
