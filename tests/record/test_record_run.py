"""A real run recorded by a real `turnpath-hil record` process, then `report`ed and `replay`ed.

`run` does not wait for a recorder yet (the lead wires `run --record`), so the test holds the
clock the protocol's way: `run --controller external` cannot start the clock before the outside
controller's token, and the test starts that controller (our own, as a process) only once the
recorder's token ``P/alive/recorder`` is up, i.e. once it is subscribed and holds the world. So
the recording has every tick, and ``report --json`` must give ``run --json``'s summary.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import uuid
from collections import Counter
from pathlib import Path

import pytest

from tests.conftest import SCENARIOS, free_port
from turnpath_hil.bus import BusConfig, Keys, open_session
from turnpath_hil.nodes.common import wait_for_liveliness

pytest.importorskip("mcap")
pytest.importorskip("mcap_ros2")

pytestmark = pytest.mark.slow
FIG9A = SCENARIOS / "paper" / "fig9a.yaml"
#: Fields of the summary that a recording cannot know (wall clock) or that name the recorder's view.
WALL_FIELDS = {"wall_time_s", "drive_wall_s", "endpoint", "prefix"}


def cli(*args: str, log: Path, stdout: Path | None = None) -> subprocess.Popen[bytes]:
    with open(log, "wb") as err, open(stdout or log, "ab") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "turnpath_hil.cli", *args],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=err,
        )


def stop_all(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def recorded_run(tmp_path: Path, scenario: Path) -> tuple[dict, Path]:
    """``run --json --record FILE`` of ``scenario``: the launcher starts the recorder and holds the
    clock until its token is up; (summary, file)."""
    out = tmp_path / "run.json"
    run = cli("run", str(scenario), "--json", "--record", str(tmp_path / "run.mcap"), "--quiet",
              log=tmp_path / "run.log", stdout=out)  # fmt: skip
    try:
        assert run.wait(180) in (0, 1), (tmp_path / "run.log").read_text()
    finally:
        stop_all([run])
    return json.loads(out.read_text()), tmp_path / "run.mcap"


def recorded_by_hand(tmp_path: Path, scenario: Path) -> tuple[dict, Path]:
    """``run --json`` of ``scenario`` with a recorder attached by hand before the clock (an outside
    controller holds the clock until the recorder is up); (summary, file)."""
    port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "run.json"
    bus = ["--prefix", prefix]
    run = cli("run", str(scenario), "--json", *bus, "--port", str(port), "--controller", "external",
              log=tmp_path / "run.log", stdout=out)  # fmt: skip
    recorder = cli(
        "record", str(tmp_path / "run.mcap"), "--connect", endpoint, *bus, log=tmp_path / "rec.log"
    )
    procs = [run, recorder]
    try:
        with open_session(BusConfig(connect=(endpoint,), connect_timeout_s=60.0)) as session:
            assert wait_for_liveliness(session, Keys(prefix).alive_recorder, 60.0), (
                tmp_path / "rec.log"
            ).read_text()
        procs.append(cli("controller", "--connect", endpoint, *bus, log=tmp_path / "controller.log"))
        assert run.wait(180) in (0, 1), (tmp_path / "run.log").read_text()
        assert recorder.wait(30) == 0, (tmp_path / "rec.log").read_text()  # it ends by itself on RunEnd
    finally:
        stop_all(procs)
    return json.loads(out.read_text()), tmp_path / "run.mcap"


def report(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "report", str(path), "--json"],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
    )  # fmt: skip


def reader_messages(path: Path, topic: str) -> list[bytes]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [m.data for _s, _c, m in make_reader(f).iter_messages(topics=[topic])]


def without_wall(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in WALL_FIELDS}


@pytest.fixture(scope="module")
def fig9a_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    return recorded_run(tmp_path_factory.mktemp("fig9a"), FIG9A)


def test_report_of_the_recording_is_the_runs_own_summary(fig9a_recording: tuple[dict, Path]) -> None:
    summary, path = fig9a_recording  # run --record
    assert summary["outcome"] == "reached" and summary["ticks"] > 100
    rep = report(path)
    assert rep.returncode == 0, rep.stderr
    recomputed = json.loads(rep.stdout)
    assert without_wall(recomputed) == without_wall(summary)  # every metric to the last digit, the hash too
    assert recomputed["prefix"] == summary["prefix"]


def test_a_recorder_attached_by_hand_records_the_whole_run_too(tmp_path: Path) -> None:
    summary, path = recorded_by_hand(tmp_path, FIG9A)
    rep = report(path)
    assert rep.returncode == 0, rep.stderr
    assert without_wall(json.loads(rep.stdout)) == without_wall(summary)


def test_the_ros_channels_decode_with_an_independent_cdr_reader(fig9a_recording: tuple[dict, Path]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    summary, path = fig9a_recording
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        s = reader.get_summary()
        assert s is not None
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert (
            "serialized_metadata" in meta["rosbag2"] and meta["turnpath_hil"]["prefix"] == summary["prefix"]
        )
        types = {
            ch.topic: s.schemas[ch.schema_id].name
            for ch in s.channels.values()
            if ch.message_encoding == "cdr"
        }
        assert types == {
            "/clock": "rosgraph_msgs/msg/Clock",
            "/tf": "tf2_msgs/msg/TFMessage",
            "/world": "visualization_msgs/msg/MarkerArray",
            "/goals": "visualization_msgs/msg/MarkerArray",
            "/robot/odom": "nav_msgs/msg/Odometry",
            "/robot/ground_truth": "nav_msgs/msg/Odometry",
            "/robot/plan": "nav_msgs/msg/Path",
            "/robot/trajectory": "nav_msgs/msg/Path",
            "/robot/scan": "sensor_msgs/msg/LaserScan",
        }
        for ch in s.channels.values():
            if ch.message_encoding == "cdr":
                assert s.schemas[ch.schema_id].encoding == "ros2msg"
                assert {"offered_qos_profiles", "topic_type_hash"} <= set(ch.metadata)
            else:
                assert ch.message_encoding == "json" and ch.topic.startswith(summary["prefix"] + "/")
        counts: Counter[str] = Counter()
        last: dict[str, object] = {}
        for _schema, channel, message, ros in reader.iter_decoded_messages(topics=list(types)):
            counts[channel.topic] += 1
            last[channel.topic] = ros
            if channel.topic == "/robot/ground_truth":
                # sim-time log times: the message's own stamp
                assert message.log_time == ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec
    world = last["/world"]
    assert {m.ns for m in world.markers} >= {"walls", "obstacle_outlines", "danger_circles", "goal"}
    assert counts["/robot/ground_truth"] >= summary["ticks"]
    raw_odom = sum(1 for _ in reader_messages(path, f"{summary['prefix']}/robot/odom"))
    assert counts["/robot/odom"] == raw_odom
    trajectory, plan = last["/robot/trajectory"], last["/robot/plan"]
    end = trajectory.poses[-1].pose.position
    goal = plan.poses[-1].pose.position
    assert abs(end.x - goal.x) < 0.05 and abs(end.y - goal.y) < 0.05  # the driven path ends at the goal
    tf = last["/tf"]
    assert [t.child_frame_id for t in tf.transforms] == ["robot/odom", "robot/base_link"]


def test_replayed_traffic_recorded_again_reports_the_same_run(
    fig9a_recording: tuple[dict, Path], tmp_path: Path
) -> None:
    summary, path = fig9a_recording
    port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    again = tmp_path / "again.mcap"
    replay = cli("replay", str(path), "--listen", endpoint, "--prefix", prefix, "--fast",
                 "--wait-for", "alive/recorder", log=tmp_path / "replay.log")  # fmt: skip
    recorder = cli("record", str(again), "--connect", endpoint, "--prefix", prefix, log=tmp_path / "rec.log")
    try:
        assert recorder.wait(120) == 0, (tmp_path / "rec.log").read_text()
        assert replay.wait(60) == 0, (tmp_path / "replay.log").read_text()
    finally:
        stop_all([replay, recorder])
    rep = report(again)
    assert rep.returncode == 0, rep.stderr
    recomputed = json.loads(rep.stdout)
    assert without_wall(recomputed) == without_wall(summary)
    assert recomputed["prefix"] == prefix


def test_sigterm_finishes_the_file_and_during_connect_ends_at_once(tmp_path: Path) -> None:
    from turnpath_hil.record.mcapfile import read_recording

    port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    lonely = cli("--log-level", "INFO", "record", str(tmp_path / "none.mcap"), "--connect", endpoint,
                 "--prefix", prefix, log=tmp_path / "lonely.log")  # fmt: skip
    sim = cli("sim", str(FIG9A), "--listen", f"tcp/127.0.0.1:{free_port()}", "--prefix", prefix,
              log=tmp_path / "sim.log")  # fmt: skip
    procs = [lonely, sim]
    try:
        deadline = time.monotonic() + 60
        while "recording " not in (tmp_path / "lonely.log").read_text() and time.monotonic() < deadline:
            time.sleep(0.05)  # until its signal handlers are in (it logs once they are), under a deadline
        lonely.terminate()  # no simulator on its endpoint: still connecting
        assert lonely.wait(10) == 0
        sim.terminate()
        sim.wait(10)
        # lockstep with no controller: every tick waits out its deadline, kept short here
        procs = [cli("sim", str(FIG9A), "--listen", endpoint, "--prefix", prefix, "--tick-deadline", "0.05",
                     log=tmp_path / "sim2.log")]  # fmt: skip
        recorder = cli("record", str(tmp_path / "x.mcap"), "--connect", endpoint, "--prefix", prefix,
                       log=tmp_path / "rec.log")  # fmt: skip
        procs.append(recorder)
        with open_session(BusConfig(connect=(endpoint,), connect_timeout_s=60.0)) as session:
            assert wait_for_liveliness(session, Keys(prefix).alive_recorder, 60.0)
            got: list[object] = []
            three = threading.Event()

            def on_clock(sample: object) -> None:
                got.append(sample)
                if len(got) >= 3:
                    three.set()

            sub = session.declare_subscriber(Keys(prefix).clock, on_clock)
            assert three.wait(60), f"{len(got)} clock messages"  # three ticks on the bus (and recorded)
            sub.undeclare()
        recorder.terminate()
        assert recorder.wait(30) == 0, (tmp_path / "rec.log").read_text()
    finally:
        stop_all(procs)
    rec = read_recording(tmp_path / "x.mcap")  # a complete file
    clocks = [m for m in rec.raw if m.key == f"{prefix}/sim/clock"]
    assert rec.raw[0].key == f"{prefix}/sim/srv/world" and len(clocks) >= 1
    assert [m.log_ns for m in clocks] == sorted(m.log_ns for m in clocks)


def test_simulate_records_what_report_judges_again(tmp_path: Path) -> None:
    """simulate(record=...) writes the run as run --record would: report gives its own summary."""
    from dataclasses import asdict

    from turnpath_hil.inprocess import simulate
    from turnpath_hil.scenario import load_scenario

    summary = asdict(simulate(load_scenario(FIG9A), record=tmp_path / "sim.mcap"))
    rep = report(tmp_path / "sim.mcap")
    assert rep.returncode == 0, rep.stderr
    assert without_wall(json.loads(rep.stdout)) == without_wall(json.loads(json.dumps(summary)))
    assert reader_messages(tmp_path / "sim.mcap", "/robot/odom")  # the ROS channels are there too


def header_stamps(path: Path) -> dict[str, list[int]]:
    """Each ROS channel's header stamps [ns] in file order (channels with a header)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[int]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        cdr = [ch.topic for ch in summary.channels.values() if ch.message_encoding == "cdr"]
        for _s, channel, _m, ros in reader.iter_decoded_messages(topics=cdr, log_time_order=False):
            if hasattr(ros, "header"):
                stamp = ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec
                out.setdefault(channel.topic, []).append(stamp)
    return out


