#!/usr/bin/env python3
"""The minimal simulator of docs/protocol.md ("Minimal simulator"): a kinematic differential-drive
robot that takes the simulator's role under ``turnpath-hil run SCENARIO --sim external``.

Uses only the standard library and ``zenoh`` (no turnpath_hil import). It integrates the unicycle
model of the seed paper's §2 from each tick's WheelCommand, publishes odometry, ground truth
(unless ``--no-ground-truth``: a robot without motion capture) and the clock (unless
``--no-clock``), and reports no contacts (a robot without bumpers: the run judges contact from
the pose). It starts paused and ticks only after ``P/sim/srv/resume``; it takes the tick
deadline, miss policy and mode from RunInfo, and answers ``pause``, ``resume``, ``status`` and the
robot service from a thread of its own (hence the ``query.drop()`` after each reply).

    turnpath-hil run SCENARIO --sim external --port 7447 &
    python examples/minimal_simulator.py --connect tcp/127.0.0.1:7447 --prefix P --start X Y YAW
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import queue
import signal
import threading
import time

import zenoh

log = logging.getLogger("minimal_simulator")

SCHEMA_VERSION = 1


def session_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """Loopback endpoints, scouting off: the protocol's safe default."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer" if listen else "client"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def parse_command(payload: bytes) -> dict | None:
    """A WheelCommand, strictly (docs/protocol.md, Encoding), or None."""
    try:
        msg = json.loads(payload, parse_constant=lambda c: None)
    except (ValueError, UnicodeDecodeError):
        return None
    fields = {"v", "tick", "left_rad_s", "right_rad_s"}
    if not isinstance(msg, dict) or set(msg) != fields or msg["v"] != SCHEMA_VERSION:
        return None
    if type(msg["tick"]) is not int:
        return None
    for k in ("left_rad_s", "right_rad_s"):
        value = msg[k]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not abs(value) <= 1e3:
            return None
    return msg


