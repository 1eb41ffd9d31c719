"""Validated number types for command-line flags: every numeric flag of every subcommand uses one.

argparse turns a ``ValueError`` or :class:`argparse.ArgumentTypeError` raised here into its own
one-line usage error and exit code 2, so ``--control-hz 0``, ``--speed nan`` or ``--timeout soon``
never reach the code behind the flag.

>>> positive_float("0.25")
0.25
>>> positive_float("nan")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: must be a finite number, got 'nan'
>>> non_negative_int("0")
0
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

__all__ = [
    "ALL_TYPES",
    "any_int",
    "finite_float",
    "non_negative_float",
    "non_negative_int",
    "output_problem",
    "port_number",
    "positive_float",
    "positive_int",
    "recording_problem",
]


def _number(text: str, kind: type) -> float | int:
    try:
        value = kind(text)
    except (ValueError, OverflowError):
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number (coordinates)."""
    return float(_number(text, float))


def positive_float(text: str) -> float:
    """A finite number > 0 (rates, speeds, durations)."""
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (noise levels; 0 switches a feature off)."""
    value = finite_float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be zero or a positive finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer > 0 (rates in Hz, counts)."""
    value = int(_number(text, int))
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0 (0 switches a feature off)."""
    value = int(_number(text, int))
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be zero or a positive integer, got {text!r}")
    return value


def any_int(text: str) -> int:
    """Any integer below 2**63 in size (seeds)."""
    value = int(_number(text, int))
    if abs(value) >= 2**63:
        raise argparse.ArgumentTypeError(f"must be an integer below 2**63 in size, got {text!r}")
    return value


def port_number(text: str) -> int:
    """A TCP port, 1-65535 (0 is refused: a port chosen before it is bound can be taken meanwhile)."""
    value = int(_number(text, int))
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a TCP port in 1..65535, got {text!r}")
    return value


def output_problem(target: Path, *, directory: bool = False) -> str | None:
    """None when an output flag's ``target`` can be written, else why not: checked before a run
    starts, so a bad ``--png``/``--record``/``--junit`` is exit 2 and never a changed verdict. A
    ``directory`` is created (and probed) if need be."""
    try:
        if directory:
            target.mkdir(parents=True, exist_ok=True)
            probe = target / f".turnpath-probe-{os.getpid()}"
            probe.write_bytes(b"")
            probe.unlink()
            return None
        parent = target.parent if str(target.parent) else Path(".")
        if target.is_dir():
            return "is a directory"
        if not parent.is_dir():
            return f"its folder {parent} does not exist"
        if not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
            return "is not writable"
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def recording_problem(target: Path) -> str | None:
    """:func:`output_problem` for a ``--record`` target: ``*.mcap`` is a file; any other path a new
    rosbag2 directory (it must not exist yet, as for ``ros2 bag record -o``)."""
    if target.suffix == ".mcap":
        return output_problem(target)
    if target.exists():
        return "already exists (a recording without the .mcap suffix is a new rosbag2 directory)"
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        return f"its folder {parent} does not exist"
    if not os.access(parent, os.W_OK):
        return "is not writable"
    return None


#: Every validator; tests/test_cli_numbers.py checks that no numeric flag uses anything else.
ALL_TYPES = (
    any_int,
    finite_float,
    non_negative_float,
    non_negative_int,
    port_number,
    positive_float,
    positive_int,
)
