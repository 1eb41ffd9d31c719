"""``coordination: priority`` on crossing paths (scenarios/fleet/crossing.yaml): three robots reach
the centre at about the same time. Without coordination they collide; with it every robot
reaches, no robot touches another and the closest approach stays about 2R, through the real
processes of ``run`` (``turnpath_hil.launch``) and in process (``th.simulate``), bit for bit alike.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import threading
import uuid
from collections import defaultdict
from pathlib import Path

import pytest
import yaml

import turnpath_hil as th
from tests.conftest import REPO, SCENARIOS, free_port
from turnpath_hil.bus import BusConfig, decode, open_session
from turnpath_hil.bus.messages import GroundTruth

CROSSING = SCENARIOS / "fleet" / "crossing.yaml"


def crossing(coordination: str) -> th.Scenario:
    data = yaml.safe_load(CROSSING.read_text())
    assert data["coordination"] == "priority"  # the shipped file coordinates
    data["coordination"] = coordination
    return th.parse_scenario(data, label=CROSSING.name)


def test_without_coordination_the_crossing_robots_collide() -> None:
    summary = th.simulate(crossing("none"))
    assert summary.outcome == "collision", summary
    hit = [r for r in summary.robots if r.outcome == "collision"]
    assert len(hit) >= 2 and all("robot:" in r.reason for r in hit), hit


def test_with_priority_every_robot_reaches_and_the_same_seed_gives_the_same_truth() -> None:
    sc = th.load_scenario(CROSSING)
    assert sc.coordination == "priority"
    first, again = th.simulate(sc), th.simulate(sc)
    assert first.outcome == "reached" and first.passed, first
    assert first.truth_sha256 == again.truth_sha256
    assert all(r.reached and r.contacts == 0 for r in first.robots), first.robots
    # r2 waited for r1, r3 for both: each later robot arrives later than its path alone takes
    drive = {r.robot: r.drive_sim_s for r in first.robots}
    assert drive["r1"] < drive["r2"] < drive["r3"], drive


@pytest.mark.slow
@pytest.mark.soak
def test_with_priority_through_the_real_processes_the_robots_keep_2r_apart(tmp_path: Path) -> None:
    sc = th.load_scenario(CROSSING)
    names = [r.name for r in sc.robots]
    poses: dict[int, dict[str, tuple[float, float]]] = defaultdict(dict)
    lock = threading.Lock()

    def on_truth(key: str, payload: bytes) -> None:
        truth = decode(GroundTruth, payload)
        with lock:
            poses[truth.tick][key.split("/")[-2]] = (truth.x, truth.y)

    prefix = f"t{uuid.uuid4().hex[:8]}"
    recording = tmp_path / "crossing.mcap"
    with th.launch(sc, port=free_port(), prefix=prefix, wall_timeout_s=180.0, record=recording) as run:
        assert run.ready(60.0)
        # the simulator is paused until every path is out: no tick passes before this subscribes
        with open_session(BusConfig(connect=(run.endpoint,), connect_timeout_s=30.0)) as session:
            sub = session.declare_subscriber(
                f"{prefix}/*/ground_truth", lambda s: on_truth(str(s.key_expr), s.payload.to_bytes())
            )
            summary = run.wait(240.0)
            sub.undeclare()
    assert summary.outcome == "reached" and summary.passed, summary
    assert [r.robot for r in summary.robots] == names
    assert all(r.reached and r.contacts == 0 for r in summary.robots), summary.robots
    assert summary.missed_deadlines == 0
    assert summary.truth_sha256 == th.simulate(sc).truth_sha256  # the shell decides as simulate does
    complete = [p for p in poses.values() if len(p) == len(names)]
    assert len(complete) > 0.9 * summary.ticks, (len(complete), summary.ticks)
    closest = min(math.dist(p[a], p[b]) for p in complete for a, b in itertools.combinations(names, 2))
    assert closest >= 2 * sc.safety_radius - 0.02, closest
    # report judges the recording again, waits included (no stall verdict while coordinated)
    done = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "report", str(recording), "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    again = json.loads(done.stdout)
    assert again["outcome"] == "reached" and again["truth_sha256"] == summary.truth_sha256, done.stderr


@pytest.mark.slow
@pytest.mark.soak
def test_with_priority_the_others_give_way_to_an_outside_controller_of_the_first_robot(
    tmp_path: Path,
) -> None:
    """r1 comes first: it yields to nobody, so examples/external_controller.py (which knows no
    coordination) drives it, and our controllers of r2 and r3 give way to it as to ours."""
    sc = th.load_scenario(CROSSING)
    with th.launch(sc, port=free_port(), prefix=f"t{uuid.uuid4().hex[:8]}", external_controllers=("r1",),
                   wall_timeout_s=180.0, start_timeout_s=120.0) as run:  # fmt: skip
        assert run.ready(60.0)
        with (tmp_path / "outside-r1.log").open("wb") as out:
            outside = subprocess.Popen(
                [sys.executable, str(REPO / "examples" / "external_controller.py"), "--connect", run.endpoint,
                 "--prefix", run.prefix, "--robot", "r1"],
                stdin=subprocess.DEVNULL, stdout=out, stderr=out,
            )  # fmt: skip
        try:
            summary = run.wait(240.0)
        finally:
            outside.terminate()
            outside.wait(10)
    assert summary.outcome == "reached", (summary, (tmp_path / "outside-r1.log").read_text()[-2000:])
    assert all(r.reached and r.contacts == 0 for r in summary.robots), summary.robots
    drive = {r.robot: r.drive_sim_s for r in summary.robots}
    assert drive["r1"] < drive["r2"] < drive["r3"], drive
