"""Fleet benchmark: the simulator's control tick against the number of robots in one world.

    python bench/fleet.py [--ticks 500] [--counts 1 2 4 8 16] [--profile 8]

N robots (1, 2, 4, 8, 16) in one open world, one per lane 0.6 m apart, each driving east along
its lane; in lockstep, in this process, no network. Per control tick:

- **sim**: what the simulator process does per tick (:func:`turnpath_hil.sim.loop.publish_tick`:
  every robot's odometry, ground truth, contacts and, every 10th tick, its 360-beam lidar, each
  message encoded as the Zenoh shell encodes it; then ``SimEngine.step_tick``). Each robot's
  wheels hold a constant command.
- **closed loop**: the same, with our turning-mode controller (``control_step``) answering every
  robot's odometry with its wheel command along a straight path, as ``simulate()`` drives.

First the floor: PyBullet's ``stepSimulation`` alone for a tick's 240/50 physics steps. Then, per
column, the mean and the 95th percentile of the tick's wall time over ``--ticks`` ticks
(after 25 ticks of spin-up), the mean per robot, and the mean against one robot's. Interleaved,
best of 3 runs per robot count (the machine is shared). ``--profile N`` prints cProfile's top
entries of N robots' sim ticks instead.

``--processes`` measures the product's tick instead: ``turnpath-hil run`` of the same lanes, each
robot driving 2.5 m east to its goal, with the simulator, the launcher and a planner and a
controller per robot as processes on Zenoh (lockstep); the tick is the drive's wall time over its ticks
(``drive_wall_s / ticks`` of the summary), best of ``--repeat`` runs.

Prints a table; the numbers go to ``docs/benchmarks.md`` ("Several robots in one world").
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pybullet as p

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _machine import machine_line

from turnpath_hil.bus.convert import pose_of
from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step
from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.planner.path import LineSegment
from turnpath_hil.robot_model import load_robot_model
from turnpath_hil.sim.engine import SimEngine
from turnpath_hil.sim.loop import TOPIC_ENCODERS, publish_tick
from turnpath_hil.world import Bounds, World

LANE_M = 0.6  # lane spacing [m]: more than 2 footprints, so no robot touches another
LENGTH_M = 8.0  # world length [m]; a robot covers 2.5 m in 500 ticks at 0.25 m/s
WHEELS = (7.0, 7.0)  # [rad/s] the sim column's constant command (0.23 m/s)
SCAN_EVERY = 10  # ticks: a 5 Hz lidar at 50 Hz control
WARMUP = 25


def world_of(n: int) -> tuple[World, list[PlanarPose]]:
    """An open world with one lane per robot, each robot at the west end of its lane."""
    world = World(Bounds(0.0, 0.0, LENGTH_M, LANE_M * n + 0.4))
    return world, [PlanarPose(0.5, 0.5 + LANE_M * i, 0.0) for i in range(n)]


def _publish(topic: str, robot: int, message: object) -> None:
    TOPIC_ENCODERS[topic](message)  # type: ignore[index]  # the bytes the shell would send


def run(n: int, ticks: int, closed_loop: bool) -> list[float]:
    """Wall seconds of each of ``ticks`` control ticks with ``n`` robots."""
    world, starts = world_of(n)
    names = [f"r{i + 1}" for i in range(n)]
    model = load_robot_model()
    params = ControlParams.for_robot(model)
    tracks = [PathTrack.of([LineSegment((s.x, s.y), (LENGTH_M - 0.5, s.y))]) for s in starts]
    states = [ControllerState() for _ in range(n)]
    odoms: list[object] = [None] * n

    def collect(topic: str, robot: int, message: object) -> None:
        _publish(topic, robot, message)
        if topic == "odom":
            odoms[robot] = message

    times = []
    with SimEngine(world, starts) as engine:
        if not closed_loop:
            for robot in engine.robots:
                robot.apply_wheel_command(*WHEELS)
        for k in range(WARMUP + ticks):
            t0 = time.perf_counter()
            publish_tick(engine, names, collect, time.time, SCAN_EVERY)
            if closed_loop:
                for i, robot in enumerate(engine.robots):
                    out, states[i] = control_step(states[i], pose_of(odoms[i]), tracks[i], params)  # type: ignore[arg-type]
                    robot.receive_wheel_command(out.left_rad_s, out.right_rad_s)
            engine.step_tick()
            if k >= WARMUP:
                times.append(time.perf_counter() - t0)
    return times


def physics_alone(n: int, ticks: int) -> float:
    """Wall seconds per control tick of PyBullet's ``stepSimulation`` alone (240/50 steps a tick)
    with ``n`` robots driving: the floor under the sim column."""
    world, starts = world_of(n)
    with SimEngine(world, starts) as engine:
        for robot in engine.robots:
            robot.apply_wheel_command(*WHEELS)
        for _ in range(WARMUP):
            engine.step_tick()
        steps = ticks * engine.physics_hz // engine.control_hz
        t0 = time.perf_counter()
        for _ in range(steps):
            p.stepSimulation(physicsClientId=engine.client_id)
        return (time.perf_counter() - t0) / ticks


def p95(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(0.95 * len(ordered)) - 1)]


def lanes_yaml(n: int) -> str:
    """The lanes of :func:`world_of` as a scenario file: each robot's goal 2.5 m east of its start."""
    world, starts = world_of(n)
    b = world.bounds
    lines = [
        f"name: lanes-{n}",
        "units: m",
        f"bounds: [{b.xmin}, {b.ymin}, {b.xmax}, {b.ymax}]",
        "obstacles: []",
        "safety_radius: 0.2",
        "robots:",
    ]
    for i, s in enumerate(starts):
        goal = f"  goal: [{s.x + 2.5}, {s.y}]"
        lines += [f"- name: f{i + 1:02d}", f"  start: [{s.x}, {s.y}, {s.yaw}]", goal]
    return "\n".join(lines) + "\n"


