#!/usr/bin/env python3
"""simulate(): the closed loop in one process, no network, on every paper scenario.

One row per scenario: sim time of the drive, wall time of the whole call (planning, engine
start-up, drive, summary) and of the drive alone, the call's CPU time (``time.process_time``: on
a shared machine steadier than the wall clock), and the real-time factors. The issue's target:
at least 100x real time on the paper world on a 2-core machine.

    python bench/simulate.py [--repeat 3] [SCENARIO ...]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from _machine import machine_line  # bench/_machine.py (the script folder is on sys.path)

from turnpath_hil.inprocess import simulate
from turnpath_hil.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    files = args.scenarios or sorted((REPO / "scenarios" / "paper").glob("fig*.yaml"))
    print(f"# {machine_line()}")
    print(
        f"{'scenario':<14} {'outcome':<9} {'sim s':>7} {'call s':>7} {'drive s':>8}"
        f" {'cpu s':>7} {'x call':>7} {'x drive':>8} {'x cpu':>7}"
    )
    ratios, drive_ratios, total_wall, total_sim, total_cpu = [], [], 0.0, 0.0, 0.0
    for path in files:
        sc = load_scenario(path)
        walls, drives, cpus = [], [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            s = simulate(sc)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            drives.append(s.drive_wall_s)
        wall, drive, cpu = statistics.median(walls), statistics.median(drives), statistics.median(cpus)
        total_wall += wall
        total_cpu += cpu
        total_sim += s.sim_time_s
        ratios.append(s.sim_time_s / wall)
        drive_ratios.append(s.sim_time_s / drive)
        print(
            f"{sc.name[:14]:<14} {s.outcome:<9} {s.sim_time_s:>7.2f} {wall:>7.3f} {drive:>8.3f}"
            f" {cpu:>7.3f} {s.sim_time_s / wall:>7.1f} {s.sim_time_s / drive:>8.1f}"
            f" {s.sim_time_s / cpu:>7.1f}"
        )
    print(
        f"all {len(files)}: {total_sim:.1f} s of sim time in {total_wall:.2f} s wall"
        f" ({total_sim / total_wall:.1f}x; median per scenario {statistics.median(ratios):.1f}x call,"
        f" {statistics.median(drive_ratios):.1f}x drive);"
        f" {60 * len(files) / total_wall:.0f} scenarios per minute;"
        f" CPU {total_cpu:.2f} s ({total_sim / total_cpu:.1f}x)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
