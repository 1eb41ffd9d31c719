"""Simulator benchmark: bare PyBullet, the lockstep loop through Zenoh, the odometry->command round trip.

    python bench/sim.py [--scenario scenarios/paper/fig9a.yaml] [--ticks 3000]
    python bench/sim.py --only decompose      # just the table of section 4
    python bench/sim.py --only obstacles      # just the table of section 5
    python bench/sim.py --only loop [--scenario ...]   # just the lockstep row of section 2
    python bench/sim.py --only loop --sim-args '--physics-hz 120 --solver-iterations 30'
    python bench/sim.py --only startup [--scenario ...]   # just the table of section 6
    python bench/sim.py --only ceiling        # the loop of 2, the engine tick of 1, the round trip of 3
    python bench/sim.py --only counts         # start-up and loop for 5 / 50 / 200 obstacles

1. Bare physics: ``stepSimulation`` of this robot in this world (steps/s), then the engine's
   whole control tick (motors, contacts every step, encoders) in ticks/s and x real time.
2. Lockstep closed loop: ``turnpath-hil sim`` (paused) and a trivial controller, each its own
   process, on loopback Zenoh; the ``step`` service runs N ticks, timed from here.
3. Round trip: this process listens like the simulator and publishes Odometry; the same trivial
   controller, connected to it, answers with a WheelCommand for that tick (strict decode, encode);
   wall time from put to arrival (median, p99). From 1 and 3, the ceiling of any lockstep loop
   here: 20 ms / (engine tick + round trip), the speed-up with no other work in either process.
4. Convex decomposition of concave obstacles (``sim/decompose.py``): random star-shaped polygons
   (about half the vertices reflex) of 100 to 2000 vertices, best of 3, with the piece count.
5. Obstacle count: the engine's tick (and bare ``stepSimulation``) in ``random_200``'s world and
   in the same world with only its first 5 obstacles, the robot on the same circle clear of them,
   the two interleaved, best of 5; wall time and this process's CPU time (the machine is shared,
   so the CPU figure is the steadier one), and the ratio 5 / 200.
6. Start-up of ``turnpath-hil run SCENARIO --json`` (lockstep, four processes): the command's
   whole wall time, the summary's ``wall_time_s`` and ``drive_wall_s`` and their difference (the
   start-up the launcher sees), median of 5; then what importing each process's module costs in
   a fresh interpreter (median of 5, one at a time, so without the contention of a real start).

Prints a table; the numbers go to ``docs/benchmarks.md`` (section "Simulator").
"""

from __future__ import annotations

import argparse
import os
import platform
import queue
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from _engine import CIRCLE, fastest_s  # noqa: E402  (bench/_engine.py; the script folder is on sys.path)
from _machine import cpu_model  # noqa: E402

from turnpath_hil.bus import BusConfig, Keys, decode, encode, open_session  # noqa: E402
from turnpath_hil.bus.messages import Odometry, ServiceReply, StepRequest, WheelCommand  # noqa: E402
from turnpath_hil.nodes.common import call_service, wait_for_liveliness  # noqa: E402

DEFAULT_SCENARIO = REPO / "scenarios" / "paper" / "fig9a.yaml"
#: Numbers the ceiling row is computed from (filled in by the measurements that find them).
MEASURED: dict[str, float] = {}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def controller_alive_key(keys: Keys) -> str:
    return f"{keys.prefix}/bench/alive/controller"


# ---- the trivial controller (its own process) -----------------------------------------------------
def run_controller(endpoint: str, keys: Keys) -> int:
    """Answer every odometry sample with a constant wheel command for the same tick, until SIGTERM;
    like ``turnpath-hil controller``, in the subscriber's callback (no hand-over to another thread)."""
    stop = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with open_session(BusConfig(connect=(endpoint,))) as session:
        pub = session.declare_publisher(keys.cmd_wheels, express=True)

        def on_odometry(sample: object) -> None:
            odo = decode(Odometry, sample.payload.to_bytes())  # type: ignore[attr-defined]
            pub.put(encode(WheelCommand(odo.tick, *CIRCLE)))

        sub = session.declare_subscriber(keys.odom, on_odometry)
        token = session.liveliness().declare_token(controller_alive_key(keys))
        while not stop.wait(0.5):
            pass
        token.undeclare()
        sub.undeclare()
        pub.undeclare()
    return 0


