#!/usr/bin/env python3
"""A stand-in for the simulator that is not PyBullet: it integrates the unicycle model of the seed
paper's §2 and speaks the turnpath-hil protocol (docs/protocol.md) in lockstep.

Uses only the standard library and ``zenoh`` (no turnpath_hil import), to show that any code
that speaks the protocol can take the simulator's place: a real robot's bridge would do the same.

    python examples/fake_robot.py --connect tcp/127.0.0.1:7447 --start 0.5 0.5 0.0

Run it under the launcher with ``turnpath-hil run SCENARIO --sim external`` (then give it the
scenario's start pose), or on its own with ``--listen`` and point a planner and controller at it.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time

import zenoh

SCHEMA_VERSION = 1


def session_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """Loopback endpoints, scouting off: the protocol's safe default."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer" if listen else "client"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    if not listen:  # a client keeps retrying its router instead of failing when started first
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
    return conf


def parse_wheel_command(payload: bytes) -> dict | None:
    """Strict enough for a robot: right version, the three fields, finite numbers; else None."""
    try:
        msg = json.loads(payload, parse_constant=lambda c: float("nan"))
    except (ValueError, UnicodeDecodeError):
        return None
    if (
        not isinstance(msg, dict)
        or msg.get("v") != SCHEMA_VERSION
        or set(msg) != {"v", "tick", "left_rad_s", "right_rad_s"}
    ):
        return None
    if type(msg["tick"]) is not int:
        return None
    for k in ("left_rad_s", "right_rad_s"):
        if (
            isinstance(msg[k], bool)
            or not isinstance(msg[k], (int, float))
            or not math.isfinite(msg[k])
            or abs(msg[k]) > 1e3
        ):
            return None
    return msg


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
    ap.add_argument("--control-hz", type=float, default=50.0)
    ap.add_argument("--footprint-radius", type=float, default=0.113, help="[m] answered by srv/robot")
    ap.add_argument(
        "--tick-deadline", type=float, default=0.5, help="wall seconds to wait for each tick's command"
    )
    ap.add_argument(
        "--max-ticks", type=int, default=0, help="stop after this many ticks (0: run until signalled)"
    )
    args = ap.parse_args()
    if not args.listen and not args.connect:
        args.listen = ["tcp/127.0.0.1:7447"]

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    ns = f"{args.prefix}/{args.robot}"
    commands: dict[int, tuple[float, float]] = {}
    arrived = threading.Condition()
    rejected = 0

    def on_command(sample: zenoh.Sample) -> None:  # callbacks only hand data over
        nonlocal rejected
        msg = parse_wheel_command(sample.payload.to_bytes())
        with arrived:
            if msg is None:
                rejected += 1
                return
            commands[msg["tick"]] = (float(msg["left_rad_s"]), float(msg["right_rad_s"]))
            arrived.notify_all()

    x, y, yaw = args.start
    dt = 1.0 / args.control_hz
    r, sep, cap = args.wheel_radius, args.wheel_separation, args.max_wheel_speed
    left = right = 0.0
    tick = 0
    zenoh.init_log_from_env_or("error")
    session = zenoh.open(session_config(args.listen, args.connect))
    try:
        session.declare_subscriber(f"{ns}/cmd/wheels", on_command)
        odom = session.declare_publisher(f"{ns}/odom")
        truth = session.declare_publisher(f"{ns}/ground_truth")
        clock = session.declare_publisher(f"{args.prefix}/sim/clock")
        description = json.dumps(  # the robot service: what a controller needs to know (RobotDescription)
            {
                "v": SCHEMA_VERSION,
                "name": args.robot,
                "wheel_radius_m": r,
                "wheel_separation_m": sep,
                "max_wheel_speed_rad_s": cap,
                "max_wheel_accel_rad_s2": 0.0,  # this stand-in's wheels follow their commands at once
                "max_wheel_torque_nm": 1.5,
                "footprint_radius_m": args.footprint_radius,
                "control_hz": round(args.control_hz),
            }  # (no URDF behind this stand-in: it serves no P/N/srv/robot/urdf)
        )
        robot_service = session.declare_queryable(
            f"{ns}/srv/robot", lambda query: query.reply(f"{ns}/srv/robot", description)
        )
        token = session.liveliness().declare_token(f"{args.prefix}/alive/sim")  # alive while referenced
        while not stop.is_set() and (args.max_ticks == 0 or tick < args.max_ticks):
            t = tick * dt
            v, w = r * (left + right) / 2.0, r * (right - left) / sep  # eq. 8 and 12 (θ̇ = (v_R − v_L) / 2a)
            body = {"tick": tick, "t": t, "x": x, "y": y, "yaw": yaw}
            odom.put(
                json.dumps(
                    {
                        "v": SCHEMA_VERSION,
                        **body,
                        "v_m_s": v,
                        "w_rad_s": w,
                        "left_rad_s": left,
                        "right_rad_s": right,
                    }
                )
            )
            truth.put(
                json.dumps(
                    {
                        "v": SCHEMA_VERSION,
                        **body,
                        "vx": v * math.cos(yaw),
                        "vy": v * math.sin(yaw),
                        "w_rad_s": w,
                    }
                )
            )
            clock.put(json.dumps({"v": SCHEMA_VERSION, "tick": tick, "t": t, "wall": time.time()}))
            with arrived:  # lockstep: wait for this tick's command, hold the last one on a miss
                arrived.wait_for(lambda t=tick: t in commands or stop.is_set(), args.tick_deadline)
                if tick in commands:
                    left, right = (max(-cap, min(cap, c)) for c in commands.pop(tick))
                for old in [k for k in commands if k < tick]:
                    del commands[old]
            v, w = r * (left + right) / 2.0, r * (right - left) / sep
            if abs(w) < 1e-9:  # exact unicycle integration over one tick (eq. 9-11)
                x, y = x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw)
            else:
                x += v / w * (math.sin(yaw + w * dt) - math.sin(yaw))
                y -= v / w * (math.cos(yaw + w * dt) - math.cos(yaw))
            yaw = (yaw + w * dt + math.pi) % (2 * math.pi) - math.pi
            tick += 1
        token.undeclare()
        robot_service.undeclare()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
