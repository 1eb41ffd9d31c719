"""``turnpath-hil replay FILE.mcap``: a recording's bus traffic put back on the bus.

Publishes every raw message of the recording on its key, in the recorded order, paced by the
recorded sim-time log times (``--rate`` times real time; ``--fast``: as fast as it can), under
``--prefix`` (default: the recorded one). It also answers the world service
(``P/sim/srv/world``) with the recorded world, so a viewer, a recorder or a planner finds its
world. ``--keys PATTERN`` (repeatable, shell-style, relative to the prefix, e.g. ``'*/odom'``)
replays only the matching keys: to test a planner against recorded odometry, replay
``'*/odom'`` and ``'sim/clock'`` only. ``--wait-for KEY`` waits for a liveliness token (relative
to the prefix, e.g. ``alive/recorder``) before the first message. Listens on
``tcp/127.0.0.1:7447`` by default, like the simulator it stands in for.
"""

from __future__ import annotations

import argparse
import fnmatch
import logging
import sys
import threading
import time
from pathlib import Path

import zenoh

from turnpath_hil.argtypes import positive_float
from turnpath_hil.bus import Keys, open_session
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args
from turnpath_hil.errors import Interrupted, NodeError
from turnpath_hil.nodes.common import install_stop_signals, wait_for_liveliness
from turnpath_hil.text import printable

__all__ = ["add_parser", "run_replay"]

log = logging.getLogger(__name__)


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "replay",
        help="put a recording's bus traffic back on the bus",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("file", type=Path, metavar="PATH", help="a recording: PATH.mcap or a rosbag2 directory")
    p.add_argument("--rate", type=positive_float, default=1.0, help="times real time (default 1)")
    p.add_argument("--fast", action="store_true", help="no pacing: every message as fast as it can")
    p.add_argument("--keys", action="append", default=None, metavar="PATTERN", help="replay only these keys")
    p.add_argument(
        "--wait-for", action="append", default=[], metavar="KEY", help="liveliness token to wait for first"
    )
    p.add_argument(
        "--wait-timeout", type=positive_float, default=60.0, help="wall seconds for --wait-for (default 60)"
    )
    add_bus_arguments(p, listen_by_default=True, robot=False)
    p.set_defaults(prefix=None, handler=run_replay)
    return p


def run_replay(args: argparse.Namespace) -> int:
    """0 when everything was replayed (or a signal stopped it), 1 for a bus failure, 2 for bad input."""
    path = args.file
    try:
        from turnpath_hil.record.mcapfile import RecordingError, read_recording
    except ModuleNotFoundError as exc:
        print(f"turnpath-hil replay: needs {exc.name}: pip install 'turnpath-hil[record]'", file=sys.stderr)
        return 2
    try:
        rec = read_recording(path)
        keys = Keys(args.prefix or rec.prefix)
    except RecordingError as exc:
        print(f"turnpath-hil replay: {printable(str(exc))}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"turnpath-hil replay: --prefix: {exc}", file=sys.stderr)
        return 2
    world_key = f"{rec.prefix}/sim/srv/world"
    world = next((m.payload for m in rec.raw if m.key == world_key), None)
    plan = []
    for m in rec.raw:
        rel = m.key[len(rec.prefix) + 1 :] if m.key.startswith(rec.prefix + "/") else None
        if rel is None or m.key == world_key:
            continue
        if args.keys and not any(fnmatch.fnmatchcase(rel, pat) for pat in args.keys):
            continue
        plan.append((f"{keys.prefix}/{rel}", m.log_ns, m.payload))
    stop = install_stop_signals()
    try:
        with open_session(bus_config_from_args(args, listen_by_default=True), stop=stop) as session:
            queryable = None
            if world is not None:

                def on_world(query: zenoh.Query) -> None:
                    query.reply(query.key_expr, world)

                queryable = session.declare_queryable(keys.sim_service("world"), on_world)
            for token in args.wait_for:
                if not wait_for_liveliness(session, f"{keys.prefix}/{token}", args.wait_timeout, stop):
                    if stop.is_set():
                        return 0
                    print(
                        f"turnpath-hil replay: no liveliness token on {keys.prefix}/{token}", file=sys.stderr
                    )
                    return 1
            sent = _publish(session, plan, 0.0 if args.fast else args.rate, stop)
            log.info("replayed %d of %d messages", sent, len(plan))
            if queryable is not None:
                queryable.undeclare()
    except Interrupted:
        return 0
    except NodeError as exc:
        print(f"turnpath-hil replay: {printable(str(exc))}", file=sys.stderr)
        return 1
    return 0


def _publish(
    session: zenoh.Session, plan: list[tuple[str, int, bytes]], rate: float, stop: threading.Event
) -> int:
    """Put every message, paced by its log time at ``rate`` x real time (0: unpaced); how many were sent."""
    pubs: dict[str, zenoh.Publisher] = {}
    t0_wall = time.monotonic()
    t0_log = plan[0][1] if plan else 0
    for n, (key, log_ns, payload) in enumerate(plan):
        if stop.is_set():
            return n
        if rate > 0:
            due = t0_wall + (log_ns - t0_log) / 1e9 / rate
            wait = due - time.monotonic()
            if wait > 0 and stop.wait(wait):
                return n
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE
            )
        pub.put(payload)
    for pub in pubs.values():
        pub.undeclare()
    return len(plan)
