"""The simulator process (``turnpath-hil sim SCENARIO``): :class:`~turnpath_hil.sim.loop.SimLoop`
on the Zenoh bus, so that a controller cannot tell it from a robot.

Thin shell: it declares the keys, services and the liveliness token, and moves bytes. Zenoh
callbacks only put raw payloads and queries on the loop's bounded :class:`~turnpath_hil.sim.loop.Inbox`;
the loop (``turnpath_hil.sim.loop``: tick gating, deadlines, watchdog, services, decoding and
rejection counting) runs in the main thread and hands its typed outputs back here, where they
are encoded and published or sent as replies. This file keeps the CLI, its flags, the ready-fd
announce and the stop signals.

Every robot of the scenario is served under its own namespace (``Keys(prefix, robot.name)``); a
one-robot scenario under the ``--robot`` namespace.

See ``docs/simulator.md`` for the time model and ``docs/protocol.md`` for keys and messages.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from turnpath_hil.argtypes import non_negative_float, non_negative_int, positive_float, positive_int
from turnpath_hil.bus import (
    Keys,
    add_bus_arguments,
    bus_config_from_args,
    encode,
    open_session,
)
from turnpath_hil.bus.keys import DEFAULT_ROBOT
from turnpath_hil.bus.session import listening_endpoints
from turnpath_hil.errors import Interrupted, NodeError, ScenarioError
from turnpath_hil.nodes.common import install_stop_signals
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.sim.engine import DEFAULT_SOLVER_ITERATIONS
from turnpath_hil.sim.lidar import LidarConfig
from turnpath_hil.sim.loop import (
    ROBOT_SERVICES,
    SERVICES,
    TOPIC_ENCODERS,
    CommandIn,
    Inbox,
    PlanIn,
    ServiceCall,
    SimConfig,
    SimLoop,
    Topic,
)
from turnpath_hil.sim.robot import DEFAULT_MAX_WHEEL_ACCEL_RAD_S2, EncoderModel

__all__ = [
    "SimNode",
    "add_parser",
    "config_from_args",
    "main",
    "run_sim",
]

log = logging.getLogger(__name__)


class SimNode:
    """A :class:`SimLoop` on one Zenoh session: declares its keys, services and token, and is the
    loop's outbox. Use as a context manager; call :meth:`run`.

    ``inbox`` and ``stop`` may be made first, so that a signal handler can set the stop and wake
    the loop before the node exists (:func:`run_sim`).
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        scenario: Scenario,
        config: SimConfig,
        *,
        inbox: Inbox | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.inbox = inbox if inbox is not None else Inbox()
        self.loop = SimLoop(scenario, config, keys, self.inbox, self, stop=stop)
        self._sinks: dict[Topic, list[zenoh.Publisher]] = {topic: [] for topic in TOPIC_ENCODERS}
        self._declared: list[Any] = []
        try:
            self._declare()
        except BaseException:
            self.close()
            raise

    def _declare(self) -> None:
        s, put = self.session, self.inbox.put

        def publisher(key: str, *, droppable: bool = False, express: bool = True) -> zenoh.Publisher:
            pub = s.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.DROP
                if droppable
                else zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                express=express,  # no batching delay: the lockstep round trip waits on the tick's messages
            )
            self._declared.append(pub)
            return pub

        def on_query(name: str, robot: int) -> Callable[[zenoh.Query], None]:
            def run(query: zenoh.Query) -> None:
                raw = query.payload.to_bytes() if query.payload is not None else b""
                put(ServiceCall(name, raw, robot, query))

            return run

        def on_command(kind: Any, robot: int) -> Callable[[zenoh.Sample], None]:
            return lambda sample: put(CommandIn(kind, sample.payload.to_bytes(), robot))

        def on_plan(robot: int) -> Callable[[zenoh.Sample], None]:
            return lambda sample: put(PlanIn(sample.payload.to_bytes(), robot))

        # QoS as in docs/protocol.md: clock and scan may be dropped under congestion.
        self._sinks["clock"].append(publisher(self.loop.keys.clock, droppable=True))
        for robot in self.loop.robots:
            rk, i = robot.keys, robot.index
            self._sinks["odom"].append(publisher(rk.odom))
            self._sinks["ground_truth"].append(publisher(rk.ground_truth))
            self._sinks["contacts"].append(publisher(rk.contacts))
            self._sinks["scan"].append(publisher(rk.scan, droppable=True, express=False))
            self._sinks["watchdog"].append(publisher(rk.watchdog))
            self._sinks["disturbance"].append(publisher(rk.disturbance))
            self._declared.append(s.declare_subscriber(rk.cmd_wheels, on_command("wheels", i)))
            self._declared.append(s.declare_subscriber(rk.cmd_twist, on_command("twist", i)))
            if self.loop.config.gui:  # the plan is drawn, never used
                self._declared.append(s.declare_subscriber(rk.path, on_plan(i)))
            for name in ROBOT_SERVICES:
                self._declared.append(s.declare_queryable(self.loop.service_key(name, i), on_query(name, i)))
        for name in SERVICES:
            if name not in ROBOT_SERVICES:
                self._declared.append(s.declare_queryable(self.loop.service_key(name), on_query(name, 0)))
        # Last: whoever sees the token can use every key at once.
        self._declared.append(s.liveliness().declare_token(self.loop.keys.alive_sim))

    def run(self) -> int:
        """Run the loop until stopped, ``max_ticks`` or ``duration``; returns the exit code (0)."""
        return self.loop.run()

    def close(self) -> None:
        """Undeclare everything, answer a pending step, disconnect PyBullet (the session is the caller's)."""
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception as exc:  # already gone with a closing session
                log.debug("undeclare: %s", exc)
        self._declared.clear()
        self.loop.close()

    def __enter__(self) -> SimNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop's outbox ---------------------------------------------------------------------
    def publish(self, topic: Topic, robot: int, message: Any) -> None:
        self._sinks[topic][robot].put(TOPIC_ENCODERS[topic](message))

    def listened(self, topic: Topic, robot: int) -> bool:
        status = self._sinks[topic][robot].matching_status  # ~1 us: from Zenoh's own routing tables
        # a MatchingStatus at run time (eclipse-zenoh 1.x), typed bool in the package's stubs
        return bool(getattr(status, "matching", status))

    def reply(self, call: ServiceCall, message: Any) -> None:
        query = call.token
        try:
            query.reply(query.key_expr, encode(message))
        except Exception as exc:  # the querier gave up or the session is closing
            log.debug("reply to %s failed: %s", query.key_expr, exc)
        finally:
            query.drop()

    def reject(self, call: ServiceCall, text: str) -> None:
        query = call.token
        try:
            query.reply_err(text.encode())
        except Exception as exc:  # the querier gave up or the session is closing
            log.debug("error reply to %s failed: %s", query.key_expr, exc)
        finally:
            query.drop()


