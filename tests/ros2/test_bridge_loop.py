"""The bridge between a real simulator process and a ROS-style node that knows only rmw_zenoh's
design doc: it sees the bridge's graph tokens, echoes /odom, /clock and /tf, gets the map as a late
joiner, and drives the robot to a goal through /cmd_vel (Twist and TwistStamped, by turns)."""

from __future__ import annotations

import math
import queue
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest
import zenoh
import zenoh.ext

from tests.conftest import SCENARIOS, free_port
from tests.ros2.rosnode import (
    CLOCK,
    GRID,
    ODOMETRY,
    TF,
    TWIST,
    TWIST_STAMPED,
    RosStyleNode,
    data_key,
    decode_clock,
    decode_grid,
    decode_odometry,
    decode_tf,
    encode_twist,
    encode_twist_stamped,
    read_attachment,
)
from turnpath_hil.bus import BusConfig, Keys, open_session
from turnpath_hil.bus.codec import RejectCounter
from turnpath_hil.bus.messages import GroundTruth
from turnpath_hil.nodes.common import call_service, wait_for_liveliness

pytestmark = pytest.mark.slow
FIG9A = (
    SCENARIOS / "paper" / "fig9a.yaml"
)  # start (0.5, 0.5, 1.1071); obstacle1 is the box 1.15..1.85 x 1.25..1.75
GOAL = (0.8, 1.4)  # straight ahead of the start, clear of every obstacle
DEADLINE_S = 120.0  # hang guard for every wait, not a timing claim


def cli(*args: str, log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "turnpath_hil.cli", *args],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=out,
        )


def take(box: queue.SimpleQueue[tuple[bytes, bytes | None]], what: str) -> tuple[bytes, bytes | None]:
    try:
        return box.get(timeout=DEADLINE_S)
    except queue.Empty:
        raise AssertionError(f"no {what} sample from the bridge") from None


