#!/usr/bin/env python3
"""Physics rate and solver cost: what cheaper physics settings cost in accuracy and buy in speed.

For each setting ``HZ/ITERS`` (physics rate at 50 Hz control, solver iteration cap at the same
residual threshold) this measures, in one process so the ratios share one machine state:

- speed: ``simulate()`` over the 12 paper scenarios (wall and CPU time, the settings interleaved,
  median of ``--repeat``), and the engine's bare ``step_tick`` (bench/sim.py section 1: fig9a, a
  circle clear of everything, CPU time per tick, best of 3);
- accuracy: the straight-drive drift at the seven headings of
  ``tests/sim/test_engine.py::test_straight_drive_drift_does_not_depend_on_the_heading`` (its own
  helper), the steady-twist error against eq. 8-12 as that test measures it, a spin on the spot's
  drift, the caster's smallest load through a full-speed reversal, and goal error, min clearance
  (against the safety radius) and cross-track of the paper and scenarios/families runs.

The settings are applied without editing the defaults (:func:`use`): the engine's and the
simulator config's default arguments and ``simulate()``'s rate. The same module is a pytest
plugin, so the test suites can run under a setting:

    python bench/physics_rate.py [--repeat 2] [--settings 240/50,120/50]
    TURNPATH_PHYSICS=120/50 PYTHONPATH=bench python -m pytest -p physics_rate tests/sim

Prints one table (docs/robot.md, section "Physics rate and solver cost (study)").
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))  # also when loaded as a pytest plugin

from _engine import fastest_s  # noqa: E402  (bench/_engine.py)

DEFAULT_SETTINGS = "240/50,200/50,160/50,120/50,100/50,240/30,240/20,120/30,120/20"


def _set_defaults(func: Any, **values: Any) -> None:
    """Change the default arguments ``values`` of ``func`` (keyword-only or positional)."""
    kw = dict(func.__kwdefaults__ or {})
    params = list(inspect.signature(func).parameters.values())
    positional = [q for q in params if q.kind in (q.POSITIONAL_ONLY, q.POSITIONAL_OR_KEYWORD)]
    defaults = list(func.__defaults__ or ())
    first = len(positional) - len(defaults)
    for name, value in values.items():
        if name in kw:
            kw[name] = value
            continue
        index = [q.name for q in positional].index(name) - first
        defaults[index] = value
    func.__kwdefaults__ = kw or None
    func.__defaults__ = tuple(defaults) or None


def use(physics_hz: int, solver_iterations: int) -> None:
    """Run every engine of this process at ``physics_hz`` with ``solver_iterations``, unless a caller
    passes its own: SimEngine's defaults, SimConfig's defaults, simulate()'s rate."""
    import turnpath_hil.inprocess as inprocess
    from turnpath_hil.sim.engine import SimEngine
    from turnpath_hil.sim.loop import SimConfig

    _set_defaults(SimEngine.__init__, physics_hz=physics_hz, solver_iterations=solver_iterations)
    _set_defaults(SimConfig.__init__, physics_hz=physics_hz, solver_iterations=solver_iterations)
    fields = {f.name: f for f in dataclasses.fields(SimConfig)}
    fields["physics_hz"].default = physics_hz
    fields["solver_iterations"].default = solver_iterations
    inprocess.PHYSICS_HZ = physics_hz


def parse(setting: str) -> tuple[int, int]:
    hz, iters = setting.split("/")
    return int(hz), int(iters)


def pytest_configure(config: Any) -> None:  # the plugin: TURNPATH_PHYSICS=HZ/ITERS
    setting = os.environ.get("TURNPATH_PHYSICS")
    if setting:
        use(*parse(setting))


def pytest_report_header(config: Any) -> str:
    return f"physics setting (bench/physics_rate.py): {os.environ.get('TURNPATH_PHYSICS', 'defaults')}"


# ---- measurements ---------------------------------------------------------------------------------
def engine_tick_us(ticks: int = 1000) -> float:
    from turnpath_hil.scenario import load_scenario
    from turnpath_hil.sim.engine import SimEngine

    sc = load_scenario(REPO / "scenarios" / "paper" / "fig9a.yaml")
    with SimEngine(sc.world, [r.start for r in sc.robots], [r.model for r in sc.robots]) as sim:

        def engine_ticks() -> None:
            for _ in range(ticks):
                sim.step_tick()

        return fastest_s(sim, engine_ticks, clock=time.process_time) / ticks * 1e6


