"""``turnpath-hil record PATH``: the flags of the recorder process (:mod:`turnpath_hil.nodes.recorder`).

``PATH.mcap`` is the file; any other ``PATH`` is a new rosbag2 directory. The bus flags default to
a client of ``tcp/127.0.0.1:7447`` under the prefix ``turnpath``, as
:class:`~turnpath_hil.nodes.recorder.RecorderConfig` has them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from turnpath_hil.argtypes import recording_problem
from turnpath_hil.bus import Keys
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args
from turnpath_hil.text import printable

if TYPE_CHECKING:
    from turnpath_hil.nodes.recorder import RecorderConfig

__all__ = ["add_parser", "config_from_args", "run_record"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from turnpath_hil.nodes import recorder

    p = subparsers.add_parser(
        "record",
        help="record every bus message of a running network into an MCAP file",
        description=(recorder.__doc__ or "").splitlines()[0],
    )
    p.add_argument(
        "file", type=Path, metavar="PATH", help="PATH.mcap, or any other PATH: a new rosbag2 directory"
    )
    add_bus_arguments(p, listen_by_default=False, robot=False)
    p.set_defaults(handler=run_record)
    return p


def config_from_args(args: argparse.Namespace) -> RecorderConfig:
    """The validated :class:`~turnpath_hil.nodes.recorder.RecorderConfig`; ``ValueError`` names
    the flag or the file and what is wrong."""
    from turnpath_hil.nodes.recorder import RecorderConfig

    try:
        keys = Keys(args.prefix)
    except ValueError as exc:
        raise ValueError(f"--prefix: {exc}") from None
    problem = recording_problem(args.file)
    if problem:
        raise ValueError(f"{printable(str(args.file))}: {problem}")
    return RecorderConfig(file=args.file, keys=keys, bus=bus_config_from_args(args, listen_by_default=False))


def run_record(args: argparse.Namespace) -> int:
    """0 when the file was finished (RunEnd or a signal), 1 when the bus failed, 2 for bad input."""
    try:
        import turnpath_hil.record.mcapfile  # noqa: F401  (the record extra: mcap, rosbags)
    except ModuleNotFoundError as exc:
        print(f"turnpath-hil record: needs {exc.name}: pip install 'turnpath-hil[record]'", file=sys.stderr)
        return 2
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"turnpath-hil record: {exc}", file=sys.stderr)
        return 2
    from turnpath_hil.nodes.recorder import main

    return main(config)
