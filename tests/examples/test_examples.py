"""Each example in ``examples/`` in the closed loop it claims: real processes, real Zenoh on loopback.

``turnpath-hil run SCENARIO --<role> external`` leaves one role to the example (the launcher prints
"waiting for external ..." once its hub listens); the example connects to the hub and the run must
reach the goal without contact. The verdict comes from ``run --json``, which the launcher computes
from the simulator's ground truth; the test's own session also listens on the hub and strictly
decodes what the example publishes, with the product's decoders.
"""

from __future__ import annotations

import ast
import importlib.util
import itertools
import json
import math
import subprocess
import sys
import threading
import types
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from shapely.geometry import LineString, Point, Polygon, box

from tests.conftest import REPO, SCENARIOS, free_port
from turnpath_hil.bus import BusConfig, Keys, RejectCounter, encode, open_session
from turnpath_hil.bus.messages import ControllerStatus, Odometry, PathMessage, PlannerStatus, WheelCommand

EXAMPLES = REPO / "examples"
FIG9A = SCENARIOS / "paper" / "fig9a.yaml"
FIG9A_START = ("0.5", "0.5", "1.1071")  # fig9a.yaml robot.start, in metres
READY_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 240.0


@dataclass
class Launch:
    """A ``turnpath-hil run`` process, its hub endpoint and keys, and the examples started beside it."""

    proc: subprocess.Popen[str]
    endpoint: str
    keys: Keys
    logs: Path
    stderr: list[str] = field(default_factory=list)
    ready: threading.Event = field(default_factory=threading.Event)
    extras: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def start_example(self, script: str, *args: str) -> None:
        """Run ``examples/<script>`` against the hub, its output in ``<logs>/<script>.log``."""
        argv = [
            sys.executable,
            str(EXAMPLES / script),
            "--connect",
            self.endpoint,
            "--prefix",
            self.keys.prefix,
            "--robot",
            self.keys.robot,
            *args,
        ]
        with open(self.logs / f"{script}.log", "wb") as out:
            self.extras.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out))

    def result(self) -> dict[str, Any]:
        """Wait for the run to end; its ``--json`` summary (the assertion shows every log on failure)."""
        out, _ = self.proc.communicate(timeout=RUN_TIMEOUT_S)
        assert out.strip(), self.explain()
        summary = json.loads(out)
        summary["returncode"] = self.proc.returncode
        return summary

    def explain(self) -> str:
        logs = {p.name: p.read_text(errors="replace")[-1500:] for p in sorted(self.logs.glob("*.log"))}
        return f"launcher stderr: {''.join(self.stderr)[-1500:]}\n" + "\n".join(
            f"{k}: {v}" for k, v in logs.items()
        )