def twist_error_pct() -> float:
    """Worst relative error [%] of ground-truth v and θ̇ over 1 s of steady motion against eq. 8-12,
    over the cases of test_steady_twist_matches_eq_8_to_12 (with its measurement)."""
    from tests.sim.test_engine import MODEL, steady_twist
    from turnpath_hil.kinematics import wheels_to_twist

    worst = 0.0
    for left, right in ((6.0, 6.0), (3.0, 6.0), (6.0, 2.0), (2.0, 8.0), (-4.0, 4.0)):
        v, w = wheels_to_twist(left, right, MODEL.wheel_radius_m, MODEL.wheel_separation_m)
        v_truth, w_truth, *_ = steady_twist(left, right)
        if abs(v) > 1e-9:
            worst = max(worst, abs(v_truth - v) / abs(v) * 100)
        if abs(w) > 1e-9:
            worst = max(worst, abs(w_truth - w) / abs(w) * 100)
    return worst


def spin_drift_mm() -> float:
    """Ground truth's distance from the start [mm] after a 360° spin on the spot and a stop
    (test_spin_360_degrees_in_place, with its measurement)."""
    from tests.sim.test_engine import OPEN, spin_one_turn
    from turnpath_hil.kinematics import PlanarPose
    from turnpath_hil.sim.engine import SimEngine

    with SimEngine(OPEN, [PlanarPose(0.5, -0.5, 0.3)]) as sim:
        spin_one_turn(sim, -4.0, 4.0, 10_000)
        truth = sim.robots[0].ground_truth()
        return math.hypot(truth.pose.x - 0.5, truth.pose.y + 0.5) * 1e3


