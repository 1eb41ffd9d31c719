"""The bus flags every process's command shares: endpoints, Zenoh config file, key prefix, robot
namespace; and the :class:`~turnpath_hil.bus.BusConfig` and :class:`~turnpath_hil.bus.Keys` they
give."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from turnpath_hil.bus.keys import DEFAULT_PREFIX, DEFAULT_ROBOT, Keys
from turnpath_hil.bus.session import DEFAULT_ENDPOINT, BusConfig

__all__ = ["add_bus_arguments", "bus_config_from_args", "keys_from_args"]


def add_bus_arguments(
    parser: argparse.ArgumentParser, *, listen_by_default: bool, robot: bool = True
) -> None:
    """The flags every node shares: endpoints, config file, key prefix and (unless ``robot`` is
    False: the tools that take every robot, such as ``record``) the robot namespace."""
    g = parser.add_argument_group("bus (Eclipse Zenoh)")
    default = "listens on" if listen_by_default else "connects to"
    g.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        default=None,
        help=f"endpoint to listen on (repeatable); by default this process {default} {DEFAULT_ENDPOINT}",
    )
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        default=None,
        help="endpoint to connect to (repeatable)",
    )
    g.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        default=None,
        help="Zenoh JSON5 config file; replaces --listen/--connect and the loopback defaults",
    )
    g.add_argument("--prefix", default=DEFAULT_PREFIX, help=f"key prefix (default {DEFAULT_PREFIX})")
    if robot:
        g.add_argument("--robot", default=DEFAULT_ROBOT, help=f"robot namespace (default {DEFAULT_ROBOT})")


def bus_config_from_args(args: argparse.Namespace, *, listen_by_default: bool) -> BusConfig:
    """The endpoints the flags name; without any, the loopback default (listen or connect)."""
    listen: Sequence[str] = args.listen or ()
    connect: Sequence[str] = args.connect or ()
    if not listen and not connect:
        listen, connect = ((DEFAULT_ENDPOINT,), ()) if listen_by_default else ((), (DEFAULT_ENDPOINT,))
    return BusConfig(listen=tuple(listen), connect=tuple(connect), config_file=args.zenoh_config)


def keys_from_args(args: argparse.Namespace) -> Keys:
    """The keys of ``--prefix`` and ``--robot``."""
    return Keys(args.prefix, args.robot)
