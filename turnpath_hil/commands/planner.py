"""The planner service process (``turnpath-hil planner [SCENARIO]``).

Gets the world from the simulator's world service (or a scenario file), listens for goals and
the robot's odometry, publishes turning-point paths on the robot's path key (whole) and on its
path part keys (in parts of at most 1800 bytes, for small clients), answers plan queries, and
answers queries on the path key and the part keys with the latest path. The flags' defaults are
:class:`~turnpath_hil.planner.service.PlannerConfig`'s; the process is
:func:`turnpath_hil.nodes.planner_node.main`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from turnpath_hil.argtypes import positive_float
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args, keys_from_args

__all__ = ["add_parser", "run_planner"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from turnpath_hil.planner.service import PlannerConfig

    defaults = PlannerConfig()
    p = subparsers.add_parser(
        "planner", help="the turning-point planner service process", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "scenario",
        nargs="?",
        type=Path,
        default=None,
        help="read the world from this file (or bundled scenario name) instead of the simulator's"
        " world service",
    )
    p.add_argument(
        "--world-poll",
        type=positive_float,
        default=defaults.poll_s,
        metavar="S",
        help="ask the world service and publish the status every S wall seconds"
        f" (default {defaults.poll_s:g})",
    )
    p.add_argument(
        "--world-timeout",
        type=positive_float,
        default=defaults.world_timeout_s,
        metavar="S",
        help="give a world request up after S wall seconds without an answer"
        f" (default {defaults.world_timeout_s:g})",
    )
    add_bus_arguments(p, listen_by_default=False)
    p.set_defaults(handler=run_planner)
    return p


def run_planner(args: argparse.Namespace) -> int:
    from turnpath_hil.bus.messages import WorldMessage
    from turnpath_hil.errors import TurnpathError
    from turnpath_hil.planner.service import PlannerConfig

    world: WorldMessage | None = None
    if args.scenario is not None:
        from turnpath_hil.bus.convert import check_world_message, world_message
        from turnpath_hil.scenario import load_scenario  # only with a file: yaml, URDFs

        try:
            scenario = load_scenario(args.scenario)
            check_world_message(scenario)
            world = world_message(scenario)
        except TurnpathError as exc:
            print(f"turnpath-hil planner: {exc}", file=sys.stderr)
            return 2
    config = PlannerConfig(poll_s=args.world_poll, world_timeout_s=args.world_timeout)
    from turnpath_hil.nodes.planner_node import main

    return main(keys_from_args(args), bus_config_from_args(args, listen_by_default=False), config, world)