def reversal() -> tuple[float, float]:
    """A full-speed drive, full reversal and stop (test_motors_ramp_...): the caster's smallest
    normal force [N] read after every tick, and odometry vs ground truth at the end [mm]."""
    import pybullet as p

    from turnpath_hil.kinematics import PlanarPose
    from turnpath_hil.sim.engine import SimEngine
    from turnpath_hil.world import Bounds, World

    least = math.inf
    with SimEngine(World(Bounds(-3.0, -3.0, 3.0, 3.0)), [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        robot = sim.robots[0].sim  # a study: the caster link is not public
        for command, ticks in (((10.0, 10.0), 50), ((-10.0, -10.0), 50), ((0.0, 0.0), 25)):
            sim.robots[0].apply_wheel_command(*command)
            for _ in range(ticks):
                sim.step_tick()
                points = p.getContactPoints(
                    bodyA=robot.body, linkIndexA=robot.caster_link, physicsClientId=sim.client_id
                )
                least = min(least, sum(c[9] for c in points))
        error = abs(sim.robots[0].odometry().pose.x - sim.robots[0].ground_truth().pose.x) * 1e3
    return least, error


def creep_mm_s(settle_ticks: int = 50, ticks: int = 500) -> float:
    """How fast [mm/s] a robot whose wheels are commanded to zero creeps over the floor, after a
    second of settling (docs/simulator.md, "Physics settings and speed")."""
    from turnpath_hil.kinematics import PlanarPose
    from turnpath_hil.sim.engine import SimEngine
    from turnpath_hil.world import Bounds, World

    with SimEngine(World(Bounds(-3.0, -3.0, 3.0, 3.0)), [PlanarPose(0.0, 0.0, 0.3)]) as sim:
        sim.robots[0].apply_wheel_command(0.0, 0.0)
        for _ in range(settle_ticks):
            sim.step_tick()
        a = sim.robots[0].ground_truth()
        for _ in range(ticks):
            sim.step_tick()
        b = sim.robots[0].ground_truth()
        return math.hypot(b.pose.x - a.pose.x, b.pose.y - a.pose.y) * 1e3 / (ticks * sim.control_dt_s)


def drifts_mm() -> list[float]:
    from tests.sim.test_engine import HEADINGS_DEG, straight_drift_m

    return [straight_drift_m(deg) * 1e3 for deg in HEADINGS_DEG]


def scenario_files(which: str) -> list[Path]:
    return sorted((REPO / "scenarios" / which).glob("*.yaml"))


def run_scenarios(files: list[Path]) -> list[dict[str, Any]]:
    from turnpath_hil.inprocess import simulate
    from turnpath_hil.scenario import load_scenario

    rows = []
    for path in files:
        sc = load_scenario(path)
        w0, c0 = time.perf_counter(), time.process_time()
        s = simulate(sc)
        rows.append(
            {
                "name": path.stem,
                "wall": time.perf_counter() - w0,
                "cpu": time.process_time() - c0,
                "sim": s.sim_time_s,
                "passed": s.passed,
                "outcome": s.outcome,
                "goal": s.goal_error_m if s.reached else math.nan,
                "margin": s.min_clearance_m - s.safety_radius_m,
                "xtrack": s.max_cross_track_m,
                "sha": s.truth_sha256[:10],
            }
        )
    return rows


def main() -> int:
    from _machine import machine_line  # bench/_machine.py

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default=DEFAULT_SETTINGS)
    ap.add_argument("--repeat", type=int, default=2, help="interleaved simulate() rounds for speed")
    ap.add_argument("--detail", action="store_true", help="print every scenario of every setting")
    args = ap.parse_args()
    settings = [parse(s) for s in args.settings.split(",")]
    print(f"# {machine_line()}", flush=True)
    paper = scenario_files("paper")
    speed: dict[tuple[int, int], list[list[dict[str, Any]]]] = {s: [] for s in settings}
    ticks: dict[tuple[int, int], list[float]] = {s: [] for s in settings}
    use(*settings[0])
    run_scenarios(paper[:2])  # warm-up: imports, idle clients
    for _ in range(args.repeat):  # speed, the settings interleaved
        for s in settings:
            use(*s)
            speed[s].append(run_scenarios(paper))
            ticks[s].append(engine_tick_us())
    print(f"# after the speed rounds: {machine_line()}", flush=True)
    base = settings[0]
    base_cpu = statistics.median(sum(r["cpu"] for r in rnd) for rnd in speed[base])
    results = []
    for s in settings:
        use(*s)
        families = run_scenarios(scenario_files("families"))
        drift = drifts_mm()
        caster, rev_err = reversal()
        row = {
            "setting": s,
            "x_wall": statistics.median(
                statistics.median(r["sim"] / r["wall"] for r in rnd) for rnd in speed[s]
            ),
            "x_cpu": statistics.median(
                statistics.median(r["sim"] / r["cpu"] for r in rnd) for rnd in speed[s]
            ),
            "cpu_total": statistics.median(sum(r["cpu"] for r in rnd) for rnd in speed[s]),
            "tick_us": min(ticks[s]),
            "drift_max": max(drift),
            "drift_ratio": max(drift) / max(min(drift), 0.05),
            "spin_mm": spin_drift_mm(),
            "twist_pct": twist_error_pct(),
            "caster_n": caster,
            "creep": creep_mm_s(),
            "reversal_mm": rev_err,
            "paper": speed[s][0],
            "families": families,
        }
        results.append(row)
        runs = row["paper"] + families
        fails = [r["name"] for r in runs if not r["passed"]]
        print(
            f"{s[0]}/{s[1]}: x{row['x_wall']:.1f} wall x{row['x_cpu']:.1f} cpu"
            f" ({base_cpu / row['cpu_total']:.2f}x of {base[0]}/{base[1]}), tick {row['tick_us']:.0f} us,"
            f" drift {', '.join(f'{d:.3f}' for d in drift)} mm, spin {row['spin_mm']:.3f} mm,"
            f" eq8-12 {row['twist_pct']:.3f} %, caster min {caster:.3f} N, reversal {rev_err:.3f} mm,"
            f" creep {row['creep']:.5f} mm/s,"
            f" failing runs: {fails or 'none'}",
            flush=True,
        )
        if args.detail:
            for r in runs:
                print(
                    f"    {r['name']:<20} {r['outcome']:<9} pass={r['passed']!s:<5} sim {r['sim']:6.2f} s"
                    f" goal {r['goal'] * 1e3:6.2f} mm margin {r['margin'] * 1e3:+7.2f} mm"
                    f" xtrack {r['xtrack'] * 1e3:6.2f} mm {r['sha']}"
                )
    print()
    print(
        "| setting | simulate() x real time, wall (CPU) | CPU vs 240/50 | engine tick [us CPU] |"
        " worst drift [mm] (max/min) | spin drift [mm] | eq. 8-12 worst [%] | caster min [N] |"
        " creep [mm/s] | worst goal error [mm] | worst clearance margin [mm] | worst cross-track [mm] |"
        " failing runs |"
    )
    print("|" + "---|" * 13)
    for row in results:
        runs = row["paper"] + row["families"]
        goals = [r["goal"] for r in runs if not math.isnan(r["goal"])]
        fails = [r["name"] for r in runs if not r["passed"]]
        s = row["setting"]
        print(
            f"| {s[0]} Hz / {s[1]} it | {row['x_wall']:.1f}x ({row['x_cpu']:.1f}x) |"
            f" {base_cpu / row['cpu_total']:.2f}x | {row['tick_us']:.0f} |"
            f" {row['drift_max']:.3f} ({row['drift_ratio']:.2f}) | {row['spin_mm']:.3f} |"
            f" {row['twist_pct']:.3f} | {row['caster_n']:.3f} | {row['creep']:.5f} | {max(goals) * 1e3:.2f} |"
            f" {min(r['margin'] for r in runs) * 1e3:+.2f} | {max(r['xtrack'] for r in runs) * 1e3:.2f} |"
            f" {', '.join(fails) or 'none'} |"
        )
    print(f"# end: {machine_line()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