# ---- measurements ------------------------------------------------------------------------------------
def bare_physics(scenario_path: Path, steps: int) -> list[tuple[str, str, str]]:
    import pybullet as p

    from turnpath_hil.scenario import load_scenario
    from turnpath_hil.sim.engine import DEFAULT_SOLVER_ITERATIONS, SimEngine

    sc = load_scenario(scenario_path)
    rows = []
    for iterations in (DEFAULT_SOLVER_ITERATIONS, 10):
        starts, models = [r.start for r in sc.robots], [r.model for r in sc.robots]
        with SimEngine(sc.world, starts, models, solver_iterations=iterations) as sim:
            sim.robots[0].apply_wheel_command(*CIRCLE)
            for _ in range(25):
                sim.step_tick()
            cid = sim.client_id

            def physics_steps(cid: int = cid) -> None:  # (called right here: the default only binds)
                for _ in range(steps):
                    p.stepSimulation(physicsClientId=cid)

            best = steps / fastest_s(sim, physics_steps)
            rows.append((f"bare stepSimulation, {iterations} solver iterations", f"{best:,.0f} steps/s", ""))
            ticks = steps * sim.control_hz // sim.physics_hz

            def engine_ticks(ticks: int = ticks) -> None:
                for _ in range(ticks):
                    sim.step_tick()

            best_ticks = ticks / fastest_s(sim, engine_ticks)
            if iterations == DEFAULT_SOLVER_ITERATIONS:
                MEASURED["tick_us"] = 1e6 / best_ticks
            rows.append(
                (
                    f"engine step_tick (contacts, encoders), {iterations} iterations",
                    f"{best_ticks:,.0f} ticks/s",
                    f"{best_ticks / sim.control_hz:.0f}x real time",
                )
            )
    return rows


OBSTACLE_SCENARIO = REPO / "scenarios" / "families" / "random_200.yaml"


def obstacle_count(ticks: int = 500, repeat: int = 5) -> list[tuple[str, str, str]]:
    import pybullet as p

    from turnpath_hil.kinematics import PlanarPose
    from turnpath_hil.scenario import load_scenario
    from turnpath_hil.sim.engine import SimEngine
    from turnpath_hil.world import World

    world = load_scenario(OBSTACLE_SCENARIO).world
    start = PlanarPose(0.4, 5.0, 0.0)  # random_200's start; the circle stays clear of every obstacle
    worlds = {5: World(world.bounds, world.obstacles[:5]), 200: world}
    engines = {n: SimEngine(w, [start]) for n, w in worlds.items()}
    best: dict[tuple[int, str, str], float] = {}
    try:
        for _ in range(repeat):
            for n, sim in engines.items():
                for what in ("tick", "step"):
                    sim.reset()
                    sim.robots[0].apply_wheel_command(*CIRCLE)
                    w0, c0 = time.perf_counter(), time.process_time()
                    if what == "tick":
                        for _ in range(ticks):
                            sim.step_tick()
                        rate = ticks / 50
                    else:
                        steps = ticks * 240 // 50
                        for _ in range(steps):
                            p.stepSimulation(physicsClientId=sim.client_id)
                        rate = steps / 240
                    spent = {"wall": time.perf_counter() - w0, "cpu": time.process_time() - c0}
                    for clock, seconds in spent.items():
                        key = (n, what, clock)
                        best[key] = max(best.get(key, 0.0), rate / seconds)
    finally:
        for sim in engines.values():
            sim.close()
    rows = []
    for what, name in (("tick", "engine step_tick"), ("step", "bare stepSimulation")):
        for clock in ("cpu", "wall"):
            five, many = best[(5, what, clock)], best[(200, what, clock)]
            rows.append(
                (
                    f"{name}, 5 vs 200 obstacles ({clock} time)",
                    f"{five:.0f}x / {many:.0f}x real time",
                    f"200 is {five / many:.2f}x slower",
                )
            )
    return rows


