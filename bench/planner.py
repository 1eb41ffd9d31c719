"""Planner benchmark: turning-point planner vs the exact reference (vs OMPL RRT*/BIT* if installed).

Run from the repository root::

    PYTHONPATH=. python bench/planner.py              # everything (about 5 minutes on 2 cores)
    PYTHONPATH=. python bench/planner.py --no-ompl    # skip OMPL
    PYTHONPATH=. python bench/planner.py --scale      # only the scaling table (200..10,000, 650k line)
    PYTHONPATH=. python bench/planner.py --lazy-count 2000 2000 --density 2.5  # what lazy edges would check
    PYTHONPATH=. python bench/planner.py --answers /tmp/a.json  # every answer to the bit, to compare trees
    PYTHONPATH=. python bench/planner.py --free-space 10000 10000  # cold query vs the no-path reason

Prints Markdown tables: one row per scenario family and planner, then planning time against
obstacle count with the fitted growth exponent (log-log least squares). Timings are wall-clock on
this machine; "cold" builds the per-world structures (PreparedWorld) inside the timed call, "warm"
reuses them (the planner service keeps one per world). Clearances are measured independently by
sampling each path every 2 mm against the raw obstacles and walls.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tests.planner._check import sampled_clearance  # noqa: E402
from turnpath_hil.errors import TurnpathError  # noqa: E402
from turnpath_hil.planner import NoPath, PlannedPath, plan_path, plan_reference  # noqa: E402
from turnpath_hil.planner.turning_points import PreparedWorld  # noqa: E402
from turnpath_hil.scenario import load_scenario  # noqa: E402
from turnpath_hil.scenegen import random_triangles, random_world  # noqa: E402
from turnpath_hil.world import CircleObstacle, World  # noqa: E402

SC = REPO / "scenarios"
FAMILIES = {
    "paper (Table 2, Figs 9-12)": sorted((SC / "paper").glob("*.yaml")),
    "local minimum (cup, C, trap)": [SC / "families" / f"{n}.yaml" for n in ("cup", "c_shape", "trap")],
    "touching / overlapping": [SC / "families" / f"{n}.yaml" for n in ("touching", "overlapping")],
    "gaps 2R±eps, enclosed goals": [
        SC / "families" / f"{n}.yaml"
        for n in ("gap_narrow", "gap_wide", "gap_narrow_around", "enclosed_goal", "enclosed_by_gaps")
    ],
    "maze": [SC / "families" / "maze.yaml"],
}
#: Random fields: (n, world size, radius range, R, start, goal) as in scenarios/generate.py; the
#: shipped file plus extra seeds.
RANDOM = {
    10: (4.0, (0.1, 0.35), (0.4, 0.4), (3.6, 3.6)),
    50: (6.0, (0.08, 0.25), (0.4, 3.0), (5.6, 3.0)),
    200: (10.0, (0.05, 0.15), (0.4, 5.0), (9.6, 5.0)),
}
R_RANDOM = 0.2


@dataclass
class Case:
    name: str
    world: World
    start: tuple[float, float]
    goal: tuple[float, float]
    R: float


@dataclass
class Row:
    planner: str
    solved: int = 0
    solvable: int = 0
    nopath_ok: int = 0
    nopath: int = 0
    ratios: list[float] = field(default_factory=list)
    clearance_over_R: list[float] = field(default_factory=list)
    times_ms: list[float] = field(default_factory=list)
    warm_ms: list[float] = field(default_factory=list)
    note: str = ""


def load_cases(paths: list[Path]) -> list[Case]:
    out = []
    for p in paths:
        sc = load_scenario(p)
        for robot in sc.robots:
            assert robot.goal is not None
            label = p.stem if len(sc.robots) == 1 else f"{p.stem}/{robot.name}"
            out.append(Case(label, sc.world, (robot.start.x, robot.start.y), robot.goal, sc.safety_radius))
    return out


def random_cases(n: int, seeds: int) -> list[Case]:
    size, radii, s, g = RANDOM[n]
    out = []
    for k in range(seeds):
        seed = n + 1000 * k  # k = 0 is the shipped scenarios/families/random_<n>.yaml
        world = random_world(
            np.random.default_rng(seed),
            n,
            size_m=size,
            obstacle_radius_m=radii,
            circle_fraction=0.1,
            keep_free=(s, g),
            keep_free_radius_m=0.3,
        )
        out.append(Case(f"random_{n}/seed{seed}", world, s, g, R_RANDOM))
    return out


def time_tp(case: Case, repeats: int) -> tuple[PlannedPath | NoPath, float, float]:
    """Median cold (fresh PreparedWorld) and warm (reused) planning times [ms]."""
    cold = []
    res: PlannedPath | NoPath | None = None
    for _ in range(max(3, repeats // 4)):
        t0 = time.perf_counter()
        pw = PreparedWorld(case.world, case.R)
        res = plan_path(case.world, case.start, case.goal, case.R, prepared=pw)
        cold.append((time.perf_counter() - t0) * 1e3)
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan_path(case.world, case.start, case.goal, case.R, prepared=pw)
        warm.append((time.perf_counter() - t0) * 1e3)
    assert res is not None
    return res, statistics.median(cold), statistics.median(warm)


def ompl_available() -> bool:
    try:
        import ompl.base
        import ompl.geometric  # noqa: F401
    except ImportError:
        return False
    return True


def ompl_plan(case: Case, planner: str, budget_s: float) -> tuple[np.ndarray | None, float]:
    """OMPL RRT* or BIT* in R^2 (bounds shrunk by R, points >= R from raw obstacles), 1 s budget."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    b = case.world.bounds
    R = case.R
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, b.xmin + R)
    bounds.setHigh(0, b.xmax - R)
    bounds.setLow(1, b.ymin + R)
    bounds.setHigh(1, b.ymax - R)
    space.setBounds(bounds)
    polys = [shapely.Polygon(o.points) for o in case.world.obstacles if not isinstance(o, CircleObstacle)]
    tree = shapely.STRtree(polys) if polys else None
    discs = [
        (o.center[0], o.center[1], o.radius + R)
        for o in case.world.obstacles
        if isinstance(o, CircleObstacle)
    ]

    def valid(state: object) -> bool:
        x, y = state[0], state[1]  # type: ignore[index]
        for cx, cy, rr in discs:
            if (x - cx) ** 2 + (y - cy) ** 2 < rr * rr:
                return False
        return tree is None or len(tree.query(shapely.Point(x, y), predicate="dwithin", distance=R)) == 0

    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    # Motion checks every ~5 mm (a fraction of the largest extent).
    si.setStateValidityCheckingResolution(0.005 / max(b.width, b.height))
    start = space.allocState()
    start[0], start[1] = case.start
    goal = space.allocState()
    goal[0], goal[1] = case.goal
    ss.setStartAndGoalStates(start, goal, 1e-6)
    ss.setPlanner(og.RRTstar(si) if planner == "RRT*" else og.BITstar(si))
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    t0 = time.perf_counter()
    ss.solve(budget_s)
    dt = (time.perf_counter() - t0) * 1e3
    if not ss.haveExactSolutionPath():
        return None, dt
    p = ss.getSolutionPath()
    pts = np.array([[p.getState(k)[0], p.getState(k)[1]] for k in range(p.getStateCount())])
    return pts, dt


