"""``turnpath-hil plan SCENARIO``: plan once with the turning-point planner; print, JSON or PNG.

Exit codes: 0 a path was found, 1 no path, 2 bad input (the scenario or the arguments).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from typing import Any

from turnpath_hil.argtypes import finite_float
from turnpath_hil.errors import ScenarioError
from turnpath_hil.text import printable

__all__ = ["add_parser", "run_plan"]

log = logging.getLogger(__name__)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``plan`` on the ``turnpath-hil`` sub-command parser."""
    p = subparsers.add_parser(
        "plan",
        help="plan once and print / draw the path (no simulator)",
        description="Plan the shortest path with clearance >= R (seed paper §4, exact) for a scenario.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file, or a bundled one's name")
    p.add_argument(
        "--start", nargs=2, type=finite_float, metavar=("X", "Y"), help="start [m], overrides the file"
    )
    p.add_argument(
        "--goal", nargs=2, type=finite_float, metavar=("X", "Y"), help="goal [m], overrides the file"
    )
    p.add_argument(
        "--robot",
        metavar="NAME",
        default=None,
        help="the robot to plan for (a name from the scenario's robots:); needed when it has several",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (SI units, radians)")
    p.add_argument("--png", metavar="FILE", help="draw the scene and the path into a PNG")
    p.set_defaults(handler=run_plan)
    return p


def _finite_pair(name: str, value: list[float] | None) -> tuple[float, float] | None:
    if value is None:
        return None
    if not all(math.isfinite(v) for v in value):
        raise ScenarioError(f"--{name}: must be finite numbers [m], got {value[0]} {value[1]}")
    return (float(value[0]), float(value[1]))


def run_plan(args: argparse.Namespace) -> int:
    """Load, plan, report. Returns the exit code."""
    from turnpath_hil.planner import NoPath, path_to_json, plan_path, plan_sides
    from turnpath_hil.scenario import load_scenario

    try:
        scenario = load_scenario(args.scenario)  # plans here: no world message to fit on the bus
        robot = scenario.one_robot(args.robot)
        start = _finite_pair("start", args.start) or (robot.start.x, robot.start.y)
        goal = _finite_pair("goal", args.goal) or robot.goal
        if goal is None:
            raise ScenarioError(
                f"{scenario.source or args.scenario}: goal: the file names no goal; pass --goal X Y"
            )
    except ScenarioError as exc:
        print(f"error: {printable(exc)}", file=sys.stderr)
        return 2
    result = plan_path(scenario.world, start, goal, scenario.safety_radius)
    if args.json:
        print(json.dumps(path_to_json(result)))
    elif isinstance(result, NoPath):
        print(f"no path ({result.reason}): {printable(result.detail)} [{result.planning_ms:.2f} ms]")
    else:
        print(
            f"path: {result.length:.3f} m, {len(result.turning_points)} turning points, "
            f"min clearance {result.min_clearance:.3f} m (R = {result.safety_radius:.3f} m), "
            f"{len(result.segments)} segments, {result.planning_ms:.2f} ms"
        )
        for x, y in result.turning_points:
            print(f"  turning point ({x:.3f}, {y:.3f})")
    if args.png:
        from turnpath_hil.viz import draw_scene

        sides = plan_sides(scenario.world, start, goal, scenario.safety_radius)
        candidates = () if sides is None else (sides.left, sides.right)
        draw_scene(
            scenario.world,
            scenario.safety_radius,
            args.png,
            path=None if isinstance(result, NoPath) else result,
            candidates=candidates,
            start=start,
            goal=goal,
            title=scenario.name
            if not isinstance(result, NoPath)
            else f"{scenario.name}: no path ({result.reason})",
        )
        log.info("wrote %s", args.png)
    return 1 if isinstance(result, NoPath) else 0
