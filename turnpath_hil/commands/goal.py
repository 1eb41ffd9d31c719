"""``turnpath-hil goal X Y``: send a goal to a running planner and print the path that answers it.

For the standalone set-up (``turnpath-hil sim``, ``planner`` and ``controller`` started by hand):
the goal goes out on the robot's goal key, resent until the planner's path with the same
``goal_seq`` arrives (or the timeout); the controller then drives it.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time

from turnpath_hil.argtypes import finite_float, positive_float
from turnpath_hil.bus import RejectCounter, encode, open_session
from turnpath_hil.bus.messages import GoalRequest, PathMessage
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args, keys_from_args
from turnpath_hil.errors import TurnpathError
from turnpath_hil.nodes.common import declare_publisher

__all__ = ["add_parser", "run_goal"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "goal",
        help="send a goal to a running planner and print its path",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("x", type=finite_float, help="goal x [m]")
    p.add_argument("y", type=finite_float, help="goal y [m]")
    p.add_argument(
        "--timeout", type=positive_float, default=10.0, help="wall seconds to wait for the path (default 10)"
    )
    p.add_argument("--json", action="store_true", help="print the path message as JSON")
    add_bus_arguments(p, listen_by_default=False)
    p.set_defaults(handler=run_goal)
    return p


def run_goal(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.x) and math.isfinite(args.y)):
        print(f"turnpath-hil goal: the goal must be finite, got ({args.x}, {args.y})", file=sys.stderr)
        return 2
    keys = keys_from_args(args)
    seq = time.time_ns() // 1000 % (2**31)  # tells this goal's answer apart from earlier ones
    got: list[PathMessage] = []
    arrived = threading.Event()
    decode = RejectCounter("goal").decoder(PathMessage, keys.path)

    def on_path(sample) -> None:
        msg = decode(sample.payload.to_bytes())
        if msg is not None and msg.goal_seq == seq:
            got.append(msg)
            arrived.set()

    cfg = bus_config_from_args(args, listen_by_default=False)
    try:
        with open_session(cfg) as session:
            sub = session.declare_subscriber(keys.path, on_path)
            put = declare_publisher(session, keys.goal)
            deadline = time.monotonic() + args.timeout
            while not arrived.is_set() and time.monotonic() < deadline:
                put(encode(GoalRequest(args.x, args.y, seq=seq)))  # resent until the planner answers
                arrived.wait(min(1.0, max(deadline - time.monotonic(), 0.0)))
            sub.undeclare()
    except TurnpathError as exc:
        print(f"turnpath-hil goal: {exc}", file=sys.stderr)
        return 1
    if not got:
        print(
            f"turnpath-hil goal: no planner answered on {keys.goal} within {args.timeout:g} s",
            file=sys.stderr,
        )
        return 1
    path = got[0]
    if args.json:
        print(encode(path).decode())
    elif path.status == "ok":
        print(
            f"path seq {path.seq}: {path.length:.3f} m, {len(path.turning_points)} turning points, "
            f"min clearance {path.min_clearance:.3f} m (R = {path.safety_radius:.3f} m)"
        )
    else:
        print(f"no path ({path.reason})")
    return 0 if path.status == "ok" else 1
