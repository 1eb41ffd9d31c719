"""Several robots in one simulated world: each under its own namespace, lockstep over all of them.

The closed loop is ``turnpath-hil run scenarios/families/two_robots.yaml --external-controller r2``
with ``examples/external_controller.py --robot r2`` as a separate process (the launcher's own
controller drives r1); the simulator-level test drives one robot into the other, held still, and
reads both namespaces. Real processes, real Zenoh on loopback, a fresh port and prefix each.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS, free_port
from tests.sim.test_sim_node import Collector, Driver, Sim, running_sim
from turnpath_hil.bus import decode, encode
from turnpath_hil.bus.messages import (
    ContactEvent,
    GroundTruth,
    PoseMsg,
    ServiceReply,
    StepRequest,
    TeleportRequest,
)
from turnpath_hil.nodes.common import call_service

pytestmark = pytest.mark.slow

TWO_ROBOTS = SCENARIOS / "families" / "two_robots.yaml"
READY_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 240.0


def _stop(procs: list[subprocess.Popen[bytes]] | list[subprocess.Popen[str]]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_two_robots_one_external_controller_both_reach_their_goals(tmp_path: Path) -> None:
    port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    run = subprocess.Popen(
        [sys.executable, "-m", "turnpath_hil.cli", "run", str(TWO_ROBOTS), "--json", "--quiet",
         "--external-controller", "r2", "--port", str(port), "--prefix", prefix, "--wall-timeout", "180",
         "--log-dir", str(tmp_path)],
        cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    stderr: list[str] = []
    ready = threading.Event()

    def read_stderr() -> None:
        for line in run.stderr:  # type: ignore[union-attr]
            stderr.append(line)
            if line.startswith("waiting for external"):
                ready.set()
        ready.set()  # the launcher ended: nobody waits for the line any more

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    procs: list[subprocess.Popen[str]] = [run]
    try:
        assert ready.wait(READY_TIMEOUT_S), "the launcher never said it was waiting"
        assert run.poll() is None, "".join(stderr)
        assert "controller of 'r2'" in "".join(stderr)
        with (tmp_path / "external_controller.log").open("w") as out:
            procs.insert(0, subprocess.Popen(
                [sys.executable, str(REPO / "examples" / "external_controller.py"), "--connect", endpoint,
                 "--prefix", prefix, "--robot", "r2"],
                stdin=subprocess.DEVNULL, stdout=out, stderr=out, text=True,
            ))  # fmt: skip
        out_text, _ = run.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        _stop(procs)
        reader.join(5)
    logs = "\n".join(
        f"{p.name}: {p.read_text(errors='replace')[-1500:]}" for p in sorted(tmp_path.glob("*.log"))
    )
    assert out_text.strip(), "".join(stderr)[-2000:] + logs
    summary = json.loads(out_text)
    assert run.returncode == 0 and summary["outcome"] == "reached", (summary, logs)
    assert summary["scenario"] == "two_robots"
    assert [r["robot"] for r in summary["robots"]] == ["r1", "r2"]
    # The launcher started r1's controller only; r2's is the example.
    assert sorted(p.name for p in tmp_path.glob("controller*.log")) == ["controller-r1.log"]
    for robot in summary["robots"]:
        assert robot["reached"] is True, summary
        assert robot["contacts"] == 0, summary
        assert robot["goal_error_m"] <= 0.03, summary
        assert robot["driven_length_m"] > 4.5, summary  # each drove its own 5.1 m path


HEAD_ON = """\
name: head-on
bounds: [0, 0, 4, 2]
safety_radius: 0.2
robots:
  - name: r1
    start: [0.8, 1.0, 0.0]
    goal: [3.5, 1.0]
  - name: r2
    start: [2.0, 1.0, 3.14159]
    goal: [0.5, 1.0]