def process_tick(n: int) -> tuple[float, int]:
    """``turnpath-hil run`` of :func:`lanes_yaml`: (wall seconds per tick of the drive, ticks)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"lanes_{n}.yaml"
        path.write_text(lanes_yaml(n))
        proc = subprocess.run(
            [sys.executable, "-m", "turnpath_hil.cli", "run", str(path), "--json"],
            capture_output=True,
            text=True,
            timeout=600,
        )
    if proc.returncode != 0:
        tail = proc.stdout[-500:] + proc.stderr[-2000:]
        raise SystemExit(f"run of {n} robots failed ({proc.returncode}): {tail}")
    summary = json.loads(proc.stdout)
    return summary["drive_wall_s"] / summary["ticks"], summary["ticks"]


def processes_table(counts: list[int], repeat: int) -> None:
    best: dict[int, tuple[float, int]] = {}
    for _ in range(repeat):
        for n in counts:
            tick, ticks = process_tick(n)
            if n not in best or tick < best[n][0]:
                best[n] = (tick, ticks)
    one = counts[0]
    print(f"| robots | processes | ticks | tick (run) | per robot | x {one} |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in counts:
        tick, ticks = best[n]
        print(
            f"| {n} | {2 * n + 2} | {ticks} | {tick * 1e3:.2f} ms | {tick * 1e3 / n:.2f} ms"
            f" | {tick / best[one][0]:.2f} |"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=500)
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--profile", type=int, default=None, metavar="N")
    parser.add_argument("--processes", action="store_true", help="the tick of `turnpath-hil run` instead")
    args = parser.parse_args(argv)
    print(machine_line())
    if args.processes:
        processes_table(args.counts, args.repeat)
        return 0
    if args.profile is not None:
        profiler = cProfile.Profile()
        profiler.enable()
        run(args.profile, args.ticks, closed_loop=False)
        profiler.disable()
        pstats.Stats(profiler).sort_stats("tottime").print_stats(15)
        return 0
    best: dict[tuple[int, bool], list[float]] = {}
    floor: dict[int, float] = {}
    for _ in range(args.repeat):
        for n in args.counts:
            floor[n] = min(floor.get(n, math.inf), physics_alone(n, args.ticks))
            for closed in (False, True):
                times = run(n, args.ticks, closed)
                key = (n, closed)
                if key not in best or statistics.fmean(times) < statistics.fmean(best[key]):
                    best[key] = times
    base = {closed: statistics.fmean(best[(args.counts[0], closed)]) for closed in (False, True)}
    one = args.counts[0]
    print(
        f"| robots | physics alone | x {one} | sim tick mean | p95 | per robot | x {one}"
        f" | closed loop mean | p95 | per robot | x {one} |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in args.counts:
        cells = [f"{floor[n] * 1e3:.2f} ms", f"{floor[n] / floor[one]:.2f}"]
        for closed in (False, True):
            times = best[(n, closed)]
            mean = statistics.fmean(times)
            cells += [
                f"{mean * 1e3:.2f} ms",
                f"{p95(times) * 1e3:.2f} ms",
                f"{mean * 1e3 / n:.2f} ms",
                f"{mean / base[closed]:.2f}",
            ]
        print(f"| {n} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
