"""The pure side of recording: bus messages to ROS messages, the MCAP file written and read back,
and the one-line errors for files that are not complete recordings of ours."""

from __future__ import annotations

import io
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from turnpath_hil.bus.codec import encode
from turnpath_hil.bus.messages import (
    CircleMsg,
    Clock,
    ContactEvent,
    GroundTruth,
    Odometry,
    PolygonMsg,
    PoseMsg,
    WorldMessage,
)
from turnpath_hil.record.mcapfile import RecordingError, RecordingWriter, SimStamper, read_recording
from turnpath_hil.record.ros import Translator, world_markers

pytest.importorskip("mcap")
pytest.importorskip("rosbags")

WORLD = WorldMessage(
    "w", (0.0, 0.0, 5.0, 5.0),
    (PolygonMsg(((1.15, 1.25), (1.85, 1.25), (1.85, 1.75), (1.15, 1.75)), 0.3),
     CircleMsg((3.0, 3.0), 0.2, 0.3)),
    0.22, PoseMsg(0.5, 0.5, 1.1), (1.5, 2.5),
)  # fmt: skip


def _yaw(q: dict[str, float]) -> float:
    return 2 * math.atan2(q["z"], q["w"])


def test_tf_chain_map_odom_base_link_is_the_true_pose() -> None:
    tr = Translator("p")
    tr.translate("p/r1/odom", encode(Odometry(7, 0.14, 1.0, 2.0, 0.3, 0.2, 0.1, 6.0, 6.2)))
    out = tr.translate("p/r1/ground_truth", encode(GroundTruth(7, 0.14, 1.1, 1.9, 0.5, 0.1, 0.0, 0.1)))
    tf = next(m for m in out if m.topic == "/tf").message["transforms"]
    assert [(t["header"]["frame_id"], t["child_frame_id"]) for t in tf] == [
        ("map", "r1/odom"), ("r1/odom", "r1/base_link"),
    ]  # fmt: skip
    (a, b) = [(t["transform"]["translation"], _yaw(t["transform"]["rotation"])) for t in tf]
    # compose map->odom with odom->base_link: the ground-truth pose
    c, s = math.cos(a[1]), math.sin(a[1])
    x = a[0]["x"] + c * b[0]["x"] - s * b[0]["y"]
    y = a[0]["y"] + s * b[0]["x"] + c * b[0]["y"]
    assert (x, y, a[1] + b[1]) == pytest.approx((1.1, 1.9, 0.5), abs=1e-12)


def test_ground_truth_twist_is_given_in_the_body_frame() -> None:
    out = Translator("p").translate(
        "p/r/ground_truth", encode(GroundTruth(1, 0.02, 0, 0, math.pi / 2, 0, 0.3, 0))
    )
    lin = next(m for m in out if m.topic == "/r/ground_truth").message["twist"]["twist"]["linear"]
    assert (lin["x"], lin["y"]) == pytest.approx((0.3, 0.0), abs=1e-12)  # facing +y, driving +y: forward


def test_world_markers_hold_walls_obstacles_and_one_danger_circle_per_convex_corner() -> None:
    markers = world_markers(WORLD)["markers"]
    by_ns = {m["ns"]: m for m in markers}
    assert set(by_ns) == {
        "walls",
        "obstacles",
        "obstacle_outlines",
        "obstacle_tops",
        "danger_circles",
        "start",
        "goal",
    }
    # 4 corners of the square (radius R) + the circle obstacle (radius r + R), 48 chords each
    assert len(by_ns["danger_circles"]["points"]) == 5 * 48 * 2
    assert by_ns["obstacles"]["scale"]["x"] == pytest.approx(0.4)


def test_sim_time_stamps_wait_for_the_first_tick_and_follow_a_reset() -> None:
    st = SimStamper("p")
    assert st.observe("p/run/info", b"{}") is None  # before the first tick: held back
    assert st.observe("p/sim/clock", encode(Clock(3, 0.06, 1.0))) == 60_000_000
    assert st.observe("p/robot/cmd/wheels", b"{}") == 60_000_000
    assert st.observe("p/robot/odom", b'{"t": 0.0}') == 0  # reset: time goes back with the simulator
    assert st.observe("p/robot/odom", b"not json") == 0