STARTUP_MODULES = (
    "turnpath_hil.launcher.drive",
    "turnpath_hil.nodes.sim_node",
    "turnpath_hil.nodes.planner_node",
    "turnpath_hil.nodes.controller_node",
)


def startup(scenario_path: Path, repeat: int = 5, imports: bool = True) -> list[tuple[str, str, str]]:
    import json

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    command = [sys.executable, "-m", "turnpath_hil.cli", "run", str(scenario_path), "--json"]
    totals, walls, drives = [], [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=REPO, check=False)
        totals.append(time.perf_counter() - t0)
        out = done.stdout
        summary = json.loads(out[out.index("{") : out.rindex("}") + 1])
        walls.append(summary["wall_time_s"])
        drives.append(summary["drive_wall_s"])
    med = statistics.median
    gaps = [w - d for w, d in zip(walls, drives, strict=True)]
    rows = [
        (f"`run` of the scenario, whole command, median of {repeat}", f"{med(totals):.2f} s", ""),
        ("`run` summary: wall_time_s / drive_wall_s", f"{med(walls):.2f} s / {med(drives):.2f} s", ""),
        (
            "`run` start-up as the launcher sees it (wall - drive)",
            f"{med(gaps):.2f} s",
            f"min {min(gaps):.2f}",
        ),
    ]
    for module in STARTUP_MODULES if imports else ():
        spent = []
        for _ in range(repeat):
            probe = f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"
            done = subprocess.run(
                [sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=REPO, check=True
            )
            spent.append(float(done.stdout.split()[-1]))
        rows.append((f"import {module} (fresh interpreter)", f"{med(spent) * 1e3:.0f} ms", ""))
    return rows


def star_polygon(n: int, seed: int) -> list[tuple[float, float]]:
    """A random star-shaped polygon of ``n`` vertices (radii 0.3-1 m at sorted random angles)."""
    import math

    import numpy as np

    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
    radii = rng.uniform(0.3, 1.0, n)
    return [(float(r * math.cos(a)), float(r * math.sin(a))) for r, a in zip(radii, angles, strict=True)]


def decomposition(sizes: tuple[int, ...] = (100, 250, 500, 1000, 2000)) -> list[tuple[str, str, str]]:
    from turnpath_hil.sim.decompose import convex_pieces

    rows = []
    for n in sizes:
        points = star_polygon(n, seed=n)
        best, pieces = float("inf"), 0
        for _ in range(3):
            t0 = time.perf_counter()
            pieces = len(convex_pieces(points))
            best = min(best, time.perf_counter() - t0)
        rows.append(
            (
                f"convex decomposition, star polygon of {n} vertices",
                f"{best * 1e3:,.1f} ms",
                f"{pieces} pieces",
            )
        )
    return rows


def _start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with log.open("wb") as out:
        return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out, env=env, cwd=REPO)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def closed_loop(
    scenario_path: Path, ticks: int, repeat: int, log_dir: Path, sim_args: Sequence[str] = ()
) -> list[tuple[str, str, str]]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    keys = Keys(f"bench{port}", "robot")
    bus = ["--prefix", keys.prefix, "--robot", keys.robot]
    sim = _start(
        [sys.executable, "-m", "turnpath_hil.nodes.sim_node", str(scenario_path), "--listen", endpoint,
         "--start-paused", *bus, *sim_args],
        log_dir / "bench-sim.log",
    )  # fmt: skip
    ctl = _start(
        [sys.executable, str(Path(__file__).resolve()), "--role", "controller", "--endpoint", endpoint, *bus],
        log_dir / "bench-controller.log",
    )
    try:
        with open_session(BusConfig(connect=(endpoint,))) as session:
            if not wait_for_liveliness(session, keys.alive_sim, 30.0):
                raise SystemExit(f"simulator did not come up, see {log_dir / 'bench-sim.log'}")
            if not wait_for_liveliness(session, controller_alive_key(keys), 30.0):
                raise SystemExit("controller did not come up")
            step = encode(StepRequest(n=50))
            call_service(session, keys.sim_service("step"), step, timeout_s=30.0)  # warm up
            cpu0 = {proc.pid: _cpu_s(proc.pid) for proc in (sim, ctl)}
            rates = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                raw = call_service(
                    session, keys.sim_service("step"), encode(StepRequest(n=ticks)), timeout_s=600.0
                )
                wall = time.perf_counter() - t0
                assert raw is not None and decode(ServiceReply, raw).ok, raw
                rates.append(ticks / wall)
            cpu = {pid: (_cpu_s(pid) - c0) / (ticks * repeat) for pid, c0 in cpu0.items()}
            status = call_service(session, keys.sim_service("status"))
            best, median = max(rates), statistics.median(rates)
            rows = [
                (
                    f"lockstep loop via Zenoh, 2 processes, {ticks} ticks x {repeat}",
                    f"{median:,.0f} ticks/s (best {best:,.0f})",
                    f"{median / 50:.1f}x real time (best {best / 50:.1f}x)",
                ),
                (
                    "CPU per tick (all threads, /proc): simulator / controller",
                    f"{cpu[sim.pid] * 1e6:.0f} us / {cpu[ctl.pid] * 1e6:.0f} us",
                    f"simulator alone: {0.02 / cpu[sim.pid]:.0f}x real time of CPU",
                ),
            ]
            counters = decode_status_counters(status)
            rows.append(
                (
                    "missed lockstep deadlines / contacts during the runs",
                    f"{counters.get('missed_deadlines', 0)} / {counters.get('contact_begins', 0)}",
                    "",
                )
            )
            return rows
    finally:
        _stop([ctl, sim])


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (every thread), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def decode_status_counters(raw: bytes | None) -> dict[str, int]:
    from turnpath_hil.bus.messages import SimStatus

    return {} if raw is None else decode(SimStatus, raw).counters