def polyline_clearance(case: Case, pts: np.ndarray) -> float:
    from turnpath_hil.planner import LineSegment

    segs = tuple(LineSegment(tuple(a), tuple(b)) for a, b in itertools.pairwise(pts))
    fake = PlannedPath(segs, (), 0.0, 0.0, 0.0, case.R, tuple(pts[0]), tuple(pts[-1]))
    return sampled_clearance(case.world, fake)


def bench_family(cases: list[Case], args: argparse.Namespace, ref_cases: int | None = None) -> list[Row]:
    """Rows for one family; the reference runs on the first ``ref_cases`` cases (all if None)."""
    tp, ref = Row("turning points (this)"), Row("exact reference")
    rows = [tp, ref]
    omplers = {}
    if args.ompl:
        omplers = {name: Row(f"OMPL {name}, {args.ompl_budget:g} s") for name in ("RRT*", "BIT*")}
        rows += list(omplers.values())
    for index, case in enumerate(cases):
        res, cold, warm = time_tp(case, args.repeats)
        tp.times_ms.append(cold)
        tp.warm_ms.append(warm)
        exact: PlannedPath | NoPath | None = None
        if ref_cases is None or index < ref_cases:
            exact = plan_reference(case.world, case.start, case.goal, case.R)
            ref.times_ms.append(exact.planning_ms)
        else:
            ref.note = f"reference on {ref_cases} of {len(cases)} scenes (O(n^2) graph, minutes each)"
        truth_ok = isinstance(exact, PlannedPath) if exact is not None else isinstance(res, PlannedPath)
        if truth_ok:
            tp.solvable += 1
            ref.solvable += 1 if exact is not None else 0
            for r in omplers.values():
                r.solvable += 1
        else:
            tp.nopath += 1
            ref.nopath += 1 if exact is not None else 0
            for r in omplers.values():
                r.nopath += 1
        L = (
            exact.length
            if isinstance(exact, PlannedPath)
            else (res.length if isinstance(res, PlannedPath) else None)
        )
        if isinstance(res, PlannedPath):
            c = sampled_clearance(case.world, res)
            if truth_ok and c >= case.R - 1e-6:
                tp.solved += 1
            tp.clearance_over_R.append(c / case.R)
            if L is not None and isinstance(exact, PlannedPath):
                tp.ratios.append(res.length / L)
        elif not truth_ok:
            tp.nopath_ok += 1
        if isinstance(exact, PlannedPath):
            ref.solved += 1
            ref.ratios.append(1.0)
            ref.clearance_over_R.append(sampled_clearance(case.world, exact) / case.R)
        elif exact is not None and not truth_ok:
            ref.nopath_ok += 1
        for name, r in omplers.items():
            pts, dt = ompl_plan(case, name, args.ompl_budget)
            r.times_ms.append(dt)
            if pts is None:
                if not truth_ok:
                    r.nopath_ok += 1  # found nothing (it cannot prove that nothing exists)
                continue
            length = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
            r.solved += 1 if truth_ok else 0
            r.clearance_over_R.append(polyline_clearance(case, pts) / case.R)
            if L is not None:
                r.ratios.append(length / L)
        print(f"  {case.name}: tp {cold:.2f}/{warm:.2f} ms", file=sys.stderr, flush=True)
    return rows


