"""``turnpath-hil scenarios``: the bundled scenarios by name, or ``--copy DIR`` to edit copies.

Every command that takes a scenario file also takes one of these names (``turnpath-hil run
paper/fig9a``); ``sweep`` also takes a bundled folder (``turnpath-hil sweep paper``).

Exit codes: 0 listed or copied, 2 the copy was refused (a file exists, or DIR cannot be written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from turnpath_hil import bundled
from turnpath_hil.text import printable

__all__ = ["add_parser", "run_scenarios"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``scenarios`` on the ``turnpath-hil`` sub-command parser."""
    p = subparsers.add_parser(
        "scenarios",
        help="list the bundled scenarios (their names work as SCENARIO), or copy them out",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument(
        "--copy",
        type=Path,
        metavar="DIR",
        help="copy every bundled scenario (and the files they reference) into DIR, as DIR/paper/fig9a.yaml",
    )
    p.add_argument("--force", action="store_true", help="with --copy: overwrite files that exist in DIR")
    return p


def run_scenarios(args: argparse.Namespace) -> int:
    """List (name, description) or copy; see the module docstring for the exit codes."""
    if args.force and args.copy is None:
        print("turnpath-hil scenarios: --force needs --copy DIR", file=sys.stderr)
        return 2
    if args.copy is not None:
        return _copy(args.copy, overwrite=args.force)
    found = bundled.scenario_files()
    width = max(map(len, found), default=0)
    for name, path in found.items():
        print(f"{name:<{width}}  {bundled.scenario_description(path)}".rstrip())
    return 0


def _copy(dest: Path, *, overwrite: bool) -> int:
    try:
        written = bundled.copy_scenarios(dest, overwrite=overwrite)
    except FileExistsError as exc:
        print(f"turnpath-hil scenarios: --copy: {printable(str(exc))}; pass --force to overwrite",
              file=sys.stderr)  # fmt: skip
        return 2
    except OSError as exc:
        print(f"turnpath-hil scenarios: --copy {printable(str(dest))}: {exc}", file=sys.stderr)
        return 2
    count = sum(f.suffix in bundled.SCENARIO_SUFFIXES for f in written)
    example = dest / "paper" / "fig9a.yaml"
    print(f"copied {count} scenarios ({len(written)} files) to {dest}")
    if example in written:
        print(f"run one: turnpath-hil run {example}")
    return 0
