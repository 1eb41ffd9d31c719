"""``turnpath-hil sim SCENARIO``: the simulator process's flags, turned into its typed config.

Every default comes from the config class it fills (:class:`~turnpath_hil.sim.loop.SimConfig`,
:class:`~turnpath_hil.sim.lidar.LidarConfig`, :class:`~turnpath_hil.sim.robot.EncoderModel`), so
the flags and the library cannot disagree. The process itself is
:func:`turnpath_hil.nodes.sim_node.main`.

Exit codes: 0 on a clean stop, 2 on a bad scenario or flag, 1 when the bus cannot start.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from turnpath_hil.argtypes import non_negative_float, non_negative_int, positive_float, positive_int
from turnpath_hil.bus import Keys
from turnpath_hil.bus.convert import check_world_message
from turnpath_hil.bus.keys import DEFAULT_ROBOT
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args
from turnpath_hil.errors import NodeError, ScenarioError
from turnpath_hil.scenario import load_scenario
from turnpath_hil.sim.lidar import LidarConfig
from turnpath_hil.sim.loop import SimConfig
from turnpath_hil.sim.robot import EncoderModel

__all__ = ["add_parser", "cli", "config_from_args", "run_sim"]

log = logging.getLogger(__name__)

_SIM = SimConfig()
_LIDAR = LidarConfig()
_ENCODER = EncoderModel()


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sim`` on the CLI's sub-parsers."""
    d = _SIM
    p = subparsers.add_parser(
        "sim",
        help="the PyBullet simulator process on Zenoh",
        description="Simulate the robots of SCENARIO and serve them on Zenoh like real hardware.",
    )
    p.add_argument(
        "scenario", type=Path, metavar="SCENARIO", help="scenario YAML file, or a bundled one's name"
    )
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default=d.mode,
        help="lockstep (default): wait each tick for the command carrying it; realtime: wall clock",
    )
    p.add_argument("--gui", action="store_true", help="open the PyBullet window (default: headless DIRECT)")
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
        "--lidar-beams",
        type=positive_int,
        default=_LIDAR.beams,
        help=f"lidar beams per sweep (default {_LIDAR.beams})",
    )
    p.add_argument(
        "--lidar-range",
        type=positive_float,
        default=_LIDAR.range_max_m,
        metavar="M",
        help=f"lidar range [m] ({_LIDAR.range_max_m:g})",
    )
    p.add_argument(
        "--lidar-rate",
        type=non_negative_float,
        default=_LIDAR.rate_hz,
        metavar="HZ",
        help=f"lidar sweeps per sim second, 0 = no lidar (default {_LIDAR.rate_hz:g})",
    )
    p.add_argument(
        "--encoder-ticks",
        type=non_negative_int,
        default=_ENCODER.ticks_per_rev,
        help=f"encoder ticks per wheel turn, 0 = ideal (default {_ENCODER.ticks_per_rev})",
    )
    p.add_argument(
        "--encoder-noise",
        type=non_negative_float,
        default=d.encoder_noise_rad,
        metavar="RAD",
        help="std of white noise per wheel per tick on the encoder increments [rad]; overrides the "
        "scenario's disturbances.encoder_noise_rad (default: the scenario's, 0 without)",
    )
    p.add_argument(
        "--wheel-slip",
        type=non_negative_float,
        default=d.wheel_slip,
        metavar="FRAC",
        help="std of the relative slip the encoders do not see; overrides the scenario's "
        "disturbances.wheel_slip (default: the scenario's, 0 without)",
    )
    p.add_argument(
        "--wheel-accel",
        type=non_negative_float,
        default=d.max_wheel_accel_rad_s2,
        metavar="RAD_S2",
        help=f"motor acceleration limit [rad/s^2], 0 = unlimited ({d.max_wheel_accel_rad_s2:g})",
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
        default=d.solver_iterations,
        help=f"physics solver iterations per step (default {d.solver_iterations}; fewer is faster "
        "and less exact, see docs/simulator.md)",
    )
    p.add_argument("--start-paused", action="store_true", help="start paused; the resume service starts time")
    p.add_argument("--max-ticks", type=positive_int, default=d.max_ticks, help="exit after this many ticks")
    p.add_argument(
        "--duration",
        type=positive_float,
        default=d.duration_s,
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
    """``turnpath-hil sim``: the flags checked and typed, then :func:`turnpath_hil.nodes.sim_node.main`."""
    try:
        scenario = load_scenario(args.scenario)
        check_world_message(scenario)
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
    from turnpath_hil.nodes.sim_node import main  # (zenoh: only once the flags are good)

    return main(scenario, config, bus, keys, ready_fd=args.ready_fd)


def cli(argv: list[str] | None = None) -> int:
    """``python -m turnpath_hil.nodes.sim_node SCENARIO ...``: the same as ``turnpath-hil sim``."""
    from turnpath_hil.cli import main as turnpath_hil

    rest = list(sys.argv[1:] if argv is None else argv)
    level: list[str] = []
    if "--log-level" in rest:  # a global flag: it goes before the sub-command
        at = rest.index("--log-level")
        level = rest[at : at + 2]
        del rest[at : at + 2]
    return turnpath_hil([*level, "sim", *rest])


if __name__ == "__main__":
    sys.exit(cli())
