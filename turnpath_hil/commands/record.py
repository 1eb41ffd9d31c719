"""``turnpath-hil record PATH``: the flags of the recorder process (:mod:`turnpath_hil.nodes.recorder`).

``PATH.mcap`` is the file; any other ``PATH`` is a new rosbag2 directory. The bus flags default to
a client of ``tcp/127.0.0.1:7447`` under the prefix ``turnpath``, as
:class:`~turnpath_hil.nodes.recorder.RecorderConfig` has them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from turnpath_hil.argtypes import recording_problem
from turnpath_hil.bus import Keys, add_bus_arguments, bus_config_from_args
from turnpath_hil.text import printable

__all__ = ["add_parser", "run_record"]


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


def run_record(args: argparse.Namespace) -> int:
    """0 when the file was finished (RunEnd or a signal), 1 when the bus failed, 2 for bad input."""
    from turnpath_hil.nodes.recorder import RecorderConfig, main

    try:
        import turnpath_hil.record.mcapfile  # noqa: F401  (the record extra: mcap, rosbags)
    except ModuleNotFoundError as exc:
        print(f"turnpath-hil record: needs {exc.name}: pip install 'turnpath-hil[record]'", file=sys.stderr)
        return 2
    try:
        keys = Keys(args.prefix)
    except ValueError as exc:
        print(f"turnpath-hil record: --prefix: {exc}", file=sys.stderr)
        return 2
    problem = recording_problem(args.file)
    if problem:
        print(f"turnpath-hil record: {printable(str(args.file))}: {problem}", file=sys.stderr)
        return 2
    bus = bus_config_from_args(args, listen_by_default=False)
    return main(RecorderConfig(file=args.file, keys=keys, bus=bus))
