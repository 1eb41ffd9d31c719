#!/usr/bin/env python3
"""How long the end-of-run summary takes (turnpath_hil.verdict.measure) against obstacle count.

The summary measures the ground-truth track: driven length, clearance of every sample to every
obstacle (one STRtree nearest-query per sample), cross-track error against the planned path
(sampled every 5 mm), goal error, all vectorised (a per-sample Python loop takes 30 s, 68 s and
131 s at 500, 1,000 and 2,000 obstacles). Prints one row per (obstacles, samples).

    python bench/summary.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _machine import machine_line  # bench/_machine.py (the script folder is on sys.path)

from turnpath_hil.scenegen import random_world
from turnpath_hil.verdict import measure


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"# {machine_line()}")
    print(f"{'obstacles':>9} {'samples':>8} {'path pts':>8} {'median ms':>10} {'max ms':>8}")
    for n in (200, 500, 1000, 2000, 10000):
        size = 20.0 * (n / 2000) ** 0.5 if n > 2000 else 20.0
        world = random_world(np.random.default_rng(n), n, size_m=size, obstacle_radius_m=(0.05, 0.15))
        for samples in (5_000, 20_000):
            t = np.linspace(0.0, 1.0, samples)
            track = np.stack([0.5 + (size - 1) * t, 0.5 + (size - 1) * t + 0.02 * np.sin(40 * t)], axis=1)
            path = np.stack([0.5 + (size - 1) * t, 0.5 + (size - 1) * t], axis=1)
            path = path[:: max(1, samples // int(np.hypot(size, size) / 0.005))]  # about 5 mm apart
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                measure(world, track, (size - 0.5, size - 0.5), path)
                times.append((time.perf_counter() - t0) * 1000)
            print(f"{n:>9} {samples:>8} {len(path):>8} {statistics.median(times):>10.1f} {max(times):>8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