def fmt_rows(family: str, rows: list[Row]) -> list[str]:
    out = []
    for r in rows:
        succ = f"{r.solved}/{r.solvable}" if r.solvable else "-"
        nop = f"{r.nopath_ok}/{r.nopath}" if r.nopath else "-"
        ratio = f"{statistics.median(r.ratios):.4f} / {max(r.ratios):.4f}" if r.ratios else "-"
        clear = f"{min(r.clearance_over_R):.4f}" if r.clearance_over_R else "-"
        t = f"{statistics.median(r.times_ms):.2f}" if r.times_ms else "-"
        w = f"{statistics.median(r.warm_ms):.2f}" if r.warm_ms else "-"
        out.append(f"| {family} | {r.planner} | {succ} | {nop} | {ratio} | {clear} | {t} | {w} | {r.note} |")
    return out


def fit_exponent(ns: list[int], ts: list[float]) -> float:
    x, y = np.log(np.asarray(ns, float)), np.log(np.asarray(ts, float))
    return float(np.polyfit(x, y, 1)[0])


#: Scaling family: 2,000 random polygons in 20 x 20 m (5 per m², radii 0.05-0.15 m,
#: 10 % circles, R = 0.2 m), other sizes at the same density (side 20 m * sqrt(n / 2000)).
SCALE_SIZES = (200, 500, 1000, 2000, 5000, 10000)
SCALE_DENSITY = 5.0  # obstacles per m²


