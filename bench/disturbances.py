#!/usr/bin/env python3
"""What the scenario's disturbances cost per tick, and what breaks our controller first.

``cost`` (the default): the engine alone (SimEngine.step_tick plus the per-tick reads the
simulator publishes from), robots driving in an open 4 m world, with and without each kind of
disturbance; then ``simulate()`` of fig9a without and with the moderate profile. Medians of
``--repeat`` runs, in µs per tick.

``break``: each disturbance alone, raised step by step, on every paper scenario (scenarios/paper)
and ``--seeds``, in process (``simulate``); a value "holds" when every run met its scenario's
``expect:``. Prints, per item, the values tried with their passes and the first value that fails.
The moderate profile (all items at once) is the first row.

    python bench/disturbances.py [cost] [--repeat 5] [--ticks 1500]
    python bench/disturbances.py break [--seeds 0,1,2]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

from _machine import machine_line  # bench/_machine.py (the script folder is on sys.path)

from turnpath_hil.disturbances import Disturbances, FloorPatch, Push
from turnpath_hil.inprocess import simulate
from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.sim.engine import SimEngine
from turnpath_hil.sweep_tasks import wilson_interval
from turnpath_hil.world import Bounds, World

REPO = Path(__file__).resolve().parent.parent
PAPER = sorted((REPO / "scenarios" / "paper").glob("fig*.yaml"))

MODERATE = Disturbances(
    command_delay_ticks=2,
    command_delay_jitter_ticks=1,
    command_loss=0.05,
    odometry_loss=0.02,
    encoder_noise_rad=0.002,
    wheel_slip=0.02,
    lidar_noise_m=0.01,
)
WHOLE_FLOOR = ((-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0))

COST_PROFILES = {
    "none": Disturbances(),
    "moderate": MODERATE,
    "push (all along)": Disturbances(pushes=(Push(0, 0.0, (0.0, 1.0), 1.0e6),)),
    "floor patch": Disturbances(floor=(FloorPatch(WHOLE_FLOOR, 0.8),)),
    "all": dataclasses.replace(
        MODERATE, pushes=(Push(0, 0.0, (0.0, 1.0), 1.0e6),), floor=(FloorPatch(WHOLE_FLOOR, 0.8),)
    ),
}


def engine_us_per_tick(d: Disturbances, ticks: int) -> tuple[float, float]:
    """(wall, CPU) µs per tick of one engine driving a slow arc, with the reads publish_tick makes."""
    with SimEngine(World(Bounds(0, 0, 4, 4)), [PlanarPose(2.0, 1.0, 0.0)], disturbances=d) as e:
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(ticks):
            e.robots[0].receive_wheel_command(4.0, 4.5)
            e.step_tick()
            if not e.robots[0].odometry_withheld():
                e.robots[0].odometry()
            e.robots[0].ground_truth()
            e.robots[0].take_disturbances()
            if k % 10 == 0:
                e.robots[0].scan()
        return 1e6 * (time.perf_counter() - t0) / ticks, 1e6 * (time.process_time() - c0) / ticks


def _interleaved(jobs: dict[str, object], repeat: int, run: object) -> dict[str, list[tuple[float, float]]]:
    """Each job once to warm up, then ``repeat`` rounds of every job in turn (a shared machine's
    load drifts: round-robin spreads it over the jobs alike)."""
    out: dict[str, list[tuple[float, float]]] = {name: [] for name in jobs}
    for job in jobs.values():
        run(job)  # type: ignore[operator]
    for _ in range(repeat):
        for name, job in jobs.items():
            out[name].append(run(job))  # type: ignore[operator]
    return out


def cost(args: argparse.Namespace) -> None:
    print(f"# {machine_line()}")
    print(f"engine: {args.ticks} ticks per run, median of {args.repeat} interleaved runs after a warm-up")
    print("| profile | wall µs / tick | CPU µs / tick | CPU vs none |\n|---|---|---|---|")
    times = _interleaved(COST_PROFILES, args.repeat, lambda d: engine_us_per_tick(d, args.ticks))
    base = statistics.median(c for _, c in times["none"])
    for name, runs in times.items():
        wall, cpu = statistics.median(w for w, _ in runs), statistics.median(c for _, c in runs)
        print(f"| {name} | {wall:.0f} | {cpu:.0f} | {cpu / base:.2f}x |")
    fig9a = load_scenario(REPO / "scenarios" / "paper" / "fig9a.yaml")
    print(f"simulate(fig9a): median of {args.repeat} interleaved calls after a warm-up, drive per tick")
    print(
        "| profile | ticks | wall µs / tick | CPU µs / tick (whole call) | CPU vs none |\n"
        "|---|---|---|---|---|"
    )

    def call(sc: Scenario) -> tuple[float, float]:
        c0 = time.process_time()
        s = simulate(sc)
        return 1e6 * s.drive_wall_s / s.ticks, 1e6 * (time.process_time() - c0) / s.ticks

    scenes = {
        name: dataclasses.replace(fig9a, disturbances=COST_PROFILES[name]) for name in ("none", "moderate")
    }
    times = _interleaved(scenes, args.repeat, call)
    base = statistics.median(c for _, c in times["none"])
    for name, runs in times.items():
        wall, cpu = statistics.median(w for w, _ in runs), statistics.median(c for _, c in runs)
        ticks = simulate(scenes[name]).ticks
        print(f"| {name} | {ticks} | {wall:.0f} | {cpu:.0f} | {cpu / base:.2f}x |")


#: Each item alone, in the order a value is raised (the first failing value ends the item).
LADDERS: dict[str, list[tuple[str, Disturbances]]] = {
    "command_delay_ticks": [(str(n), Disturbances(command_delay_ticks=n)) for n in (2, 4, 6, 8, 12, 16)],
    "command_delay_jitter_ticks": [
        (str(n), Disturbances(command_delay_jitter_ticks=n)) for n in (1, 4, 8, 16)
    ],
    "command_loss": [(f"{v:g}", Disturbances(command_loss=v)) for v in (0.05, 0.2, 0.4, 0.6, 0.8, 0.9, 0.95)],
    "odometry_loss": [(f"{v:g}", Disturbances(odometry_loss=v)) for v in (0.02, 0.2, 0.5, 0.8, 0.9, 0.95)],
    "encoder_noise_rad": [
        (f"{v:g}", Disturbances(encoder_noise_rad=v)) for v in (0.0005, 0.001, 0.002, 0.005)
    ],
    "wheel_slip": [(f"{v:g}", Disturbances(wheel_slip=v)) for v in (0.005, 0.01, 0.02, 0.05)],
    "push force_n (+y, 0.2 s at 3 s)": [
        (f"{f:g}", Disturbances(pushes=(Push(0, 3.0, (0.0, f), 0.2),))) for f in (2.0, 4.0, 6.0, 8.0, 10.0)
    ],
    "floor friction (whole floor)": [
        (f"{mu:g}", Disturbances(floor=(FloorPatch(WHOLE_FLOOR, mu),))) for mu in (0.5, 0.2, 0.1, 0.05, 0.02)
    ],
}


def passes(scenarios: list[Scenario], d: Disturbances, seeds: list[int]) -> tuple[int, int, str]:
    """(runs passed, runs, the first failure as 'scenario seed: outcome')."""
    ok, n, first = 0, 0, ""
    for sc in scenarios:
        for seed in seeds if d.random else seeds[:1]:  # nothing random: one seed is every seed
            s = simulate(dataclasses.replace(sc, disturbances=d), seed=seed)
            n += 1
            ok += s.passed
            if not s.passed and not first:
                first = f"{sc.name.removeprefix('paper-')} seed {seed}: {s.outcome}"
    return ok, n, first


def breaking(args: argparse.Namespace) -> None:
    seeds = [int(s) for s in args.seeds.split(",")]
    scenarios = [load_scenario(p) for p in PAPER]
    print(f"# {machine_line()}")
    print(f"{len(scenarios)} paper scenarios, seeds {args.seeds} (one seed where nothing is random)")
    print("| item | value | passed | 95 % (Wilson) | first failure |\n|---|---|---|---|---|")

    def row(item: str, label: str, d: Disturbances) -> bool:
        ok, n, first = passes(scenarios, d, seeds)
        low, high = wilson_interval(ok, n)
        print(f"| {item} | {label} | {ok}/{n} | {100 * low:.0f}-{100 * high:.0f} % | {first} |", flush=True)
        return ok == n

    if not args.only:
        row("moderate profile", "", MODERATE)
    for item, ladder in LADDERS.items():
        if args.only and item not in args.only:
            continue
        for label, d in ladder:
            if not row(item, label, d):
                break


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", nargs="?", choices=("cost", "break"), default="cost")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=1500)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--only", nargs="*", default=[], metavar="ITEM", help="break: only these items")
    args = ap.parse_args()
    (cost if args.what == "cost" else breaking)(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
