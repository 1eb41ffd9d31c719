"""The ``turnpath-hil`` command: one sub-command per process or job.

turnpath-hil run SCENARIO        the closed loop: simulator + planner + controller
turnpath-hil plan SCENARIO       plan once and print / draw the path (no simulator)
turnpath-hil sim SCENARIO        the PyBullet simulator process alone
turnpath-hil planner [SCENARIO]  the planner service alone
turnpath-hil controller          the controller process alone
turnpath-hil scenarios           list the bundled scenarios (SCENARIO may be one's name), or copy them out

``python -m turnpath_hil`` is the same command.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import importlib
import logging
import os
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from turnpath_hil.launcher import PARENT_ENV  # the launcher's package file only: no imports

__all__ = ["main"]

#: sub-command -> module with ``add_parser(subparsers)``; imported lazily so ``plan`` loads no pybullet.
COMMANDS = {
    "run": "turnpath_hil.commands.run",
    "plan": "turnpath_hil.commands.plan",
    "sim": "turnpath_hil.commands.sim",
    "planner": "turnpath_hil.commands.planner",
    "controller": "turnpath_hil.commands.controller",
    "goal": "turnpath_hil.commands.goal",
    "record": "turnpath_hil.commands.record",
    "report": "turnpath_hil.commands.report",
    "replay": "turnpath_hil.commands.replay",
    "view": "turnpath_hil.commands.view",
    "sweep": "turnpath_hil.commands.sweep",
    "ros2": "turnpath_hil.commands.ros2",
    "scenarios": "turnpath_hil.commands.scenarios",
}


def tie_to_parent() -> None:
    """Die with the launcher: when ``TURNPATH_HIL_PARENT_PID`` is set, ask the kernel for SIGTERM
    once that parent is gone (Linux ``PR_SET_PDEATHSIG``, so SIGKILL of the launcher too), and
    exit at once if it is gone already (it died between fork and this call)."""
    expected = os.environ.get(PARENT_ENV)
    if not expected:
        return
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass  # no prctl: the launcher's own stop is all there is
    if str(os.getppid()) != expected:
        os._exit(0)


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad flag is one line on stderr (and exit 2), not a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def log_level(text: str) -> str:
    level = text.upper()
    if level not in ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"):
        raise argparse.ArgumentTypeError(f"must be DEBUG, INFO, WARNING, ERROR or CRITICAL, got {text!r}")
    return level


def command_of(argv: Sequence[str]) -> str | None:
    """The sub-command named in ``argv`` (its first word that is one), before any parsing."""
    return next((a for a in argv if a in COMMANDS), None)


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    from turnpath_hil import __version__

    parser = OneLineParser(prog="turnpath-hil", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"turnpath-hil {__version__}")
    parser.add_argument(
        "--log-level", type=log_level, default="WARNING", help="DEBUG, INFO, WARNING (default), ERROR"
    )
    parser.add_argument(
        "--package-path",
        action="append",
        default=[],
        metavar="DIR",
        help="where package:// mesh URIs of a ROS URDF are looked up, before $ROS_PACKAGE_PATH"
        " (repeatable; the processes `run` starts inherit it)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = command_of(argv)
    lazy = wanted is not None or "--version" in argv  # `--version` alone imports no command
    for name, module in COMMANDS.items():
        if lazy and name != wanted:
            sub.add_parser(name)  # listed in help, parsed only when chosen
            continue
        try:
            importlib.import_module(module).add_parser(sub)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            sub.add_parser(name, help="(not available in this build)")
    return parser


#: Sub-commands whose process ends with ``os._exit`` as soon as the command returned: by then it
#: has closed what it owns (sessions, files, its children), and the interpreter's own teardown of
#: numpy, PyBullet and zenoh took 0.1-0.2 s of every run's shut-down (and could hang on a thread
#: a bounded close gave up on).
FAST_EXIT = frozenset({"sim", "planner", "controller", "record", "ros2", "run"})


def main(argv: Sequence[str] | None = None) -> int:
    """Run one sub-command; its exit code. Ctrl-C at any point (imports, parsing, the command)
    ends with 130 (128 + SIGINT) and no traceback. As a process (``argv`` None), the commands of
    :data:`FAST_EXIT` end the process here."""
    try:
        code = _main(argv)
    except KeyboardInterrupt:
        code = 130
    except BrokenPipeError:  # stdout closed early (`| head`): no traceback at exit either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 1
    if argv is None and command_of(sys.argv[1:]) in FAST_EXIT:
        _exit_now(code)
    return code


def _exit_now(code: int) -> NoReturn:
    logging.shutdown()  # flush the log handlers
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed or broken stream: nothing left to say
            stream.flush()
    os._exit(code)


def _main(argv: Sequence[str] | None) -> int:
    if argv is None:
        tie_to_parent()  # a child of `run` dies with its launcher, SIGKILL included
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_list)
    args = parser.parse_args(args_list)
    if args.package_path:  # through the environment, so every child of `run` looks there too
        known = os.environ.get("ROS_PACKAGE_PATH", "")
        os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join([*args.package_path, *([known] if known else [])])
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s: %(message)s"
    )
    # Each command module either sets a ``handler`` default or exposes ``run_<command>(args)``.
    handler = getattr(args, "handler", None)
    if handler is None:
        module = importlib.import_module(COMMANDS[args.command])
        handler = getattr(module, f"run_{args.command}", None)
    if handler is None:
        parser.error(f"{args.command} is not available in this build")
    return int(handler(args))


if __name__ == "__main__":
    sys.exit(main())