# -- process shell ----------------------------------------------------------------------------
#: The loop's defaults are the flags' defaults.
_DEFAULTS = SimConfig()


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sim`` on the CLI's sub-parsers."""
    p = subparsers.add_parser(
        "sim",
        help="the PyBullet simulator process on Zenoh",
        description="Simulate the robot of SCENARIO and serve it on Zenoh like real hardware.",
    )
    p.add_argument(
        "scenario", type=Path, metavar="SCENARIO", help="scenario YAML file, or a bundled one's name"
    )
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default=_DEFAULTS.mode,
        help="lockstep (default): wait each tick for the command carrying it; realtime: wall clock",
    )
    p.add_argument("--gui", action="store_true", help="open the PyBullet window (default: headless DIRECT)")
    d = _DEFAULTS
    p.add_argument(
        "--physics-hz",
        type=positive_int,
        default=d.physics_hz,
        help=f"physics rate [Hz] (default {d.physics_hz})",
    )
    p.add_argument(
        "--control-hz",
        type=positive_int,
        default=d.control_hz,
        help=f"control tick rate [Hz] (default {d.control_hz})",
    )
    p.add_argument(
        "--tick-deadline",
        type=positive_float,
        default=d.tick_deadline_s,
        metavar="S",
        help=f"lockstep: wall seconds to wait for a tick's command (default {d.tick_deadline_s:g})",
    )
    p.add_argument(
        "--on-miss",
        choices=("hold", "zero"),
        default=d.on_miss,
        help="lockstep: on a missed deadline hold the last command (default) or zero it",
    )
    p.add_argument(
        "--cmd-timeout",
        type=positive_float,
        default=d.cmd_timeout_s,
        metavar="S",
        help="watchdog: sim seconds without a valid command before the wheels stop "
        f"(default {d.cmd_timeout_s:g})",
    )
    p.add_argument(
        "--rtf",
        type=positive_float,
        default=d.rtf,
        help=f"realtime: real-time factor, sim seconds per wall second (default {d.rtf:g})",
    )
    p.add_argument(
        "--lidar-beams", type=positive_int, default=360, help="lidar beams per sweep (default 360)"
    )
    p.add_argument(
        "--lidar-range", type=positive_float, default=3.5, metavar="M", help="lidar range [m] (3.5)"
    )
    p.add_argument(
        "--lidar-rate",
        type=non_negative_float,
        default=5.0,
        metavar="HZ",
        help="lidar sweeps per sim second, 0 = no lidar (default 5)",
    )
    p.add_argument(
        "--encoder-ticks", type=non_negative_int, default=4096, help="encoder ticks per wheel turn, 0 = ideal"
    )
    p.add_argument(
        "--encoder-noise",
        type=non_negative_float,
        default=None,
        metavar="RAD",
        help="std of white noise per wheel per tick on the encoder increments [rad]; overrides the "
        "scenario's disturbances.encoder_noise_rad (default: the scenario's, 0 without)",
    )
    p.add_argument(
        "--wheel-slip",
        type=non_negative_float,
        default=None,
        metavar="FRAC",
        help="std of the relative slip the encoders do not see; overrides the scenario's "
        "disturbances.wheel_slip (default: the scenario's, 0 without)",
    )
    p.add_argument(
        "--wheel-accel",
        type=non_negative_float,
        default=DEFAULT_MAX_WHEEL_ACCEL_RAD_S2,
        metavar="RAD_S2",
        help=f"motor acceleration limit [rad/s^2], 0 = unlimited ({DEFAULT_MAX_WHEEL_ACCEL_RAD_S2:g})",
    )
    p.add_argument(
        "--seed",
        type=non_negative_int,
        default=d.seed,
        help=f"seed of every random draw of the scenario's disturbances (default {d.seed})",
    )
    p.add_argument(
        "--solver-iterations",
        type=positive_int,
        default=DEFAULT_SOLVER_ITERATIONS,
        help=f"physics solver iterations per step (default {DEFAULT_SOLVER_ITERATIONS}; fewer is faster "
        "and less exact, see docs/simulator.md)",
    )
    p.add_argument("--start-paused", action="store_true", help="start paused; the resume service starts time")
    p.add_argument("--max-ticks", type=positive_int, default=None, help="exit after this many ticks")
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="exit after this much sim time [s]",
    )
    p.add_argument(
        "--ready-fd",
        type=non_negative_int,
        default=None,
        metavar="FD",
        help='once serving, write one JSON line {"endpoints": [...]} (the endpoints really listened on,'
        " a :0 port resolved) to this inherited file descriptor and close it (used by `run`)",
    )
    add_bus_arguments(p, listen_by_default=True)
    p.set_defaults(handler=run_sim)
    return p


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """The loop's config from the flags; NodeError names a bad combination."""
    if args.encoder_ticks < 0:
        raise NodeError(f"--encoder-ticks must be >= 0, got {args.encoder_ticks}")
    if args.control_hz > args.physics_hz:
        raise NodeError(f"--control-hz ({args.control_hz}) must not exceed --physics-hz ({args.physics_hz})")
    lidar = None
    if args.lidar_rate > 0:
        lidar = LidarConfig(beams=args.lidar_beams, range_max_m=args.lidar_range, rate_hz=args.lidar_rate)
    return SimConfig(
        mode=args.mode,
        physics_hz=args.physics_hz,
        control_hz=args.control_hz,
        tick_deadline_s=args.tick_deadline,
        on_miss=args.on_miss,
        cmd_timeout_s=args.cmd_timeout,
        rtf=args.rtf,
        lidar=lidar,
        encoder=EncoderModel(args.encoder_ticks),
        encoder_noise_rad=args.encoder_noise,
        wheel_slip=args.wheel_slip,
        seed=args.seed,
        solver_iterations=args.solver_iterations,
        max_wheel_accel_rad_s2=args.wheel_accel,
        start_paused=args.start_paused,
        max_ticks=args.max_ticks,
        duration_s=args.duration,
        gui=args.gui,
    )