"""


def test_two_robots_own_odometry_commands_deadlines_teleport_and_robot_contacts(tmp_path: Path) -> None:
    args = ("--start-paused", "--tick-deadline", "2", "--lidar-rate", "0")
    with running_sim(tmp_path, *args, scenario=HEAD_ON) as sim:
        k1, k2 = sim.keys.for_robot("r1"), sim.keys.for_robot("r2")
        contacts1 = Collector(sim.session, k1.contacts, ContactEvent)
        contacts2 = Collector(sim.session, k2.contacts, ContactEvent)
        truth1 = Collector(sim.session, k1.ground_truth, GroundTruth)
        truth2 = Collector(sim.session, k2.ground_truth, GroundTruth)
        with Driver(sim.session, k1, left=10.0, right=10.0) as drv1, Driver(sim.session, k2) as drv2:
            drv1.enabled.set()
            drv2.enabled.set()  # r2 is commanded to stand still, every tick
            reply = decode(ServiceReply, sim.call("step", encode(StepRequest(n=250)), timeout_s=60))
            assert reply.ok and reply.tick == 250, reply
            status = sim.status().counters
            assert status["missed_deadlines"] == 0, status
            assert status["commands:r1"] == status["commands:r2"] == 250, status

            # Each robot has its own odometry: r1 drove towards r2, r2 stood still until touched.
            first1, first2 = contacts1.get(), contacts2.get()
            assert isinstance(first1, ContactEvent) and isinstance(first2, ContactEvent)
            assert (first1.other, first2.other) == ("robot:r2", "robot:r1")
            assert abs(first1.tick - first2.tick) <= 1
            before = [o for o in drv1.odometry if o.tick < first1.tick]
            assert before[-1].x - before[0].x > 0.7, before[-1]
            still = [o for o in drv2.odometry if o.tick < first1.tick]
            assert len(still) >= 100
            assert max(math.hypot(o.x - 2.0, o.y - 1.0) for o in still) < 1e-3
            assert status["contact_begins:r1"] >= 1 and status["contact_begins:r2"] >= 1, status
            assert status["contacts:r1"] >= 1 and status["contacts:r2"] >= 1, status

            # r2's controller goes silent for one tick: only r2 misses the (shared) deadline.
            drv2.enabled.clear()
            assert decode(ServiceReply, sim.call("step", encode(StepRequest(n=1)), timeout_s=30)).ok
            status = sim.status().counters
            assert (status["missed_deadlines:r1"], status["missed_deadlines:r2"]) == (0, 1), status
            assert status["missed_deadlines"] == 1
            drv2.enabled.set()

            # Teleport is per robot: r2 moves, r1 stays where it is.
            where1 = _truth_at(truth1, 250)
            teleport = encode(TeleportRequest(PoseMsg(3.2, 1.5, 0.0)))
            reply = decode(ServiceReply, _call(sim, k2.teleport, teleport))
            assert reply.ok, reply
            reply = decode(ServiceReply, sim.call("step", encode(StepRequest(n=1)), timeout_s=30))
            t1, t2 = _truth_at(truth1, reply.tick - 1), _truth_at(truth2, reply.tick - 1)
            assert math.hypot(t2.x - 3.2, t2.y - 1.5) < 0.01, t2
            assert math.hypot(t1.x - where1.x, t1.y - where1.y) < 0.05, (t1, where1)
        for collector in (contacts1, contacts2, truth1, truth2):
            collector.close()


def _call(sim: Sim, key: str, payload: bytes) -> bytes:
    reply = call_service(sim.session, key, payload, timeout_s=5.0)
    assert reply is not None, f"no reply from {key}"
    return reply


def _truth_at(collector: Collector, tick: int) -> GroundTruth:
    while True:
        sample = collector.get()
        assert isinstance(sample, GroundTruth)
        if sample.tick >= tick:
            return sample


def test_an_external_controller_for_a_robot_the_scenario_lacks_is_an_error() -> None:
    """``--external-controller NAME`` must name one of the scenario's robots (docs/protocol.md,
    "Outside controllers for several robots"): a typo would otherwise leave every robot to ours."""
    done = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "run", str(TWO_ROBOTS), "--external-controller", "r3"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr == (
        f"turnpath-hil run: --external-controller r3: not a robot of {TWO_ROBOTS} (its robots: r1, r2)\n"
    )
