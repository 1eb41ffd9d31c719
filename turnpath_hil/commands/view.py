"""``turnpath-hil view``: the flags of the live viewer process (:mod:`turnpath_hil.nodes.viewer`).

Their defaults are :class:`~turnpath_hil.nodes.viewer.ViewerConfig`'s: ``ws://127.0.0.1:8765``
and ``http://127.0.0.1:8765/``, loopback origins only, a client of ``tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import TYPE_CHECKING

from turnpath_hil.argtypes import port_number
from turnpath_hil.bus import Keys
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args

if TYPE_CHECKING:
    from turnpath_hil.nodes.viewer import ViewerConfig

__all__ = ["add_parser", "config_from_args", "origin_arg", "run_view"]


def origin_arg(text: str) -> str:
    """An ``--allow-origin`` value: ``scheme://host[:port]``, or ``scheme://host:*`` for any port."""
    if not re.fullmatch(r"[a-z][a-z0-9+.-]*://[^/\s?#]+", text):
        raise argparse.ArgumentTypeError(
            f"must be an origin such as https://app.foxglove.dev or http://robot.lan:* , got {text!r}"
        )
    return text


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from turnpath_hil.nodes import viewer

    d = viewer.ViewerConfig()
    p = subparsers.add_parser(
        "view",
        help="serve the bus live to Foxglove / Lichtblick and to a page of our own",
        description=(viewer.__doc__ or "").splitlines()[0],
    )
    p.add_argument("--port", type=port_number, default=d.port, help=f"default {d.port}")
    p.add_argument(
        "--host",
        default=d.host,
        help=f"address to serve on (default {d.host}: this machine only; another address exposes"
        " the live bus to that network, unauthenticated)",
    )
    p.add_argument(
        "--allow-origin",
        type=origin_arg,
        action="append",
        default=list(d.allow_origins),
        metavar="ORIGIN",
        help="also accept WebSocket clients from this web origin (repeatable; default: loopback"
        " origins and clients that send none), e.g. https://app.foxglove.dev",
    )
    p.add_argument(
        "--until-run-end",
        action="store_true",
        default=d.until_run_end,
        help="exit once the run's RunEnd has been handed to every client (how run --view starts it)",
    )
    add_bus_arguments(p, listen_by_default=False, robot=False)
    p.set_defaults(handler=run_view)
    return p


def config_from_args(args: argparse.Namespace) -> ViewerConfig:
    """The validated :class:`~turnpath_hil.nodes.viewer.ViewerConfig`; ``ValueError`` names the flag."""
    from turnpath_hil.nodes.viewer import ViewerConfig

    try:
        keys = Keys(args.prefix)
    except ValueError as exc:
        raise ValueError(f"--prefix: {exc}") from None
    return ViewerConfig(
        host=args.host,
        port=args.port,
        allow_origins=tuple(args.allow_origin),
        until_run_end=args.until_run_end,
        keys=keys,
        bus=bus_config_from_args(args, listen_by_default=False),
    )


def run_view(args: argparse.Namespace) -> int:
    """0 after a signal (or the run's end with --until-run-end), 1 when the bus or the server
    failed, 2 for bad input."""
    try:  # the view extra
        import rosbags  # noqa: F401  (the ROS channels' CDR)
        import websockets  # noqa: F401  (the server)

        import turnpath_hil.nodes.foxglove_server
        import turnpath_hil.record.mcapfile
        import turnpath_hil.record.ros  # noqa: F401
    except ModuleNotFoundError as exc:
        print(f"turnpath-hil view: needs {exc.name}: pip install 'turnpath-hil[view]'", file=sys.stderr)
        return 2
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"turnpath-hil view: {exc}", file=sys.stderr)
        return 2
    from turnpath_hil.nodes.viewer import main

    return main(config)