def go_to_goal(x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """(v, w, distance): turn towards the goal, drive when roughly facing it."""
    dx, dy = GOAL[0] - x, GOAL[1] - y
    d = math.hypot(dx, dy)
    err = (math.atan2(dy, dx) - yaw + math.pi) % (2 * math.pi) - math.pi
    w = max(-1.5, min(1.5, 2.5 * err))
    v = min(0.15, 0.8 * d) * max(0.0, math.cos(err))
    return v, w, d


def test_a_ros_style_node_drives_the_robot_through_the_bridge(tmp_path: Path) -> None:
    router = f"tcp/127.0.0.1:{free_port()}"
    sim_endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"t{uuid.uuid4().hex[:8]}"
    keys = Keys(prefix)
    node = RosStyleNode(router)
    odom_box = node.subscribe(data_key("/odom", ODOMETRY))
    clock_box = node.subscribe(data_key("/clock", CLOCK))
    tf_box = node.subscribe(data_key("/tf", TF))
    procs = [
        cli(
            "sim",
            str(FIG9A),
            "--listen",
            sim_endpoint,
            "--prefix",
            prefix,
            "--start-paused",
            log=tmp_path / "sim.log",
        ),
        cli(
            "ros2",
            "--connect",
            sim_endpoint,
            "--prefix",
            prefix,
            "--ros-connect",
            router,
            "--rtf",
            "4",
            log=tmp_path / "bridge.log",
        ),
    ]
    try:
        # The graph, as `ros2 node list` / `ros2 topic list` would build it from the tokens.
        assert node.wait_for_token("/NN/%/%/turnpath_bridge", DEADLINE_S), sorted(node.tokens)
        odom_token = node.wait_for_token(
            f"/MP/%/%/turnpath_bridge/%odom/{ODOMETRY[0]}/{ODOMETRY[1]}/", DEADLINE_S
        )
        assert odom_token is not None and odom_token.endswith("/::,10:,:,:,,"), sorted(node.tokens)
        for topic, (dds, rihs) in (("%cmd_vel", TWIST), ("%cmd_vel", TWIST_STAMPED)):
            assert node.wait_for_token(f"/MS/%/%/turnpath_bridge/{topic}/{dds}/{rihs}/", DEADLINE_S)
        map_token = node.wait_for_token(f"/MP/%/%/turnpath_bridge/%map/{GRID[0]}/{GRID[1]}/", DEADLINE_S)
        assert map_token is not None and map_token.endswith("/:1:,1:,:,:,,")  # transient local, depth 1
        bridge_zid = odom_token.split("/")[2]

        with open_session(BusConfig(connect=(sim_endpoint,), connect_timeout_s=60.0)) as bus:
            assert wait_for_liveliness(bus, keys.alive_controller, DEADLINE_S)
            assert wait_for_liveliness(bus, keys.alive_sim, DEADLINE_S)  # its services are declared
            truth: queue.SimpleQueue[GroundTruth] = queue.SimpleQueue()
            decode_truth = RejectCounter("test").decoder(GroundTruth, keys.ground_truth)
            truth_sub = bus.declare_subscriber(
                keys.ground_truth, lambda s: truth.put(decode_truth(s.payload.to_bytes()))
            )
            assert call_service(bus, keys.sim_service("resume"), timeout_s=DEADLINE_S) is not None

            last_seq, stamped, arrived_at = 0, False, None
            for _ in range(50 * 120):  # at most 120 s of sim time
                payload, att = take(odom_box, "/odom")
                assert att is not None, "a sample without attachment would be dropped by rmw_zenoh"
                seq, stamp_ns, gid = read_attachment(att)
                assert seq == last_seq + 1 and len(gid) == 16 and stamp_ns > 0
                last_seq = seq
                odom = decode_odometry(payload)
                assert (odom.frame, odom.child) == ("odom", "base_link")
                v, w, d = go_to_goal(odom.x, odom.y, odom.yaw)
                if d < 0.03:
                    v = w = 0.0
                    arrived_at = arrived_at or odom.t
                if arrived_at is not None and odom.t - arrived_at > 1.0:
                    break  # a second of sim time standing at the goal
                stamped = not stamped  # Nav2 sends one or the other: take turns
                if stamped:
                    node.publish(data_key("/cmd_vel", TWIST_STAMPED), encode_twist_stamped(odom.t, v, w))
                else:
                    node.publish(data_key("/cmd_vel", TWIST), encode_twist(v, w))
            assert arrived_at is not None, f"the robot never reached {GOAL}; last odom {odom}"

            # Ground truth (bus side) agrees: the robot stands at the goal.
            gt = truth.get(timeout=DEADLINE_S)
            while gt is None or gt.t < odom.t:  # the truth of the last tick the node saw
                gt = truth.get(timeout=DEADLINE_S)
            assert math.hypot(gt.x - GOAL[0], gt.y - GOAL[1]) < 0.08, gt
            truth_sub.undeclare()

        # /clock and /tf came along, in sim time, from the same node (its GID-bearing attachments).
        clock_t = decode_clock(take(clock_box, "/clock")[0])
        assert 0.0 <= clock_t <= odom.t
        seen: set[tuple[str, str]] = set()
        while len(seen) < 2:
            for parent, child, *_ in decode_tf(take(tf_box, "/tf")[0]):
                seen.add((parent, child))
        assert seen == {("odom", "base_link"), ("map", "odom")}

        # A late joiner gets the map, as a TRANSIENT_LOCAL rmw_zenoh subscription would: an advanced
        # subscriber that queries the publisher's cache.
        got = threading.Event()
        maps: list[bytes] = []

        def on_map(sample: zenoh.Sample) -> None:
            maps.append(sample.payload.to_bytes())
            got.set()

        late = zenoh.ext.declare_advanced_subscriber(
            node.session,
            data_key("/map", GRID),
            on_map,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
            subscriber_detection=True,
        )
        assert got.wait(DEADLINE_S), "the late joiner never got the map"
        late.undeclare()
        grid = decode_grid(maps[0])
        assert grid.frame == "map" and grid.origin == (0.0, 0.0) and (grid.width, grid.height) == (100, 100)
        assert (
            grid.at(1.5, 1.5) == 100 and grid.at(0.5, 0.5) == 0 and grid.at(0.01, 2.5) == 100
        )  # box, start, wall
        assert bridge_zid and all(bridge_zid in t for t in node.tokens if "turnpath_bridge" in t)
        # And as the older releases' querying subscriber (Jazzy 0.2.0-0.2.1, Humble 0.1.0-0.1.1)
        # asks a PublicationCache: `*/<key>` first, then `<zid>/<key>`, replies on any key.
        for selector in (f"*/{data_key('/map', GRID)}", f"{bridge_zid}/{data_key('/map', GRID)}"):
            replies = list(
                node.session.get(selector, accept_replies=zenoh.ReplyKeyExpr.ANY,
                                 target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                                 timeout=10.0)
            )  # fmt: skip
            oks = [r.ok for r in replies if r.ok is not None]
            assert len(oks) == 1, selector
            assert str(oks[0].key_expr) == data_key("/map", GRID)
            assert oks[0].attachment is not None and len(oks[0].attachment.to_bytes()) == 8 + 8 + 1 + 16
            assert decode_grid(oks[0].payload.to_bytes()).width == 100
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        node.close()
    assert [p.returncode for p in procs] == [0, 0], (
        tmp_path / "bridge.log"
    ).read_text()  # SIGTERM: clean stop
