#!/usr/bin/env python3
"""Sweep benchmark: the 12 paper scenarios as 12 fresh `turnpath-hil run`s one after another, vs
`turnpath-hil sweep --fresh --jobs 2` (fresh process runs, two at a time), vs `sweep` and
`sweep --jobs 2` (warm workers: processes started once per worker, `load` between scenarios), vs
`sweep --in-process` (simulate(), no network) with --jobs 1 and 2. Wall time of each whole
command, as a user waits for it (interpreter start-up included), scenarios per minute, and the CPU
time of the command and every process it waited for (steadier than wall time on a shared machine).

    python bench/sweep.py [--rounds 1] [--only run,fresh2,warm,warm2,inproc,inproc2] [DIR_OR_SCENARIO ...]

Every variant must pass every scenario (exit 0), else the row says so.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time
from pathlib import Path

from _machine import machine_line  # bench/_machine.py (the script folder is on sys.path)

REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "turnpath_hil.cli"]


def _children_cpu_s() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def timed(argv: list[str]) -> tuple[float, float, int]:
    """Wall time, CPU time (user + system of the command and every process it waited for) and exit code."""
    t0, c0 = time.monotonic(), _children_cpu_s()
    done = subprocess.run(argv, cwd=REPO, stdin=subprocess.DEVNULL, capture_output=True, timeout=1800)
    return time.monotonic() - t0, _children_cpu_s() - c0, done.returncode


def fresh_runs(files: list[Path]) -> tuple[float, float, int]:
    total, cpu, worst = 0.0, 0.0, 0
    for f in files:
        wall, used, code = timed([*CLI, "run", str(f), "--json", "--quiet"])
        total, cpu, worst = total + wall, cpu + used, max(worst, code)
    return total, cpu, worst


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", type=Path)
    ap.add_argument("--rounds", type=int, default=1, help="repeat every variant; the table shows the best")
    ap.add_argument("--only", default="run,fresh2,warm,warm2,inproc,inproc2")
    args = ap.parse_args()
    paths = args.paths or [REPO / "scenarios" / "paper"]
    files = sorted(f for p in paths for f in (sorted(p.rglob("*.yaml")) if p.is_dir() else [p]))
    names = [str(p) for p in paths]
    variants = {
        "run": (f"{len(files)} x turnpath-hil run", lambda: fresh_runs(files)),
        "fresh2": (
            "turnpath-hil sweep --fresh --jobs 2",
            lambda: timed([*CLI, "sweep", *names, "--fresh", "--jobs", "2"]),
        ),
        "warm": ("turnpath-hil sweep (1 warm worker)", lambda: timed([*CLI, "sweep", *names])),
        "warm2": (
            "turnpath-hil sweep --jobs 2 (2 warm workers)",
            lambda: timed([*CLI, "sweep", *names, "--jobs", "2"]),
        ),
        "inproc": ("turnpath-hil sweep --in-process", lambda: timed([*CLI, "sweep", *names, "--in-process"])),
        "inproc2": (
            "turnpath-hil sweep --in-process --jobs 2",
            lambda: timed([*CLI, "sweep", *names, "--in-process", "--jobs", "2"]),
        ),
    }
    chosen = [v.strip() for v in args.only.split(",") if v.strip()]
    print(f"# machine: {machine_line()}")
    print(f"# command: python bench/sweep.py --rounds {args.rounds} --only {','.join(chosen)}")
    print(f"# {len(files)} scenarios")
    print("| variant | wall_s (best) | wall_s (all rounds) | scenarios/min | cpu_s (best) | exit |")
    print("|---|---|---|---|---|---|")
    for key in chosen:
        label, fn = variants[key]
        walls, cpus, codes = [], [], []
        for _ in range(args.rounds):
            wall, cpu, code = fn()
            walls.append(wall)
            cpus.append(cpu)
            codes.append(code)
        best = min(walls)
        rate = 60.0 * len(files) / best
        all_rounds = ", ".join(f"{w:.1f}" for w in walls)
        row = f"| {label} | {best:.2f} | {all_rounds} | {rate:.1f} | {min(cpus):.1f} | {max(codes)} |"
        print(row, flush=True)
    print(f"# load average after: {machine_line().rsplit('load average ', 1)[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