def scale_case(n: int, seed: int, density: float = SCALE_DENSITY) -> Case:
    side = math.sqrt(n / density)
    s, g = (0.5, side / 2), (side - 0.5, side / 2)
    world = random_world(
        np.random.default_rng(seed),
        n,
        size_m=side,
        obstacle_radius_m=(0.05, 0.15),
        circle_fraction=0.1,
        keep_free=(s, g),
        keep_free_radius_m=0.4,
    )
    return Case(f"scale_{n}/seed{seed}", world, s, g, 0.2)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def scale_one(n: int, seed: int, exhaustive: bool, density: float = SCALE_DENSITY) -> dict[str, object]:
    """One scene in this (fresh) process: prepare, cold query, warm queries, peak RSS."""
    base = _rss_mb()
    if n == 0:  # the line of 650,000 tiny triangles whose start sees its goal
        s, g = (1.0, 200.0), (399.0, 203.0)
        t0 = time.perf_counter()
        world = random_triangles(np.random.default_rng(seed), 650_000, 400.0, 0.02, (s, g), 0.3)
        case = Case("line_650k", world, s, g, 0.2)
        world_s = time.perf_counter() - t0
    else:
        case, world_s = scale_case(n, seed, density), 0.0
    world_mb = _rss_mb()
    t0 = time.perf_counter()
    pw = PreparedWorld(case.world, case.R, exhaustive=exhaustive)
    prep = (time.perf_counter() - t0) * 1e3
    t0, c0 = time.perf_counter(), time.process_time()
    res = plan_path(case.world, case.start, case.goal, case.R, prepared=pw)
    cold = (time.perf_counter() - t0) * 1e3
    cold_cpu = (time.process_time() - c0) * 1e3
    warm, warm_cpu = [], []
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        plan_path(case.world, case.start, case.goal, case.R, prepared=pw)
        warm.append((time.perf_counter() - t0) * 1e3)
        warm_cpu.append((time.process_time() - c0) * 1e3)
    return {
        "n": len(case.world.obstacles),
        "seed": seed,
        "prepare_ms": prep,
        "cold_ms": cold,
        "warm_ms": statistics.median(warm),
        "cold_cpu_ms": cold_cpu,
        "first_ms": prep + cold,  # the first answer on a new world: prepare + cold query
        "warm_cpu_ms": statistics.median(warm_cpu),
        "length": res.length if isinstance(res, PlannedPath) else None,
        "segments": len(res.segments) if isinstance(res, PlannedPath) else 0,
        "base_mb": base,
        "world_mb": world_mb,
        "peak_mb": _rss_mb(),
        "world_s": world_s,
    }


def _run_one(n: int, seed: int, exhaustive: bool = False, density: float = SCALE_DENSITY) -> dict:
    cmd = [sys.executable, __file__, "--one", str(n), str(seed), "--density", str(density)]
    cmd += ["--exhaustive"] if exhaustive else []
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=REPO).stdout
    return json.loads(out.strip().splitlines()[-1])