def _write(out: io.BytesIO | Path, finish: bool = True) -> None:
    f = open(out, "wb") if isinstance(out, Path) else out  # noqa: SIM115
    w = RecordingWriter(f, name="x.mcap", prefix="p", endpoint="tcp/127.0.0.1:1")
    tr = Translator("p")
    w.raw("p/sim/srv/world", encode(WORLD), 0)
    for m in tr.world(encode(WORLD)):
        w.ros(m, 0)
    for k in range(3):
        payload = encode(ContactEvent(k, k * 0.02, 1.0, 1.0, "wall", 2.0))
        w.raw("p/robot/contacts", payload, k * 20_000_000)
        for m in tr.translate("p/robot/contacts", payload):
            w.ros(m, k * 20_000_000)
    if finish:
        w.close()
    if isinstance(out, Path):
        f.close()


def test_a_recording_reads_back_raw_and_decodes_as_ros2_with_mcap_ros2(tmp_path: Path) -> None:
    pytest.importorskip("mcap_ros2")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "x.mcap"
    _write(path)
    rec = read_recording(path)
    assert rec.prefix == "p" and [m.key for m in rec.raw] == ["p/sim/srv/world"] + ["p/robot/contacts"] * 3
    assert rec.raw[0].payload == encode(WORLD)
    assert rec.ros_topics == {"/world": "visualization_msgs/msg/MarkerArray",
                              "/robot/contacts": "visualization_msgs/msg/MarkerArray"}  # fmt: skip
    with open(path, "rb") as f:
        decoded = [
            (c.topic, m.log_time, ros)
            for _s, c, m, ros in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/world", "/robot/contacts"]
            )
        ]
    contacts = [ros.markers[0] for topic, _, ros in decoded if topic == "/robot/contacts"]
    assert [(c.id, c.text, c.header.stamp.nanosec) for c in contacts] == [
        (0, "wall", 0), (1, "wall", 20_000_000), (2, "wall", 40_000_000),
    ]  # fmt: skip


def test_bad_files_get_one_line_naming_the_file(tmp_path: Path) -> None:
    from mcap.writer import Writer

    whole = tmp_path / "whole.mcap"
    _write(whole)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: len(whole.read_bytes()) // 2])
    unfinished = tmp_path / "unfinished.mcap"
    _write(unfinished, finish=False)
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        w.finish()
    text = tmp_path / "text.mcap"
    text.write_text("hello")
    cases = {
        cut: "truncated: the file ends before its footer (the recorder did not finish it)",
        unfinished: "truncated: the file ends before its footer (the recorder did not finish it)",
        foreign: "not a turnpath-hil recording (no 'turnpath_hil' metadata record)",
        text: "not an MCAP file (it does not start with the MCAP magic)",
        tmp_path / "missing.mcap": "cannot read: No such file or directory",
    }
    for path, what in cases.items():
        with pytest.raises(RecordingError, match=re.escape(f"{path}: {what}")):
            read_recording(path)
    for command in ("report", "replay"):
        done = subprocess.run(
            [sys.executable, "-m", "turnpath_hil.cli", command, str(cut)],
            capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
        )  # fmt: skip
        assert done.returncode == 2 and done.stdout == ""
        assert done.stderr == f"turnpath-hil {command}: {cut}: {cases[cut]}\n"


def test_a_recording_without_run_info_is_refused_by_report(tmp_path: Path) -> None:
    from turnpath_hil.record.summary import summary_of

    path = tmp_path / "x.mcap"
    _write(path)
    with pytest.raises(RecordingError, match=re.escape(f"{path}: no RunInfo on p/run/info")):
        summary_of(read_recording(path))


def test_the_record_package_imports_no_zenoh_and_loads_no_pybullet() -> None:
    import ast

    import turnpath_hil.record

    for source in Path(turnpath_hil.record.__file__).parent.glob("*.py"):
        tree = ast.parse(source.read_text())
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not names & {"zenoh", "pybullet", "foxglove"}, source.name
    # (turnpath_hil.bus's package __init__ opens the Zenoh session module, so the wire types bring
    # zenoh along; pybullet stays out)
    code = (
        "import sys, turnpath_hil.record.ros, turnpath_hil.record.cdr, turnpath_hil.record.mcapfile,"
        " turnpath_hil.record.summary; print('pybullet' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"