class Robot:
    """The simulated state and what the services change; every field under ``lock``."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.lock = threading.Condition()
        self.x, self.y, self.yaw = args.start
        self.left = self.right = 0.0
        self.tick = 0
        self.paused = True  # docs/protocol.md handshake: paused until resume
        self.commands: dict[int, tuple[float, float]] = {}
        self.counters = {"commands": 0, "missed_deadlines": 0, "watchdog_events": 0, "contacts": 0}
        self.tick_deadline_s = args.tick_deadline
        self.on_miss = "hold"
        self.realtime = False

    def reply(self, ok: bool = True, error: str = "") -> str:
        t = self.tick / ARGS.control_hz
        return json.dumps({"v": SCHEMA_VERSION, "ok": ok, "error": error, "tick": self.tick, "t": t})


def serve(robot: Robot, queries: queue.Queue, description: str, prefix: str, stop: threading.Event) -> None:
    """Answer the services, one query at a time, on this thread (not Zenoh's callback thread).

    A query handed to another thread stays open until it is dropped: ``query.drop()`` after the
    reply ends it at once, or the caller waits out its timeout for more replies.
    """
    while not stop.is_set():
        try:
            name, query = queries.get(timeout=0.1)
        except queue.Empty:
            continue
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            with robot.lock:
                if name == "robot":
                    answer = description
                elif payload:
                    query.reply_err(f"rejected:{query.key_expr}:unexpected_payload")
                    continue
                elif name == "resume":
                    robot.paused = False
                    robot.lock.notify_all()
                    answer = robot.reply()
                elif name == "pause":
                    robot.paused = True
                    answer = robot.reply()
                else:  # status
                    answer = json.dumps(
                        {
                            "v": SCHEMA_VERSION,
                            "mode": "realtime" if robot.realtime else "lockstep",
                            "paused": robot.paused,
                            "tick": robot.tick,
                            "t": robot.tick / ARGS.control_hz,
                            "scenario": "minimal",
                            "counters": dict(robot.counters),
                        }
                    )
            query.reply(str(query.key_expr), answer)
        finally:
            query.drop()  # the query is answered: end it now
    log.debug("services stopped under %s", prefix)


ARGS = argparse.Namespace()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--prefix", default="turnpath")
    ap.add_argument("--robot", default="robot")
    ap.add_argument("--start", nargs=3, type=float, default=[0.5, 0.5, 0.0], metavar=("X", "Y", "YAW"))
    ap.add_argument("--wheel-radius", type=float, default=0.033, help="[m], as in urdf/diffbot.urdf")
    ap.add_argument("--wheel-separation", type=float, default=0.16, help="[m] (2a)")
    ap.add_argument("--max-wheel-speed", type=float, default=10.0, help="[rad/s] motor limit")
    ap.add_argument("--footprint-radius", type=float, default=0.113, help="[m] answered by srv/robot")
    ap.add_argument("--control-hz", type=int, default=50)
    ap.add_argument("--tick-deadline", type=float, default=0.5, help="[wall s] until RunInfo says")
    ap.add_argument("--no-ground-truth", action="store_true", help="publish odometry only")
    ap.add_argument("--no-clock", action="store_true", help="publish no P/sim/clock")
    ap.add_argument("--log-level", default="WARNING")
    args = ap.parse_args(namespace=ARGS)
    logging.basicConfig(level=args.log_level.upper(), format="%(name)s %(levelname)s: %(message)s")
    if not args.listen and not args.connect:
        args.connect = ["tcp/127.0.0.1:7447"]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    P, ns = args.prefix, f"{args.prefix}/{args.robot}"
    robot = Robot(args)
    queries: queue.Queue = queue.Queue(maxsize=64)
    r, sep, cap, dt = args.wheel_radius, args.wheel_separation, args.max_wheel_speed, 1.0 / args.control_hz
    description = json.dumps(
        {
            "v": SCHEMA_VERSION,
            "name": args.robot,
            "wheel_radius_m": r,
            "wheel_separation_m": sep,
            "max_wheel_speed_rad_s": cap,
            "max_wheel_accel_rad_s2": 0.0,  # its wheels follow their commands at once
            "max_wheel_torque_nm": 1.5,
            "footprint_radius_m": args.footprint_radius,
            "control_hz": args.control_hz,
            "urdf": "",
        }
    )

    def on_command(sample: zenoh.Sample) -> None:  # callbacks only hand data over
        msg = parse_command(sample.payload.to_bytes())
        if msg is not None:
            with robot.lock:
                robot.commands[msg["tick"]] = (float(msg["left_rad_s"]), float(msg["right_rad_s"]))
                robot.lock.notify_all()

    def on_run_info(sample: zenoh.Sample) -> None:  # what the run asks of the simulator
        try:
            info = json.loads(sample.payload.to_bytes())
            deadline, on_miss, mode = info["tick_deadline_s"], info["on_miss"], info["mode"]
        except (ValueError, KeyError, TypeError):
            return
        with robot.lock:
            robot.tick_deadline_s, robot.on_miss, robot.realtime = (
                float(deadline),
                on_miss,
                mode == "realtime",
            )
        log.info("RunInfo: %s, tick deadline %.3f s, on a miss %s", mode, deadline, on_miss)

    def enqueue(name: str) -> object:
        def on_query(query: zenoh.Query) -> None:
            try:
                queries.put_nowait((name, query))
            except queue.Full:
                query.drop()

        return on_query

    session = zenoh.open(session_config(args.listen, args.connect))
    try:
        block = zenoh.CongestionControl.BLOCK
        odom = session.declare_publisher(f"{ns}/odom", congestion_control=block)
        truth = session.declare_publisher(f"{ns}/ground_truth", congestion_control=block)
        clock = session.declare_publisher(f"{P}/sim/clock")
        entities = [
            session.declare_subscriber(f"{ns}/cmd/wheels", on_command),
            session.declare_subscriber(f"{P}/run/info", on_run_info),
            session.declare_queryable(f"{ns}/srv/robot", enqueue("robot")),
            *(
                session.declare_queryable(f"{P}/sim/srv/{s}", enqueue(s))
                for s in ("resume", "pause", "status")
            ),
        ]
        server = threading.Thread(target=serve, args=(robot, queries, description, P, stop), daemon=True)
        server.start()
        token = session.liveliness().declare_token(f"{P}/alive/sim")  # once everything is served
        while not stop.is_set():
            with robot.lock:
                if robot.paused:
                    robot.lock.wait(0.1)
                    continue
                k, x, y, yaw, left, right = robot.tick, robot.x, robot.y, robot.yaw, robot.left, robot.right
            t = k * dt
            v, w = r * (left + right) / 2.0, r * (right - left) / sep  # §2: v = r(φ̇R+φ̇L)/2, ω = r(φ̇R−φ̇L)/2a
            pose = {"v": SCHEMA_VERSION, "tick": k, "t": t, "x": x, "y": y, "yaw": yaw}
            odom.put(json.dumps({**pose, "v_m_s": v, "w_rad_s": w, "left_rad_s": left, "right_rad_s": right}))
            if not args.no_ground_truth:
                vx, vy = v * math.cos(yaw), v * math.sin(yaw)
                truth.put(json.dumps({**pose, "vx": vx, "vy": vy, "w_rad_s": w}))
            if not args.no_clock:
                clock.put(json.dumps({"v": SCHEMA_VERSION, "tick": k, "t": t, "wall": time.time()}))
            with robot.lock:
                if robot.realtime:  # the latest command, whatever its tick, paced by the wall clock
                    robot.lock.wait(dt)
                    latest = max(robot.commands, default=None)
                    command = robot.commands[latest] if latest is not None else None
                else:  # lockstep: this tick's command, up to the deadline
                    robot.lock.wait_for(
                        lambda k=k: k in robot.commands or stop.is_set(), robot.tick_deadline_s
                    )
                    command = robot.commands.get(k)
                    if command is None and not stop.is_set():
                        robot.counters["missed_deadlines"] += 1
                        command = (0.0, 0.0) if robot.on_miss == "zero" else None
                if command is not None:
                    robot.counters["commands"] += 1
                    robot.left, robot.right = (max(-cap, min(cap, c)) for c in command)
                robot.commands = {tk: c for tk, c in robot.commands.items() if tk > k}
                v, w = r * (robot.left + robot.right) / 2.0, r * (robot.right - robot.left) / sep
                if abs(w) < 1e-9:  # exact unicycle integration over one tick
                    robot.x += v * dt * math.cos(yaw)
                    robot.y += v * dt * math.sin(yaw)
                else:
                    robot.x += v / w * (math.sin(yaw + w * dt) - math.sin(yaw))
                    robot.y -= v / w * (math.cos(yaw + w * dt) - math.cos(yaw))
                robot.yaw = (yaw + w * dt + math.pi) % (2 * math.pi) - math.pi
                robot.tick = k + 1
        token.undeclare()
        for entity in entities:
            entity.undeclare()
        server.join(1.0)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