def test_header_stamps_never_go_back_on_any_channel(fig9a_recording: tuple[dict, Path]) -> None:
    stamps = header_stamps(fig9a_recording[1])
    assert "/robot/trajectory" in stamps and "/robot/ground_truth" in stamps
    for topic, seq in stamps.items():
        assert seq == sorted(seq), topic


TWO_ROBOTS = SCENARIOS / "families" / "two_robots.yaml"


def test_a_recording_without_the_mcap_suffix_is_a_rosbag2_directory(tmp_path: Path) -> None:
    """`run --record BAG` of two robots: rosbags' Reader opens BAG as written and decodes every
    message; report and replay take the directory; /world draws both robots' starts and goals."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "bag"
    out = tmp_path / "run.json"
    run = cli("run", str(TWO_ROBOTS), "--json", "--record", str(bag), "--quiet",
              log=tmp_path / "run.log", stdout=out)  # fmt: skip
    try:
        assert run.wait(240) in (0, 1), (tmp_path / "run.log").read_text()
    finally:
        stop_all([run])
    summary = json.loads(out.read_text())
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    with Reader(bag) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/r1/odom"] == "nav_msgs/msg/Odometry" and topics["/world"] == (
            "visualization_msgs/msg/MarkerArray"
        )
        assert reader.message_count == sum(c.msgcount for c in reader.connections) > 0
        assert reader.ros_distro == "jazzy"
    with AnyReader([bag]) as reader:
        n, worlds = 0, []
        for conn, _t, data in reader.messages():
            msg = reader.deserialize(data, conn.msgtype)
            n += 1
            if conn.topic == "/world":
                worlds.append(msg)
        assert n == reader.message_count
    starts = {m.text for m in worlds[-1].markers if m.ns == "start"}
    goals = {m.text for m in worlds[-1].markers if m.ns == "goal"}
    assert starts == goals == {"r1", "r2"}
    for topic, seq in header_stamps(bag / "bag_0.mcap").items():
        assert seq == sorted(seq), topic
    rep = report(bag)
    assert rep.returncode == 0, rep.stderr
    assert without_wall(json.loads(rep.stdout)) == without_wall(summary)
    replay = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "replay", str(bag), "--fast", "--listen",
         f"tcp/127.0.0.1:{free_port()}", "--keys", "run/*"],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    again = cli("run", str(TWO_ROBOTS), "--record", str(bag), log=tmp_path / "again.log")
    assert again.wait(60) == 2 and "already exists" in (tmp_path / "again.log").read_text()