def scale_table(
    seeds: int, big_seeds: int, compare_up_to: int, density: float, line: bool = True
) -> list[str]:
    """The scaling table: each scene in its own process (so peak RSS is that scene's)."""
    lines = [
        "| obstacles | world [m] | scenes (with a path) | prepare [ms] | cold query [ms] | cold CPU [ms] "
        "| prepare + cold [ms] | warm query [ms] | warm CPU [ms] | peak RSS [MB] "
        "| RSS above bare process [MB] | length / exhaustive |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    fits: dict[str, dict[int, float]] = {"cold": {}, "cold CPU": {}, "warm": {}, "warm CPU": {}, "rss+": {}}
    for n in SCALE_SIZES:
        runs = []
        for k in range(seeds if n <= 2000 else big_seeds):
            print(f"scale {n} seed {k}", file=sys.stderr, flush=True)
            r = _run_one(n, n + 1000 * k, density=density)
            if n <= compare_up_to:
                ex = _run_one(n, n + 1000 * k, exhaustive=True, density=density)
                if r["length"] is not None and ex["length"] is not None:
                    r["ratio"] = r["length"] / ex["length"]
            runs.append(r)

        def med(key: str, runs: list[dict[str, object]] = runs) -> float:
            return statistics.median(float(r[key]) for r in runs)  # type: ignore[arg-type]

        above = statistics.median(float(r["peak_mb"]) - float(r["base_mb"]) for r in runs)  # type: ignore[arg-type]
        ratios = [float(r["ratio"]) for r in runs if "ratio" in r]  # type: ignore[arg-type]
        ratio = f"{max(ratios):.6f} (max)" if ratios else "-"
        side = math.sqrt(n / density)
        lines.append(
            f"| {n} | {side:.1f} | {len(runs)} ({sum(r['length'] is not None for r in runs)}) "
            f"| {med('prepare_ms'):.1f} | {med('cold_ms'):.1f} | {med('cold_cpu_ms'):.1f} "
            f"| {med('first_ms'):.1f} | {med('warm_ms'):.1f} | {med('warm_cpu_ms'):.1f} "
            f"| {med('peak_mb'):.0f} | {above:.0f} | {ratio} |"
        )
        fits["cold"][n], fits["warm"][n], fits["rss+"][n] = med("cold_ms"), med("warm_ms"), above
        fits["cold CPU"][n], fits["warm CPU"][n] = med("cold_cpu_ms"), med("warm_cpu_ms")
    lines += ["", "| quantity | growth exponent k over 200-10,000 (y ~ n^k) |", "|---|---|"]
    for name, pts in fits.items():
        ns = sorted(pts)
        lines.append(f"| {name} | {fit_exponent(ns, [pts[n] for n in ns]):.2f} |")
    print("line 650k", file=sys.stderr, flush=True)
    big = _run_one(0, 1) if line else {}
    if not line:
        return lines
    lines += [
        "",
        "| straight line, 650k tiny triangles in 400 m | value |",
        "|---|---|",
        f"| obstacles | {big['n']} |",
        f"| building the World [s] (excluded) | {float(big['world_s']):.1f} |",  # type: ignore[arg-type]
        f"| PreparedWorld (raw polygons, STRtrees) [ms] | {float(big['prepare_ms']):.0f} |",  # type: ignore[arg-type]
        f"| first query [ms] | {float(big['cold_ms']):.2f} |",  # type: ignore[arg-type]
        f"| query, median of 5 [ms] | {float(big['warm_ms']):.2f} |",  # type: ignore[arg-type]
        f"| segments of the answer | {big['segments']} |",
        f"| RSS after the World / peak [MB] | {float(big['world_mb']):.0f} / {float(big['peak_mb']):.0f} |",  # type: ignore[arg-type]
    ]
    return lines


def lazy_count(n: int, seed: int, density: float) -> list[str]:
    """What lazy edge evaluation would check (docs/planner.md, "Limits").

    Runs the cold query once, counting the legs the planner's preparation sends to the collision check,
    then the same search again (warm, same expansions) and, at every expanded node, computes the
    exact f = g + arc + leg + |arrival - goal| of its legs to *every* circle (tangent, both cones,
    within the node's free turning budget; no visibility bound). A lazy A* that keeps exactness has
    to collision-check every distinct leg with f < L*: without the bound, all of them; with the
    bound, those of the planner's checked legs that have f < L*.
    """
    from turnpath_hil.geometry import ccw_delta, directed_tangents
    from turnpath_hil.planner import turning_points as tpm

    case = scale_case(n, seed, density)
    pw = PreparedWorld(case.world, case.R)
    s, t = np.array(case.start), np.array(case.goal)
    field_clear = pw.field.segments_clear
    sent: set[tuple[float, ...]] = set()
    stats = {"calls": 0, "legs": 0, "clear": 0, "cpu": 0.0}

    def counting(a: np.ndarray, b: np.ndarray, R: float, tol: float = 1e-9) -> np.ndarray:
        c1 = time.process_time()
        ok = field_clear(a, b, R, tol)
        stats["cpu"] += time.process_time() - c1
        stats["calls"] += 1
        stats["legs"] += len(ok)
        stats["clear"] += int(ok.sum())
        ab = np.round(np.hstack([np.reshape(a, (-1, 2)), np.reshape(b, (-1, 2))]), 9)
        sent.update(map(tuple, ab.tolist()))
        return ok

    pw.field.segments_clear = counting  # type: ignore[method-assign]
    c0 = time.process_time()
    found = tpm._search(pw, s, t)
    cold_cpu = time.process_time() - c0
    pw.field.segments_clear = field_clear  # type: ignore[method-assign]
    if found is None:
        return [f"scale_{n}/seed{seed}: no path"]
    nodes, key = found
    L_star = nodes[key].g
    dc = pw.circles
    low: dict[tuple[int, int, int, int], tuple[float, ...]] = {}
    per_node: list[int] = []
    pairs: set[tuple[int, int]] = set()

    def on_expand(node: tpm._Node, budget: float) -> None:
        i, oi = node.circle, node.orient
        pairs.add((i, oi))
        ci, ri = dc.centers[i], float(dc.radii[i])
        # A cheap lower bound of f first (|t2 - t1| >= |c_j - c_i| - ρ_i - ρ_j), exact f after.
        dij = np.hypot(*(dc.centers - ci).T)
        djt = np.hypot(*(dc.centers - t).T)
        cand = np.flatnonzero(node.g + dij - ri - 2 * dc.radii + djt < L_star)
        cand = cand[cand != i]
        j = np.concatenate([cand, cand])
        o2 = np.concatenate([np.ones(len(cand), dtype=np.int64), -np.ones(len(cand), dtype=np.int64)])
        src = np.broadcast_to(ci, (len(j), 2))
        t1, t2, ok = directed_tangents(src, np.full(len(j), oi * ri), dc.centers[j], o2 * dc.radii[j])
        dep = np.arctan2(t1[:, 1] - ci[1], t1[:, 0] - ci[0])
        arr = np.arctan2(t2[:, 1] - dc.centers[j, 1], t2[:, 0] - dc.centers[j, 0])
        ok &= tpm._in_cone(dep, dc.cone_start[[i]], dc.cone_sweep[[i]])
        ok &= tpm._in_cone(arr, dc.cone_start[j], dc.cone_sweep[j])
        sweep = ccw_delta(node.arrive_angle, dep) if oi > 0 else ccw_delta(dep, node.arrive_angle)
        ok &= sweep <= budget + tpm.ANG_TOL
        f = node.g + ri * sweep + np.hypot(*(t2 - t1).T) + np.hypot(*(t2 - t).T)
        sel = np.flatnonzero(ok & (f < L_star))
        per_node.append(len(sel))
        ab = np.round(np.hstack([t1[sel], t2[sel]]), 9).tolist()
        for k, jk, ok2 in zip(range(len(sel)), j[sel].tolist(), o2[sel].tolist(), strict=True):
            low.setdefault((i, oi, jk, ok2), tuple(ab[k]))

    again = tpm._search(pw, s, t, on_expand=on_expand)
    assert again is not None and abs(again[0][again[1]].g - L_star) < 1e-9
    legs = np.array(list(low.values())).reshape(-1, 4)
    clear = int(field_clear(legs[:, :2], legs[:, 2:], pw.R, tpm.TOL).sum()) if len(legs) else 0
    pn = np.array(per_node)
    with_bound = len(sent & set(low.values()))
    return [
        f"| scene | scale_{n}/seed{seed}, density {density} |",
        "|---|---|",
        f"| cold query CPU [ms] | {cold_cpu * 1e3:.0f} |",
        f"| L* / straight line | {L_star / float(np.hypot(*(t - s))):.4f} |",
        f"| nodes expanded / distinct (circle, winding) pairs | {len(pn)} / {len(pairs)} |",
        f"| planner: legs collision-checked (calls, clear, CPU [ms]) | {stats['legs']} ({stats['calls']}, "
        f"{stats['clear']}, {stats['cpu'] * 1e3:.0f}) |",
        f"| legs with f < L* per expanded node (median / mean / p90 / max) | {np.median(pn):.1f} / "
        f"{pn.mean():.1f} / {np.percentile(pn, 90):.0f} / {pn.max()} |",
        f"| nodes without any leg of f < L* | {int((pn == 0).sum())} |",
        f"| lazy, no visibility bound: distinct legs to check (clear) | {len(low)} ({clear}) |",
        f"| lazy, bound kept: the planner's checked legs with f < L* | {with_bound} |",
    ]


def answers(path: Path) -> list[str]:
    """Every answer, to the last bit, of 41 scenes cold and warm, written to ``path`` as JSON.

    Random fields of 60-2,000 obstacles (density 2.5) and every scenario file with a goal; per
    scene the length as ``float.hex`` and the ``repr`` of every segment (or the no-path reason).
    Two trees' files compare equal with ``cmp`` when a change keeps the planner's answers.
    """
    cases = []
    for n, seeds in ((60, range(5)), (200, range(4)), (500, range(2)), (1000, (1000,)), (2000, (2000, 3000))):
        for seed in seeds:
            c = scale_case(n, seed, 2.5)
            cases.append((f"random {n} seed {seed}", c.world, c.start, c.goal, c.R))
    for f in sorted(SC.glob("**/*.yaml")):
        try:
            sc = load_scenario(f)
        except TurnpathError:  # the files that are meant to be refused
            continue
        for robot in sc.robots:
            if robot.goal is not None:
                label = str(f.relative_to(REPO)) + ("" if len(sc.robots) == 1 else f"/{robot.name}")
                start = (robot.start.x, robot.start.y)
                cases.append((label, sc.world, start, robot.goal, sc.safety_radius))

    def key(res: PlannedPath | NoPath) -> list[object]:
        if isinstance(res, PlannedPath):
            return [res.length.hex(), [repr(sg) for sg in res.segments]]
        return [res.reason]

    out = {}
    for name, world, s, g, R in cases:
        pw = PreparedWorld(world, R)
        out[name] = [key(plan_path(world, s, g, R, prepared=pw)), key(plan_path(world, s, g, R, prepared=pw))]
    path.write_text(json.dumps(out, indent=0))
    return [f"{len(out)} scenes, cold and warm, written to {path}"]


def free_space_split(n: int, seed: int, density: float) -> list[str]:
    """CPU time of a cold query on a scale scene, and of the raw free space alone (what a "no
    path" answer builds for its reason), each on its own new PreparedWorld."""
    case = scale_case(n, seed, density)
    pw = PreparedWorld(case.world, case.R)
    c0 = time.process_time()
    res = plan_path(case.world, case.start, case.goal, case.R, prepared=pw)
    cold = (time.process_time() - c0) * 1e3
    fresh = PreparedWorld(case.world, case.R)
    c0 = time.process_time()
    fresh.raw_free_space()
    space = (time.process_time() - c0) * 1e3
    kind = type(res).__name__
    return [f"{n} obstacles seed {seed}: {kind}, cold {cold:.0f} ms CPU, raw free space {space:.0f} ms CPU"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-ompl", dest="ompl", action="store_false", help="skip OMPL even if installed")
    ap.add_argument("--ompl-budget", type=float, default=1.0, help="OMPL time budget per query [s]")
    ap.add_argument("--repeats", type=int, default=40, help="warm repetitions per case")
    ap.add_argument("--seeds", type=int, default=5, help="random scenes per obstacle count")
    ap.add_argument("--ref-scenes-200", type=int, default=1, help="random-200 scenes given to the reference")
    ap.add_argument("--scale", action="store_true", help="only the scaling table")
    ap.add_argument("--scale-seeds", type=int, default=3, help="scenes per size up to 2,000")
    ap.add_argument("--scale-big-seeds", type=int, default=1, help="scenes per size for 5,000 and 10,000")
    ap.add_argument("--compare-up-to", type=int, default=500, help="largest size also run exhaustively")
    ap.add_argument("--no-line", dest="line", action="store_false", help="skip the 650k straight line")
    ap.add_argument("--density", type=float, default=SCALE_DENSITY, help="scaling family [obstacles/m²]")
    ap.add_argument("--one", nargs=2, type=int, metavar=("N", "SEED"), help=argparse.SUPPRESS)
    ap.add_argument("--exhaustive", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument(
        "--lazy-count", nargs=2, type=int, metavar=("N", "SEED"), help="what lazy edges would check"
    )
    ap.add_argument(
        "--answers", type=Path, metavar="FILE", help="write every answer of 41 scenes (A/B check)"
    )
    ap.add_argument(
        "--free-space",
        nargs=2,
        type=int,
        metavar=("N", "SEED"),
        help="cold query vs the no-path reason's free space",
    )
    args = ap.parse_args()
    if args.free_space:
        print("\n".join(free_space_split(args.free_space[0], args.free_space[1], args.density)))
        return 0
    if args.answers:
        print("\n".join(answers(args.answers)))
        return 0
    if args.lazy_count:
        print("\n".join(lazy_count(args.lazy_count[0], args.lazy_count[1], args.density)))
        return 0
    if args.one:
        print(json.dumps(scale_one(args.one[0], args.one[1], args.exhaustive, args.density)))
        return 0
    if args.scale:
        table = scale_table(
            args.scale_seeds, args.scale_big_seeds, args.compare_up_to, args.density, args.line
        )
        print("\n".join(table))
        return 0
    if args.ompl and not ompl_available():
        print("OMPL not available")
        args.ompl = False
    # Warm up imports and numpy/shapely code paths outside the timings.
    warm_case = load_cases([SC / "paper" / "fig9a.yaml"])[0]
    time_tp(warm_case, 5)
    lines = [
        "| family | planner | success | no-path right | length / exact (median / max) | min clearance / R "
        "| median time [ms] (cold) | median warm [ms] | note |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for family, paths in FAMILIES.items():
        print(family, file=sys.stderr, flush=True)
        lines += fmt_rows(family, bench_family(load_cases(paths), args))
    growth: dict[str, dict[int, float]] = {"tp cold": {}, "tp warm": {}, "reference": {}}
    for n in RANDOM:
        print(f"random {n}", file=sys.stderr, flush=True)
        cases = random_cases(n, args.seeds)
        rows = bench_family(cases, args, None if n <= 50 else args.ref_scenes_200)
        lines += fmt_rows(f"random {n}", rows)
        growth["tp cold"][n] = statistics.median(rows[0].times_ms)
        growth["tp warm"][n] = statistics.median(rows[0].warm_ms)
        if rows[1].times_ms:
            growth["reference"][n] = statistics.median(rows[1].times_ms)
    lines += [
        "",
        "| planner | 10 obstacles [ms] | 50 [ms] | 200 [ms] | growth exponent k (t ~ n^k) |",
        "|---|---|---|---|---|",
    ]
    for name, pts in growth.items():
        ns = sorted(pts)
        cells = [f"{pts[n]:.2f}" if n in pts else "-" for n in RANDOM]
        k = f"{fit_exponent(ns, [pts[n] for n in ns]):.2f}" if len(ns) >= 2 else "-"
        lines.append(f"| {name} | {' | '.join(cells)} | {k} |")
    print("\n".join(lines), flush=True)
    sys.stdout.flush()
    sys.stderr.flush()
    if args.ompl:
        # OMPL's nanobind module prints spurious "leaked instance" reports at interpreter exit.
        os._exit(0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
