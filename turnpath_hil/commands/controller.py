"""``turnpath-hil controller``: the controller process's flags, turned into its typed config.

Every default comes from :class:`~turnpath_hil.nodes.controller_node.ControllerConfig` (the cruise
speed from :class:`~turnpath_hil.control.ControlParams`). The process itself is
:func:`turnpath_hil.nodes.controller_node.main`.

Exit codes: 0 on a clean stop, 2 on a bad robot description, 1 when the bus cannot start.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from turnpath_hil.argtypes import positive_float
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args, keys_from_args
from turnpath_hil.control import ControlParams
from turnpath_hil.nodes.controller_node import ControllerConfig, main

__all__ = ["add_parser", "config_from_args", "run_controller"]

_DEFAULTS = ControllerConfig()


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``controller`` on the CLI's sub-parsers."""
    d = _DEFAULTS
    p = subparsers.add_parser(
        "controller",
        help="the turning-mode path-following controller process",
        description="The controller process: path + odometry in, wheel commands out.",
    )
    add_bus_arguments(p, listen_by_default=False)
    p.add_argument(
        "--urdf",
        type=Path,
        default=d.urdf,
        help="robot description; default: ask the simulator's robot service P/N/srv/robot",
    )
    p.add_argument(
        "--wheel-joints",
        nargs=2,
        default=d.wheel_joints,
        metavar=("LEFT", "RIGHT"),
        help="with --urdf: the wheel joints' names (default: found by their lateral axes)",
    )
    p.add_argument(
        "--max-wheel-speed",
        type=positive_float,
        default=d.max_wheel_speed_rad_s,
        metavar="RAD_S",
        help="with --urdf: the wheel speed limit instead of the URDF's [rad/s]",
    )
    p.add_argument(
        "--pose-source",
        choices=("odom", "ground_truth"),
        default=d.pose_source,
        help="follow the wheel-odometry pose (default, like a real robot) or the simulator's ground truth",
    )
    p.add_argument(
        "--speed",
        type=positive_float,
        default=d.speed_m_s,
        help=f"cruise speed [m/s] (default {d.speed_m_s:g})",
    )
    p.add_argument(
        "--control-hz",
        type=positive_float,
        default=d.control_hz,
        help="the simulator's control rate [Hz] (default: from the robot service, "
        f"{1.0 / ControlParams.dt_s:g} with --urdf)",
    )
    p.set_defaults(handler=run_controller)
    return p


def config_from_args(args: argparse.Namespace) -> ControllerConfig:
    """The controller's config from the flags."""
    return ControllerConfig(
        speed_m_s=args.speed,
        pose_source=args.pose_source,
        control_hz=args.control_hz,
        urdf=args.urdf,
        wheel_joints=tuple(args.wheel_joints) if args.wheel_joints is not None else None,
        max_wheel_speed_rad_s=args.max_wheel_speed,
    )


def run_controller(args: argparse.Namespace) -> int:
    """``turnpath-hil controller``: :func:`turnpath_hil.nodes.controller_node.main` with the flags."""
    return main(
        config_from_args(args), bus_config_from_args(args, listen_by_default=False), keys_from_args(args)
    )
