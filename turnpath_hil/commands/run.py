"""The main job: ``turnpath-hil run SCENARIO`` starts simulator, planner and controller as OS
processes on a private loopback Zenoh network, sends the goal, and judges the run from the
simulator's ground truth (:mod:`turnpath_hil.verdict`). Lockstep by default.

This module is the command line only: its flags are :class:`~turnpath_hil.run_config.RunConfig`
fields (defaults read from there); the run is :func:`turnpath_hil.launcher.drive.run_closed_loop`
(the handshake and the processes are described in :mod:`turnpath_hil.launcher`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from turnpath_hil.argtypes import (
    finite_float,
    non_negative_int,
    output_problem,
    port_number,
    positive_float,
    recording_problem,
)
from turnpath_hil.bundled import resolve_scenario
from turnpath_hil.cli import log_level
from turnpath_hil.errors import TurnpathError
from turnpath_hil.launcher.children import SimStart
from turnpath_hil.run_config import RunConfig
from turnpath_hil.text import printable

if TYPE_CHECKING:
    from turnpath_hil.launcher.drive import RobotTrack
    from turnpath_hil.scenario import Scenario

# Light on purpose: run_run starts the simulator before it imports the launcher, the scenario
# reader and the verdict (numpy, shapely, yaml, zenoh), so the two import at the same time.

__all__ = ["add_parser", "config_from_args", "run_run"]

_DEFAULTS = {f.name: f.default for f in dataclasses.fields(RunConfig)}


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    d = _DEFAULTS
    p = subparsers.add_parser(
        "run",
        help="the closed loop: simulator + planner + controller, to the goal",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument(
        "scenario", type=Path, metavar="SCENARIO", help="scenario YAML file, or a bundled one's name"
    )
    p.add_argument(
        "--goal",
        nargs=2,
        type=finite_float,
        metavar=("X", "Y"),
        help="override the goal of a one-robot scenario [m] (robots: in a scenario have theirs in the file)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    p.add_argument(
        "--png",
        type=Path,
        metavar="FILE",
        help="draw the scene, planned path and driven trajectory: the robot of a one-robot scenario"
        " into FILE, each robot the scenario names into FILE's stem + -NAME (run.png: run-r1.png, ...)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--realtime", action="store_true", help="pace the simulator to the wall clock")
    p.add_argument("--gui", action="store_true", help="open the PyBullet window")
    for role, what in (
        ("sim", "the simulator role to outside code (another simulator, a real robot)"),
        (
            "controller",
            "every robot's controller to outside code: with several robots each one needs its own"
            " outside controller, on its own keys P/<robot>/...; --external-controller leaves only some",
        ),
        ("planner", "the planner role to outside code"),
    ):
        p.add_argument(
            f"--{role}", choices=("internal", "external"), default=d[role], help=f"external: leave {what}"
        )
    p.add_argument(
        "--external-controller",
        action="append",
        default=[],
        metavar="ROBOT",
        help="leave only this robot's controller to outside code, ours drive the others (repeatable,"
        " one per outside robot; ROBOT is a name from the scenario's robots:, or --robot's for a"
        " one-robot scenario; an unknown name is an error)",
    )
    p.add_argument(
        "--speed",
        type=positive_float,
        default=d["speed_m_s"],
        help=f"controller cruise speed [m/s] (default {d['speed_m_s']:g}); also the time limit's speed",
    )
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=None,
        help="sim seconds the drive may take (default: expect.max_time, else 20 s + 3 x length / speed)",
    )
    p.add_argument(
        "--wall-timeout",
        type=positive_float,
        default=d["wall_timeout_s"],
        help=f"give up after this much wall time [s] (default {d['wall_timeout_s']:g})",
    )
    p.add_argument(
        "--start-timeout",
        type=positive_float,
        default=d["start_timeout_s"],
        help=f"wall seconds for every part to come up (default {d['start_timeout_s']:g})",
    )
    p.add_argument(
        "--path-grace",
        type=positive_float,
        default=d["path_grace_s"],
        help="wall seconds an outside controller that publishes no status gets to take its path"
        f" before the clock starts (default {d['path_grace_s']:g})",
    )
    p.add_argument(
        "--tick-deadline",
        type=positive_float,
        default=d["tick_deadline_s"],
        help="lockstep: wall seconds the simulator waits for a tick's command"
        f" (default {d['tick_deadline_s']:g})",
    )
    p.add_argument(
        "--on-miss",
        choices=("hold", "zero"),
        default=d["on_miss"],
        help="lockstep: a robot whose command missed its tick keeps its last command, or stops"
        f" (default {d['on_miss']})",
    )
    p.add_argument(
        "--port", type=port_number, default=None, help="hub port on 127.0.0.1 (default: the OS picks one)"
    )
    p.add_argument("--prefix", default=None, help="key prefix (default: a fresh turnpath-<8 hex> per run)")
    p.add_argument(
        "--robot",
        default=d["robot"],
        help=f"namespace of the robot of a one-robot scenario (default {d['robot']}); robots the"
        " scenario names keep their names",
    )
    p.add_argument(
        "--seed",
        type=non_negative_int,
        default=d["seed"],
        help="seed of the scenario's random disturbances (the simulator's --seed; default 0)",
    )
    p.add_argument("--log-dir", type=Path, default=None, help="write each child's log to DIR/<role>.log")
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="PATH",
        help="record the run: every bus message plus ROS 2 topics, sim-time stamped, into PATH.mcap or"
        " (any other PATH) a new rosbag2 directory as ros2 bag record -s mcap -o PATH (docs/recording.md)",
    )
    p.add_argument(
        "--view",
        type=port_number,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the run live over the Foxglove WebSocket protocol on 127.0.0.1 (default port 8765)",
    )
    p.add_argument(
        "--child-log-level",
        type=log_level,
        default=d["child_log_level"],
        help="log level of the child processes",
    )
    p.set_defaults(handler=run_run)
    return p


def config_from_args(args: argparse.Namespace) -> RunConfig:
    return RunConfig(
        speed_m_s=args.speed,
        goal=tuple(args.goal) if args.goal else None,
        timeout_s=args.timeout,
        wall_timeout_s=args.wall_timeout,
        start_timeout_s=args.start_timeout,
        path_grace_s=args.path_grace,
        tick_deadline_s=args.tick_deadline,
        on_miss=args.on_miss,
        port=args.port,
        prefix=args.prefix,
        robot=args.robot,
        realtime=args.realtime,
        gui=args.gui,
        sim=args.sim,
        planner=args.planner,
        controller=args.controller,
        external_controllers=tuple(args.external_controller),
        log_dir=args.log_dir,
        record=args.record,
        seed=args.seed,
        view_port=args.view,
        child_log_level=args.child_log_level,
        progress=not args.quiet and not args.json and sys.stderr.isatty(),
    )


def run_run(args: argparse.Namespace) -> int:
    """``turnpath-hil run``: 0 when every check passed, 1 when one failed, 2 for bad input, 130 on
    a signal."""
    try:
        cfg = config_from_args(args)
    except (TurnpathError, ValueError) as exc:
        print(f"turnpath-hil run: {printable(str(exc))}", file=sys.stderr)
        return 2
    outputs = (
        ("--png", args.png, False),
        ("--log-dir", args.log_dir, True),
        ("--record", args.record, None),
    )
    for flag, target, directory in outputs:
        if target is None:
            continue
        if directory is None:
            problem = recording_problem(target)
        else:
            problem = output_problem(target, directory=directory)
        if problem:
            print(f"turnpath-hil run: {flag} {printable(str(target))}: {problem}", file=sys.stderr)
            return 2
    try:
        path = resolve_scenario(args.scenario)  # a file, or a bundled scenario's name (paper/fig9a)
    except TurnpathError as exc:
        print(f"turnpath-hil run: {printable(str(exc))}", file=sys.stderr)
        return 2
    # Our simulator reads the file itself: it starts now, and is stopped if the file is refused.
    # (Starting the planner and controller here too is slower, measured: four processes
    # importing at once on two cores delay the simulator, which the run waits for first.)
    ahead = SimStart(cfg, path.resolve(), cfg.run_keys()) if cfg.sim == "internal" else None
    try:
        return _run(args, path, cfg, ahead)
    finally:
        if ahead is not None:
            ahead.close()  # idempotent: the run closes it as it ends


def _run(args: argparse.Namespace, path: Path, cfg: RunConfig, ahead: SimStart | None) -> int:
    from turnpath_hil.bus.convert import check_world_message
    from turnpath_hil.launcher.drive import run_closed_loop
    from turnpath_hil.nodes.common import install_stop_signals
    from turnpath_hil.scenario import load_scenario
    from turnpath_hil.verdict import summary_json, summary_text

    try:
        sc = load_scenario(path)
        check_world_message(sc)
    except (TurnpathError, ValueError) as exc:
        print(f"turnpath-hil run: {printable(str(exc))}", file=sys.stderr)
        return 2
    names = [cfg.bus_name(r.name) for r in sc.robots]
    unknown = [n for n in cfg.external_controllers if n not in names]
    if unknown:
        print(
            f"turnpath-hil run: --external-controller {printable(unknown[0])}: not a robot of"
            f" {printable(str(args.scenario))} (its robots: {', '.join(names)})",
            file=sys.stderr,
        )
        return 2
    if cfg.goal is not None and all(cfg.goal_of(r.name, None) is None for r in sc.robots):  # none takes it
        print(
            f"turnpath-hil run: --goal: {printable(str(args.scenario))} names its robots"
            f" ({', '.join(names)}): their goals are in the file",
            file=sys.stderr,
        )
        return 2
    try:
        with install_stop_signals() as stop:  # SIGINT/SIGTERM end the run; its summary still prints
            summary, tracks = run_closed_loop(sc, cfg, stop, sim_start=ahead)
    except TurnpathError as exc:
        print(f"turnpath-hil run: {printable(str(exc))}", file=sys.stderr)
        return 2
    if cfg.progress:
        sys.stderr.write("\r" + " " * 78 + "\r")
    if args.json:
        print(summary_json(summary))
    else:
        print(summary_text(summary))
    for track in tracks if args.png is not None else ():
        out = args.png if track.robot == cfg.robot else args.png.with_stem(f"{args.png.stem}-{track.robot}")
        try:
            _draw(sc, track, out)
        except OSError as exc:  # checked before the run; a verdict is never changed by a drawing
            print(f"turnpath-hil run: --png {printable(str(out))}: {exc}", file=sys.stderr)
    if summary.outcome == "interrupted":
        return 130
    return 0 if summary.passed else 1


def _draw(sc: Scenario, track: RobotTrack, out: Path) -> None:
    """One robot's planned path and driven trajectory over the scene."""
    from turnpath_hil import viz
    from turnpath_hil.bus.convert import planned_path

    viz.draw_scene(
        sc.world,
        sc.safety_radius,
        out,
        path=planned_path(track.path),
        trajectory=track.trajectory,
        start=track.start,
        goal=track.goal,
        title=printable(f"{sc.name}: planned vs driven ({track.robot})"),
    )
