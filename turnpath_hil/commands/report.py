"""``turnpath-hil report FILE.mcap``: the run's summary, recomputed from a recording alone.

Same outcome and metrics as the run's own summary (:mod:`turnpath_hil.record.summary`); prints it
as ``run`` does (``--json``: one object). Exit 0 when every check passed, 1 when one failed, 2 for
a file that is not a complete turnpath-hil recording of a run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from turnpath_hil.text import printable

__all__ = ["add_parser", "run_report"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "report",
        help="recompute a run's summary from its MCAP recording",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("file", type=Path, metavar="PATH", help="a recording: PATH.mcap or a rosbag2 directory")
    p.add_argument("--json", action="store_true", help="print one JSON object, as run --json does")
    p.set_defaults(handler=run_report)
    return p


def run_report(args: argparse.Namespace) -> int:
    try:
        from turnpath_hil.record.mcapfile import RecordingError, read_recording
        from turnpath_hil.record.summary import summary_of
    except ModuleNotFoundError as exc:
        print(f"turnpath-hil report: needs {exc.name}: pip install 'turnpath-hil[record]'", file=sys.stderr)
        return 2
    try:
        summary = summary_of(read_recording(args.file))
    except RecordingError as exc:
        print(f"turnpath-hil report: {printable(str(exc))}", file=sys.stderr)
        return 2
    # The launcher's own formatting, so that the two summaries print alike.
    from turnpath_hil.verdict import summary_json, summary_text

    if args.json:
        print(summary_json(summary))
    else:
        print(summary_text(summary))
    return 0 if summary.passed else 1