def run_sim(args: argparse.Namespace) -> int:
    """``turnpath-hil sim``: 0 on a clean stop, 2 on a bad scenario, 1 when the bus cannot start."""
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"turnpath-hil sim: {exc}", file=sys.stderr)
        return 2
    try:
        config = config_from_args(args)
        bus = bus_config_from_args(args, listen_by_default=True)
        keys = Keys(args.prefix, args.robot)
    except (NodeError, ValueError) as exc:
        print(f"turnpath-hil sim: {exc}", file=sys.stderr)
        return 2
    if args.robot != DEFAULT_ROBOT and all(r.name != DEFAULT_ROBOT for r in scenario.robots):
        log.warning(
            "--robot %s ignored: it renames the robot named %r, and the scenario names its robots %s",
            args.robot,
            DEFAULT_ROBOT,
            [r.name for r in scenario.robots],
        )
    inbox = Inbox()
    with install_stop_signals(wake=inbox.wake) as stop:
        try:
            with (
                open_session(bus, stop=stop) as session,
                SimNode(session, keys, scenario, config, inbox=inbox, stop=stop) as node,
            ):
                if stop.is_set():
                    return 0
                if args.ready_fd is not None:
                    _announce(session, args.ready_fd, bus.listen)
                log.info(
                    "sim %s: %s mode, listening %s, connecting %s",
                    scenario.name,
                    config.mode,
                    list(bus.listen),
                    list(bus.connect),
                )
                return node.run()
        except Interrupted:
            return 0
        except NodeError as exc:
            print(f"turnpath-hil sim: {exc}", file=sys.stderr)
            return 1


def _announce(session: zenoh.Session, fd: int, listen: tuple[str, ...]) -> None:
    """Tell the launcher where this simulator really listens (a ``:0`` port resolved)."""
    endpoints = listening_endpoints(session) if any(e.endswith(":0") for e in listen) else list(listen)
    line = json.dumps({"endpoints": endpoints}) + "\n"
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        out.write(line)


def main(argv: list[str] | None = None) -> int:
    """``python -m turnpath_hil.nodes.sim_node SCENARIO ...`` (the same as ``turnpath-hil sim``)."""
    rest = list(sys.argv[1:] if argv is None else argv)
    level = "WARNING"
    if "--log-level" in rest:
        at = rest.index("--log-level")
        level = rest[at + 1] if at + 1 < len(rest) else level
        del rest[at : at + 2]
    parser = argparse.ArgumentParser(prog="turnpath-hil")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["sim", *rest])
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    return run_sim(args)


if __name__ == "__main__":
    sys.exit(main())
