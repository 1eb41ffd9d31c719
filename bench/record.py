"""Recorder benchmark: what one control tick costs the recorder, and what it costs on disk.

    python bench/record.py [--ticks 3000] [--robots 1]

Synthetic bus traffic of a lockstep run (per tick and robot: odometry, ground truth, a wheel
command; the clock; a 360-beam scan every 10th tick) is stamped, translated to ROS 2 and written,
raw and CDR, into an in-memory MCAP file exactly as ``turnpath-hil record`` does (no network:
the Zenoh side only enqueues). Best of 3. Prints a table; the numbers go to ``docs/benchmarks.md``
(section "Recording").
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine_line

from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.messages import Clock, GroundTruth, LaserScan, Odometry, WheelCommand
from turnpath_hil.record.mcapfile import RecordingWriter, SimStamper
from turnpath_hil.record.ros import Translator


def traffic(ticks: int, robots: int) -> list[tuple[str, bytes]]:
    out = []
    for k in range(ticks):
        t = k / 50
        for r in range(robots):
            x = 0.5 + 0.005 * k
            out.append((f"p/r{r}/odom", encode(Odometry(k, t, x, 0.5 + r, 0.1, 0.25, 0.0, 7.0, 7.0))))
            out.append((f"p/r{r}/ground_truth", encode(GroundTruth(k, t, x, 0.5 + r, 0.1, 0.25, 0.0, 0.0))))
        out.append(("p/sim/clock", encode(Clock(k, t, 1.0))))
        for r in range(robots):
            out.append((f"p/r{r}/cmd/wheels", encode(WheelCommand(k, 7.0, 7.0))))
            if k % 10 == 0:
                out.append((f"p/r{r}/scan", encode(LaserScan(k, t, -3.14159, 0.0175, 8.0, (3.0,) * 360))))
    return out


def once(msgs: list[tuple[str, bytes]]) -> tuple[float, int, int]:
    buf = io.BytesIO()
    writer = RecordingWriter(buf, name="bench.mcap", prefix="p", endpoint="")
    stamper, translator = SimStamper("p"), Translator("p")
    t0 = time.perf_counter()
    for key, payload in msgs:
        log_ns = stamper.observe(key, payload) or 0
        writer.raw(key, payload, log_ns)
        for msg in translator.translate(key, payload):
            writer.ros(msg, log_ns)
    writer.close()
    return time.perf_counter() - t0, writer.count, len(buf.getvalue())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--robots", type=int, default=1)
    args = ap.parse_args()
    msgs = traffic(args.ticks, args.robots)
    best, written, size = min(once(msgs) for _ in range(3))
    sim_s = args.ticks / 50
    print(f"machine: {machine_line()}")
    print(f"command: python bench/record.py --ticks {args.ticks} --robots {args.robots}")
    print("| ticks | robots | bus msgs | msgs written | wall [s] | us / tick | ticks / s | KiB / sim s |")
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.ticks} | {args.robots} | {len(msgs)} | {written} | {best:.2f}"
        f" | {1e6 * best / args.ticks:.0f} | {args.ticks / best:.0f} | {size / 1024 / sim_s:.1f} |"
    )


if __name__ == "__main__":
    main()