@contextmanager
def launch(scenario: Path, *run_args: str, logs: Path) -> Iterator[Launch]:
    """Start ``run scenario run_args`` on a free port with a fresh prefix; stop everything on the way out."""
    port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
    argv = [
        sys.executable,
        "-m",
        "turnpath_hil.cli",
        "run",
        str(scenario),
        *run_args,
        "--port",
        str(port),
        "--prefix",
        prefix,
        "--json",
        "--quiet",
        "--wall-timeout",
        "180",
    ]
    proc = subprocess.Popen(
        argv, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    run = Launch(proc, f"tcp/127.0.0.1:{port}", Keys(prefix), logs)

    def read_stderr() -> None:
        for line in proc.stderr:  # type: ignore[union-attr]
            run.stderr.append(line)
            if line.startswith("waiting for external"):
                run.ready.set()
        run.ready.set()  # the launcher ended: nobody waits for the line any more

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        assert run.ready.wait(READY_TIMEOUT_S), "the launcher never said it was waiting"
        assert proc.poll() is None, run.explain()
        yield run
    finally:
        for p in [*run.extras, proc]:
            if p.poll() is None:
                p.terminate()
        for p in [*run.extras, proc]:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        reader.join(5)
        if proc.stdout is not None:
            proc.stdout.close()


class Tap:
    """The test's own session on the hub: strictly decodes samples of given types into lists."""

    def __init__(self, session: Any, wanted: dict[str, type]) -> None:
        self.rejects = RejectCounter("test")
        self.got: dict[str, list[Any]] = {key: [] for key in wanted}
        self.lock = threading.Lock()
        self._subs = [session.declare_subscriber(key, self._sink(key, cls)) for key, cls in wanted.items()]

    def _sink(self, key: str, cls: type) -> Any:
        decode = self.rejects.decoder(cls, key)

        def on_sample(sample: Any) -> None:
            msg = decode(sample.payload.to_bytes())
            if msg is not None:
                with self.lock:
                    self.got[key].append(msg)

        return on_sample

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def assert_reached(summary: dict[str, Any], explain: str, *, cross_track_m: float = 0.03) -> None:
    assert summary["returncode"] == 0 and summary["outcome"] == "reached", (summary, explain)
    assert summary["reached"] is True
    assert summary["contacts"] == 0
    assert summary["goal_error_m"] <= 0.03, summary
    assert summary["max_cross_track_m"] <= cross_track_m, summary
    assert summary["min_clearance_m"] >= summary["safety_radius_m"] - 0.02, summary


# ---- examples/external_controller.py: the controller role ---------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_external_controller_drives_fig9a_to_the_goal(mode: str, tmp_path: Path) -> None:
    """The pure-pursuit example replaces the product's controller against the real PyBullet simulator.

    In lockstep it must answer every odometry tick with exactly one command for that tick; its
    statuses must decode with the product's ControllerStatus (the launcher ends the run on "done").
    """
    flags = ["--controller", "external"] + (["--realtime"] if mode == "realtime" else [])
    with (
        launch(FIG9A, *flags, logs=tmp_path) as run,
        open_session(BusConfig(connect=(run.endpoint,))) as session,
    ):
        k = run.keys
        tap = Tap(
            session,
            {
                k.odom: Odometry,
                k.cmd_wheels: WheelCommand,
                k.controller_status: ControllerStatus,
                k.path: PathMessage,
            },
        )
        try:
            run.start_example("external_controller.py")
            summary = run.result()
        finally:
            tap.close()
    assert_reached(summary, run.explain())
    with tap.lock:
        odom, cmds, statuses = (list(tap.got[key]) for key in (k.odom, k.cmd_wheels, k.controller_status))
        paths = list(tap.got[k.path])
    assert tap.rejects.snapshot() == {}  # every status and command decoded strictly
    assert [s.mode for s in statuses if s.mode == "done"], statuses[-3:]
    assert {s.path_seq for s in statuses if s.mode == "done"} == {paths[-1].seq}  # the one plan, followed
    if mode == "lockstep":
        answered = [c.tick for c in cmds]
        first = answered[0]  # ticks before the controller came up went unanswered (deadline misses)
        ticks = [o.tick for o in odom if first <= o.tick < odom[-1].tick]
        assert len(ticks) > 200
        assert sorted(answered[: len(ticks)]) == ticks  # one command per tick, for that tick, none missed


# ---- examples/external_planner.py: the planner role ---------------------------------------------

OPEN = """\
name: open-straight
units: m
bounds: [0, 0, 3, 3]
obstacles:
  - circle: [2.2, 0.8, 0.25]
  - polygon: [[0.6, 1.9], [1.1, 1.9], [1.1, 2.4], [0.6, 2.4]]
robot:
  start: [0.5, 0.5, 0.7580]   # facing the goal
safety_radius: 0.22
goal: [2.4, 2.3]
"""
OPEN_START, OPEN_GOAL = (0.5, 0.5), (2.4, 2.3)


def open_line_clearance() -> float:
    """The straight line's distance to the open scenario's walls and obstacles (shapely, independent)."""
    line = LineString([OPEN_START, OPEN_GOAL])
    walls = box(0, 0, 3, 3).exterior
    square = Polygon([(0.6, 1.9), (1.1, 1.9), (1.1, 2.4), (0.6, 2.4)])
    return min(line.distance(walls), line.distance(square), line.distance(Point(2.2, 0.8)) - 0.25)


@pytest.mark.slow
@pytest.mark.parametrize("sim", ["pybullet", "fake_robot"])
def test_external_planner_answers_the_goal_with_a_straight_line(sim: str, tmp_path: Path) -> None:
    """The straight-line example replaces the product's planner; the product's controller follows it.

    It takes the world from the world service (its path reports the line's true clearance): the
    PyBullet simulator's, or with the fake robot (``--sim external``) the launcher's.
    """
    scenario = tmp_path / "open.yaml"
    scenario.write_text(OPEN)
    flags = ["--planner", "external"] + (["--sim", "external"] if sim == "fake_robot" else [])
    with (
        launch(scenario, *flags, logs=tmp_path) as run,
        open_session(BusConfig(connect=(run.endpoint,))) as session,
    ):
        k = run.keys
        tap = Tap(session, {k.path: PathMessage, k.planner_status: PlannerStatus})
        try:
            if sim == "fake_robot":
                run.start_example("fake_robot.py", "--start", "0.5", "0.5", "0.7580")
            run.start_example("external_planner.py")
            summary = run.result()
        finally:
            tap.close()
    assert_reached(summary, run.explain())
    assert tap.rejects.snapshot() == {}
    with tap.lock:
        paths, statuses = list(tap.got[k.path]), list(tap.got[k.planner_status])
    path = paths[-1]
    assert (path.status, path.goal_seq, path.turning_points) == ("ok", 1, ())
    assert [seg.KIND for seg in path.segments] == ["line"]
    assert path.segments[0].end == OPEN_GOAL and path.goal == OPEN_GOAL
    assert math.dist(path.start, OPEN_START) < 0.01  # planned from the robot's odometry pose
    assert path.length == pytest.approx(math.dist(path.start, OPEN_GOAL))
    assert summary["planned_length_m"] == pytest.approx(path.length)
    assert [p.seq for p in paths] == sorted({p.seq for p in paths})  # seq increases
    # it used the world service: the simulator's, or with the fake robot the launcher's own
    assert path.min_clearance == pytest.approx(open_line_clearance(), abs=0.01)
    assert statuses and statuses[-1].world == "open-straight"


# ---- examples/fake_robot.py: the simulator role -------------------------------------------------


@pytest.mark.slow
def test_fake_robot_stands_in_for_the_simulator(tmp_path: Path) -> None:
    """The product's planner and controller drive the unicycle of examples/fake_robot.py to fig9a's goal."""
    with launch(FIG9A, "--sim", "external", logs=tmp_path) as run:
        run.start_example("fake_robot.py", "--start", *FIG9A_START)
        summary = run.result()
    assert_reached(summary, run.explain())
    assert summary["driven_length_m"] >= 0.98 * summary["planned_length_m"]
    assert summary["planned_length_m"] > 2.0  # the turning-point path around obstacle 1, not a straight line


# ---- examples/minimal_simulator.py and minimal_planner.py: the documented minimal parts -------

DETOUR = """\
name: box-detour
units: m
bounds: [0, 0, 3, 3]
obstacles:
  - polygon: [[1.2, 1.2], [1.8, 1.2], [1.8, 1.8], [1.2, 1.8]]
robot:
  start: [0.5, 0.5, 0.7854]   # facing the goal, across the box
safety_radius: 0.22
goal: [2.5, 2.5]
"""
DETOUR_START = ("0.5", "0.5", "0.7854")
PATH_CHECKS = ["path_start", "path_goal", "path_connected", "path_clearance"]


def _checks(summary: dict[str, Any]) -> dict[str, bool]:
    return {c["check"]: c["passed"] for c in summary["checks"]}


@pytest.mark.slow
def test_minimal_simulator_and_planner_take_their_roles(tmp_path: Path) -> None:
    """Both minimal parts at once, with the product's controller: the simulator ticks only after
    the launcher's resume (tick 0 comes after RunInfo, which follows the path), the polyline passes every
    path check, and the verdict is judged from the simulator's ground truth."""
    scenario = tmp_path / "detour.yaml"
    scenario.write_text(DETOUR)
    with (
        launch(scenario, "--sim", "external", "--planner", "external", logs=tmp_path) as run,
        open_session(BusConfig(connect=(run.endpoint,))) as session,
    ):
        k = run.keys
        order: list[str] = []
        lock = threading.Lock()

        def seen(what: str) -> Any:
            def on_sample(sample: Any) -> None:
                with lock:
                    if what != "odom" or "odom" not in order:
                        order.append(what)

            return on_sample

        subs = [
            session.declare_subscriber(key, seen(name))
            for key, name in ((k.path, "path"), (k.run_info, "info"), (k.odom, "odom"))
        ]
        tap = Tap(session, {k.path: PathMessage, k.odom: Odometry})
        try:
            run.start_example("minimal_simulator.py", "--start", *DETOUR_START)
            run.start_example("minimal_planner.py")
            summary = run.result()
        finally:
            tap.close()
            for sub in subs:
                sub.undeclare()
    assert_reached(summary, run.explain(), cross_track_m=0.06)  # our controller rounds the corners
    assert summary["passed"] is True and summary["judged_from"] == "ground_truth"
    assert [c for c in _checks(summary) if c.startswith("path_")] == PATH_CHECKS
    with tap.lock:
        path, first_odom = tap.got[k.path][0], tap.got[k.odom][0]
    assert {seg.KIND for seg in path.segments} == {"line"} and len(path.segments) >= 2  # round the box
    assert summary["path_g1"] is False and summary["max_path_curvature_per_m"] == 0.0  # valid, not G1
    # RunInfo goes out once the path is in, before the resume: the first tick came after it
    assert first_odom.tick == 0 and order.index("odom") > order.index("info")


@pytest.mark.slow
def test_a_path_through_an_obstacle_fails_and_the_pose_collides_without_contacts(tmp_path: Path) -> None:
    """The minimal planner's ``--straight`` line crosses the box; the minimal simulator, without
    ground truth, reports no contacts: the run judges its odometry, sees the footprint reach the box
    (``collision``, ``obstacle:0``) and fails ``path_clearance``."""
    scenario = tmp_path / "detour.yaml"
    scenario.write_text(DETOUR)
    with launch(scenario, "--sim", "external", "--planner", "external", logs=tmp_path) as run:
        run.start_example("minimal_simulator.py", "--start", *DETOUR_START, "--no-ground-truth")
        run.start_example("minimal_planner.py", "--straight")
        summary = run.result()
    assert summary["returncode"] == 1, run.explain()
    assert (summary["outcome"], summary["reason"], summary["contacts"]) == ("collision", "obstacle:0", 0)
    assert summary["judged_from"] == "odometry" == summary["robots"][0]["judged_from"]
    checks = _checks(summary)
    assert (
        not checks["path_clearance"]
        and checks["path_start"]
        and checks["path_goal"]
        and checks["path_connected"]
    )
    footprint = 0.113  # urdf/diffbot.urdf, the scenario's robot
    assert footprint - 0.006 < summary["min_clearance_m"] <= footprint + 0.001  # one tick moves 5 mm at most


@pytest.mark.slow
def test_an_outside_simulator_is_told_the_deadline_and_asked_its_misses(tmp_path: Path) -> None:
    """Neither ground truth nor clock, and a controller that holds its token but never answers:
    the simulator takes the tick deadline from RunInfo (0.01 s, not its own 0.5 s), the sim-time
    limit ends the run from odometry, and ``missed_deadlines`` is the simulator's own count."""
    with (
        launch(
            FIG9A,
            "--sim",
            "external",
            "--controller",
            "external",
            "--tick-deadline",
            "0.01",
            "--path-grace",
            "0.2",
            "--timeout",
            "2",
            logs=tmp_path,
        ) as run,  # fmt: skip
        open_session(BusConfig(connect=(run.endpoint,))) as session,
    ):
        token = session.liveliness().declare_token(run.keys.alive_controller)
        try:
            run.start_example(
                "minimal_simulator.py", "--start", *FIG9A_START, "--no-ground-truth", "--no-clock"
            )
            summary = run.result()
        finally:
            token.undeclare()
    assert summary["outcome"] == "timeout" and summary["judged_from"] == "odometry", run.explain()
    assert summary["sim_time_s"] == pytest.approx(2.02)  # the first tick past the 2 s limit
    assert summary["missed_deadlines"] >= summary["ticks"] > 100  # every tick missed, counted there


# ---- the examples' own promises, without any process --------------------------------------------


def _load_example(name: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "name", ["external_controller", "external_planner", "fake_robot", "minimal_planner", "minimal_simulator"]
)
def test_example_imports_only_zenoh_and_the_standard_library(name: str) -> None:
    tree = ast.parse((EXAMPLES / f"{name}.py").read_text())
    imported = {
        alias.name.split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
    }
    imported |= {
        node.module.split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
    }
    assert imported - set(sys.stdlib_module_names) == {"zenoh"}, imported


def test_docs_link_every_example() -> None:
    doc = (REPO / "docs" / "protocol.md").read_text()
    for name in (
        "external_controller",
        "external_planner",
        "fake_robot",
        "minimal_planner",
        "minimal_simulator",
    ):
        assert f"(../examples/{name}.py)" in doc


def test_external_controller_reads_the_robot_from_the_urdf_like_the_product() -> None:
    from turnpath_hil.robot_model import load_robot_model

    ec = _load_example("external_controller")
    params = ec.params_from_urdf(str(REPO / "urdf" / "diffbot.urdf"), ec.Params())
    model = load_robot_model(None)
    assert params.wheel_radius_m == pytest.approx(model.wheel_radius_m) == pytest.approx(0.033)
    assert params.wheel_separation_m == pytest.approx(model.wheel_separation_m) == pytest.approx(0.16)
    assert params.max_wheel_speed_rad_s == pytest.approx(model.max_wheel_speed_rad_s)
    # §2: v = r (φ̇_R + φ̇_L) / 2, θ̇ = r (φ̇_R − φ̇_L) / 2a
    left, right = ec.wheel_speeds(0.2, 0.5, params)
    assert 0.033 * (left + right) / 2 == pytest.approx(0.2)
    assert 0.033 * (right - left) / 0.16 == pytest.approx(0.5)


def test_external_controller_samples_a_planned_path_onto_its_segments() -> None:
    """The polyline the pure pursuit follows is the planner's line/arc chain (fig9a), densely sampled."""
    from turnpath_hil.bus.convert import path_message
    from turnpath_hil.bus.messages import ArcSegmentMsg
    from turnpath_hil.planner import plan_path, prepare
    from turnpath_hil.scenario import load_scenario

    sc = load_scenario(FIG9A)
    (robot,) = sc.robots
    start, goal, R = (robot.start.x, robot.start.y), robot.goal, sc.safety_radius
    msg = path_message(
        plan_path(sc.world, start, goal, R, prepared=prepare(sc.world, R)),
        seq=1,
        goal_seq=1,
        start=start,
        goal=goal,
        safety_radius=R,
    )
    assert any(isinstance(seg, ArcSegmentMsg) for seg in msg.segments)
    ec = _load_example("external_controller")
    path = ec.sample_path(json.loads(encode(msg)), step_m=0.002)
    assert path.points[0] == pytest.approx(start) and path.goal == pytest.approx(goal)
    assert path.length == pytest.approx(msg.length, abs=1e-3)
    assert (
        max(math.dist(a, b) for a, b in itertools.pairwise(path.points)) <= 0.002 + 1e-9
    )  # one chain, no gaps
    for (x, y), i in zip(path.points, path.segment, strict=True):
        seg = msg.segments[i]
        if isinstance(seg, ArcSegmentMsg):  # every arc sample lies on its danger circle
            assert math.dist((x, y), seg.center) == pytest.approx(seg.radius, abs=1e-9)


# ---- the examples against the protocol's conformance checks (tests/bus/test_conformance.py) -------


def _example_argv(h: Any, script: str, *args: str) -> list[str]:
    return [
        sys.executable,
        str(EXAMPLES / script),
        "--connect",
        h.endpoint,
        "--prefix",
        h.keys.prefix,
        "--robot",
        h.keys.robot,
        "--log-level",
        "INFO",
        *args,
    ]


@pytest.mark.slow
def test_external_planner_passes_the_planner_conformance_checks(tmp_path: Path) -> None:
    """Accepted: odometry, goals, path queries (a plain get, answered and ended at once). Rejected:
    every documented error case, counted under ``rejected:<key>:<reason>``."""
    from tests.bus.test_conformance import GOAL_CASES, ODOM_CASES, hub, query
    from turnpath_hil.bus.messages import GoalRequest

    with hub(tmp_path) as h:
        k = h.keys
        paths, statuses = h.inbox(k.path, PathMessage), h.inbox(k.planner_status, PlannerStatus)
        h.spawn("external_planner", _example_argv(h, "external_planner.py", "--start", "0.5", "0.5"))
        h.wait_alive(k.alive_planner, "external_planner")
        put_goal, put_odom = h.publisher(k.goal), h.publisher(k.odom)

        for seq in range(7, 12):  # a goal may overtake the odometry just before it (two keys): again
            put_odom(encode(Odometry(7, 0.14, 0.52, 0.55, 1.1, 0.0, 0.0, 0.0, 0.0)))
            put_goal(encode(GoalRequest(1.5, 2.5, seq=seq)))
            path = paths.wait_for(lambda p, seq=seq: p.goal_seq == seq)
            if path.start == (0.52, 0.55):
                break
        assert (path.status, path.start, path.goal, len(path.segments)) == ("ok", (0.52, 0.55), (1.5, 2.5), 1)
        kind, raw = query(h.session, k.path, consolidate=True, timeout_s=5.0)
        assert kind == "ok", raw

        for _, payload, _ in GOAL_CASES:
            put_goal(payload)
        for _, payload, _ in ODOM_CASES:
            put_odom(payload)
        first = seq - 6  # goals planned so far
        put_goal(encode(GoalRequest(2.0, 2.0, seq=20)))
        assert paths.wait_for(lambda p: p.goal_seq == 20).start == (0.52, 0.55)  # no bad odometry was taken
        expected: dict[str, int] = {}
        for key, cases in ((k.goal, GOAL_CASES), (k.odom, ODOM_CASES)):
            for _, _, reason in cases:
                expected[f"rejected:{key}:{reason}"] = expected.get(f"rejected:{key}:{reason}", 0) + 1
        # Goals and odometry arrive on different keys, so the last bad odometry may be counted after
        # the second plan: wait for the status (published once a second too) that counted them all.
        status = statuses.wait_for(lambda s: s.plans == first + 1 and s.counters == expected)
        assert status.counters == expected
        assert [p.seq for p in paths.snapshot()] == list(range(1, first + 2))
        assert paths.undecodable == [] and statuses.undecodable == []
        h.assert_running("external_planner")


@pytest.mark.slow
def test_external_controller_passes_the_controller_conformance_checks(tmp_path: Path) -> None:
    """One command per odometry tick, for that tick; follows the highest path seq; bad input ignored."""
    from tests.bus.test_conformance import ODOM_CASES, _line_path, _odom, _path_putter, hub

    with hub(tmp_path) as h:
        k = h.keys
        cmds, statuses = h.inbox(k.cmd_wheels, WheelCommand), h.inbox(k.controller_status, ControllerStatus)
        h.spawn("external_controller", _example_argv(h, "external_controller.py"))
        h.wait_alive(k.alive_controller, "external_controller")
        put_odom, put_path = h.publisher(k.odom), _path_putter(h)  # in parts, as the planner sends it

        def tick(t: int) -> WheelCommand:
            put_odom(encode(_odom(t)))
            return cmds.wait_for(lambda c: c.tick == t)

        assert (tick(0).left_rad_s, tick(1).right_rad_s) == (0.0, 0.0)  # no path: stand still
        put_path(_line_path(5, (0.5, 0.5), (2.5, 0.5)))
        for t in range(2, 12):
            cmd = tick(t)
        assert cmd.left_rad_s > 0.5 and cmd.right_rad_s == pytest.approx(cmd.left_rad_s, rel=0.05)
        assert statuses.wait_for(lambda s: s.tick >= 9).path_seq == 5

        put_path(_line_path(3, (0.5, 0.5), (0.5, 2.5)))  # an older plan arriving late: ignored
        for _, payload, _ in ODOM_CASES:
            put_odom(payload)  # tick 3 in every one: none may be answered
        h.publisher(k.path_part(0))(b'{"v": 2, "seq": 99, "status": "ok", "segments": []}')
        for t in range(12, 22):
            cmd = tick(t)
        assert cmd.left_rad_s > 0.5 and cmd.right_rad_s == pytest.approx(cmd.left_rad_s, rel=0.05)
        assert statuses.wait_for(lambda s: s.tick >= 19).path_seq == 5
        assert [c.tick for c in cmds.snapshot()] == list(range(22))

        refused = PathMessage(
            6, 2, "no_path", "goal_enclosed", (0.5, 0.5), (2.5, 0.5), 0.22, 0.0, 0.0, 0.1, (), ()
        )
        put_path(refused)
        for t in range(22, 32):
            cmd = tick(t)
        assert (cmd.left_rad_s, cmd.right_rad_s) == (0.0, 0.0)
        status = statuses.wait_for(lambda s: s.tick >= 29)
        assert (status.mode, status.path_seq) == ("no_path", 6)
        assert cmds.undecodable == [] and statuses.undecodable == []
        h.assert_running("external_controller")