def round_trip(n: int, log_dir: Path) -> list[tuple[str, str, str]]:
    """Play the simulator's side (listening, like the simulator) against the trivial controller
    process connected to it: publish Odometry, time until its WheelCommand for that tick arrives."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    keys = Keys(f"rtt{port}", "robot")
    ctl = _start(
        [sys.executable, str(Path(__file__).resolve()), "--role", "controller", "--endpoint", endpoint,
         "--prefix", keys.prefix, "--robot", keys.robot],
        log_dir / "bench-rtt-controller.log",
    )  # fmt: skip
    try:
        with open_session(BusConfig(listen=(endpoint,))) as session:
            if not wait_for_liveliness(session, controller_alive_key(keys), 30.0):
                raise SystemExit("controller did not come up")
            return _round_trip(session, keys, n)
    finally:
        _stop([ctl])


def _round_trip(session: object, keys: Keys, n: int) -> list[tuple[str, str, str]]:
    import zenoh

    assert isinstance(session, zenoh.Session)
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    sub = session.declare_subscriber(keys.cmd_wheels, lambda s: inbox.put(s.payload.to_bytes()))
    pub = session.declare_publisher(keys.odom, express=True)
    try:
        samples = []
        for i in range(n + 100):
            tick = 10_000_000 + i
            t0 = time.perf_counter()
            pub.put(encode(Odometry(tick, tick / 50, 1.0, 2.0, 0.5, 0.2, 0.1, 5.0, 5.5)))
            while True:
                cmd = decode(WheelCommand, inbox.get(timeout=5.0))
                if cmd.tick == tick:
                    break
            if i >= 100:  # warm-up
                samples.append(time.perf_counter() - t0)
        samples.sort()
        median = samples[len(samples) // 2] * 1e6
        MEASURED["rtt_us"] = median
        p99 = samples[int(len(samples) * 0.99)] * 1e6
        return [
            (f"odometry -> command round trip, {n} samples", f"median {median:.0f} us", f"p99 {p99:.0f} us")
        ]
    finally:
        sub.undeclare()
        pub.undeclare()


#: The obstacle counts of ``--only counts``: the paper world (5) and two random fields.
COUNT_SCENARIOS = ("paper/fig9a.yaml", "families/random_50.yaml", "families/random_200.yaml")


def by_obstacle_count(ticks: int, repeat: int, log_dir: Path) -> list[tuple[str, str, str]]:
    """Start-up and the lockstep loop for 5, 50 and 200 obstacles (docs/benchmarks.md's table)."""
    from turnpath_hil.scenario import load_scenario

    rows = []
    for name in COUNT_SCENARIOS:
        path = REPO / "scenarios" / name
        n = len(load_scenario(path).world.obstacles)
        tag = f"{path.stem} ({n} obstacles): "
        rows += [(tag + a, b, c) for a, b, c in startup(path, imports=False)]
        rows += [(tag + a, b, c) for a, b, c in closed_loop(path, ticks, repeat, log_dir)]
    return rows


def ceiling() -> list[tuple[str, str, str]]:
    """What no lockstep loop through Zenoh can beat here: one engine tick plus one odometry ->
    command round trip per 20 ms control tick, with nothing else in either process."""
    tick_us, rtt_us = MEASURED["tick_us"], MEASURED["rtt_us"]
    x = 20_000.0 / (tick_us + rtt_us)
    return [
        (
            "ceiling: 20 ms / (engine tick + round trip median)",
            f"{x:.1f}x real time",
            f"{tick_us:.0f} us + {rtt_us:.0f} us per tick",
        )
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--ticks", type=int, default=3000, help="lockstep ticks per timed run (default 3000)")
    parser.add_argument("--repeat", type=int, default=3, help="timed lockstep runs (default 3)")
    parser.add_argument("--steps", type=int, default=24000, help="bare physics steps per timed run")
    parser.add_argument("--log-dir", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")))
    parser.add_argument(
        "--only",
        choices=("all", "decompose", "obstacles", "loop", "startup", "ceiling", "counts"),
        default="all",
        help="run only one part",
    )
    parser.add_argument(
        "--sim-args",
        default="",
        help="extra simulator flags for the lockstep row, e.g. '--physics-hz 120 --solver-iterations 30'",
    )
    parser.add_argument("--role", choices=("bench", "controller"), default="bench", help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", default="", help=argparse.SUPPRESS)
    parser.add_argument("--prefix", default="bench", help=argparse.SUPPRESS)
    parser.add_argument("--robot", default="robot", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "controller":
        return run_controller(args.endpoint, Keys(args.prefix, args.robot))

    if args.only == "decompose":
        rows = decomposition()
    elif args.only == "obstacles":
        rows = obstacle_count()
    elif args.only == "startup":
        rows = startup(args.scenario)
    elif args.only == "loop":
        rows = closed_loop(args.scenario, args.ticks, args.repeat, args.log_dir, args.sim_args.split())
    elif args.only == "counts":
        rows = by_obstacle_count(args.ticks, args.repeat, args.log_dir)
    elif args.only == "ceiling":
        rows = closed_loop(args.scenario, args.ticks, args.repeat, args.log_dir)
        rows += bare_physics(args.scenario, args.steps)
        rows += round_trip(3000, args.log_dir)
        rows += ceiling()
    else:
        rows = bare_physics(args.scenario, args.steps)
        rows += closed_loop(args.scenario, args.ticks, args.repeat, args.log_dir)
        rows += round_trip(3000, args.log_dir)
        rows += ceiling()
        rows += decomposition()
        rows += obstacle_count()
    load = os.getloadavg()[0]
    print(f"\nmachine: {os.cpu_count()} CPUs ({cpu_model()}), load average {load:.2f}")
    print(f"python {platform.python_version()}")
    shown = args.scenario.relative_to(REPO) if args.scenario.is_relative_to(REPO) else args.scenario
    print(f"scenario: {shown}")
    extra = f" (lockstep simulator: {args.sim_args})" if args.sim_args else ""
    print(f"physics 240 Hz, control 50 Hz{extra}\n")
    width = max(len(r[0]) for r in rows)
    print(f"| {'measurement'.ljust(width)} | result | |")
    print(f"|{'-' * (width + 2)}|---|---|")
    for name, value, extra in rows:
        print(f"| {name.ljust(width)} | {value} | {extra} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
