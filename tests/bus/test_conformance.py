"""Conformance with docs/protocol.md, against the real processes on real Zenoh (loopback).

The test's own session is the hub (it listens on a free 127.0.0.1 port, as the launcher does); the
node under test runs as a separate OS process connected to it, under a fresh prefix. Each
documented input message is sent on its key and must be *accepted* (it has the documented effect);
each documented error case (not JSON, wrong version, unknown field, missing field, wrong type, NaN
literal, 1e308, oversize) must be *rejected* the documented way: counted in the node's status
counters as ``rejected:<key>:<reason>``, a malformed service request answered with an error reply
whose text starts with ``rejected:``, and the process keeps running and keeps working.

Every output the nodes publish is decoded with the product's strict decoders on the way.
"""

from __future__ import annotations

import json
import math
import queue
import subprocess
import sys
import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import pytest
import zenoh

from tests.conftest import REPO, SCENARIOS, free_port
from turnpath_hil.bus import BusConfig, Keys, decode, encode, open_session
from turnpath_hil.bus.messages import (
    Clock,
    ContactEvent,
    ControllerStatus,
    GoalRequest,
    GroundTruth,
    LaserScan,
    LineSegmentMsg,
    LoadRequest,
    Odometry,
    PathMessage,
    PlannerStatus,
    PlanRequest,
    PoseMsg,
    ResetRequest,
    RobotDescription,
    ServiceReply,
    SimStatus,
    StepRequest,
    TeleportRequest,
    TwistCommand,
    WatchdogEvent,
    WheelCommand,
    WorldMessage,
)
from turnpath_hil.errors import MessageError
from turnpath_hil.nodes.common import declare_publisher, wait_for_liveliness

pytestmark = pytest.mark.slow

T = TypeVar("T")
FIG9A = SCENARIOS / "paper" / "fig9a.yaml"
UP_TIMEOUT_S = 60.0  # wall seconds for a node to declare its liveliness token
WAIT_S = 20.0  # wall seconds for any one expected message


# ---- the documented error cases ------------------------------------------------------------------


def error_cases(
    valid: dict[str, Any], number: str | tuple[str, int], required: str
) -> list[tuple[str, bytes, str]]:
    """(case id, payload, documented reason) for each error case, made from the valid message ``valid``.

    ``number`` names a float field of the type (or ``(field, index)`` of a float inside a list),
    ``required`` a field without a default.
    """
    body = {"v": 1, **valid}

    def with_number(value: Any) -> bytes:
        d = json.loads(json.dumps(body))
        if isinstance(number, tuple):
            d[number[0]][number[1]] = value
        else:
            d[number] = value
        return json.dumps(d).encode()

    return [
        ("not_json", b'{"v": 1, "x": ', "not_json"),
        ("not_utf8", b"\xff\xfe{}", "not_json"),
        ("wrong_version", json.dumps({**body, "v": 2}).encode(), "bad_version"),
        ("unknown_field", json.dumps({**body, "colour": "red"}).encode(), "unknown_field"),
        (
            "missing_field",
            json.dumps({k: v for k, v in body.items() if k != required}).encode(),
            "missing_field",
        ),
        ("wrong_type_string", with_number("1.5"), "bad_type"),
        ("wrong_type_bool", with_number(True), "bad_type"),
        ("nan_literal", with_number(math.nan), "not_finite"),
        ("infinity_literal", with_number(math.inf), "not_finite"),
        ("1e308", with_number(1e308), "out_of_range"),
        ("oversize", json.dumps({**body, "pad": "x" * (64 * 1024)}).encode(), "too_large"),
    ]


GOAL = {"x": 1.5, "y": 2.5, "seq": 1}
ODOM = {
    "tick": 3,
    "t": 0.06,
    "x": 0.5,
    "y": 0.5,
    "yaw": 1.1071,
    "v_m_s": 0.0,
    "w_rad_s": 0.0,
    "left_rad_s": 0.0,
    "right_rad_s": 0.0,
}
PLAN = {"start": [0.5, 0.5], "goal": [1.5, 2.5]}
GOAL_CASES = error_cases(GOAL, "x", "y")
ODOM_CASES = error_cases(ODOM, "x", "yaw")
PLAN_CASES = error_cases(PLAN, ("start", 1), "goal")


def test_error_cases_are_what_the_decoders_reject() -> None:
    """The payloads sent below really are the documented cases (checked without any process)."""
    for cls, cases in (
        (GoalRequest, GOAL_CASES),
        (Odometry, ODOM_CASES),
        (PlanRequest, PLAN_CASES),
        (WheelCommand, WHEEL_CASES),
        (TwistCommand, TWIST_CASES),
    ):
        for case, payload, reason in cases:
            with pytest.raises(MessageError) as err:
                decode(cls, payload)
            assert err.value.reason == reason, (cls.__name__, case, err.value)


# ---- harness: the hub, the node processes, inboxes ------------------------------------------------


class Inbox:
    """Strictly decoded samples of one key; a test waits for one that matches, with a deadline."""

    def __init__(self, session: zenoh.Session, key: str, cls: type) -> None:
        self.key, self.cls = key, cls
        self.items: list[Any] = []
        self.undecodable: list[str] = []
        self._cond = threading.Condition()
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(self.cls, sample.payload.to_bytes())
        except MessageError as exc:
            with self._cond:
                self.undecodable.append(str(exc))
            return
        with self._cond:
            self.items.append(msg)
            self._cond.notify_all()

    def wait_for(self, match: Callable[[Any], bool], timeout_s: float = WAIT_S) -> Any:
        """The first item (old or new) for which ``match`` holds; fails after ``timeout_s``."""
        with self._cond:
            found: list[Any] = []

            def ready() -> bool:
                found[:] = [m for m in self.items if match(m)][:1]
                return bool(found)

            assert self._cond.wait_for(ready, timeout_s), (
                f"nothing matching on {self.key} in {timeout_s} s: {self.items[-3:]}"
            )
            return found[0]

    def snapshot(self) -> list[Any]:
        with self._cond:
            return list(self.items)

    def close(self) -> None:
        self._sub.undeclare()


@dataclass
class Hub:
    """The test's session, listening on a free loopback port; nodes connect to it under ``keys``."""

    session: zenoh.Session
    endpoint: str
    keys: Keys
    logs: Path
    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    inboxes: list[Inbox] = field(default_factory=list)

    def start(self, role: str, *args: str) -> subprocess.Popen[bytes]:
        """``turnpath-hil <role> args`` connected to the hub; its log in ``<logs>/<role>.log``."""
        argv = [
            sys.executable,
            "-m",
            "turnpath_hil.cli",
            "--log-level",
            "INFO",
            role,
            *args,
            "--connect",
            self.endpoint,
            "--prefix",
            self.keys.prefix,
            "--robot",
            self.keys.robot,
        ]
        return self.spawn(role, argv)

    def spawn(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        """Any process of the test (stopped on the way out); its log in ``<logs>/<name>.log``."""
        with open(self.logs / f"{name}.log", "wb") as out:
            proc = subprocess.Popen(argv, cwd=REPO, stdin=subprocess.DEVNULL, stdout=out, stderr=out)
        self.procs[name] = proc
        return proc

    def wait_alive(self, key: str, role: str) -> None:
        assert wait_for_liveliness(self.session, key, UP_TIMEOUT_S), (
            f"{role} never came up:\n{self.log(role)}"
        )

    def log(self, role: str) -> str:
        return (self.logs / f"{role}.log").read_text(errors="replace")[-3000:]

    def inbox(self, key: str, cls: type) -> Inbox:
        box = Inbox(self.session, key, cls)
        self.inboxes.append(box)
        return box

    def publisher(self, key: str) -> Callable[[bytes], None]:
        return declare_publisher(self.session, key)

    def assert_running(self, role: str) -> None:
        assert self.procs[role].poll() is None, (
            f"{role} exited with {self.procs[role].returncode}:\n{self.log(role)}"
        )


def robot_description(name: str = "robot") -> RobotDescription:
    """What a simulator answers on ``P/N/srv/robot`` for the bundled robot (the hub plays that part)."""
    from turnpath_hil.robot_model import load_robot_model

    m = load_robot_model()
    return RobotDescription(
        name=name,
        wheel_radius_m=m.wheel_radius_m,
        wheel_separation_m=m.wheel_separation_m,
        max_wheel_speed_rad_s=m.max_wheel_speed_rad_s,
        max_wheel_accel_rad_s2=75.0,
        max_wheel_torque_nm=m.max_wheel_torque_nm,
        footprint_radius_m=m.footprint_radius_m,
        control_hz=50,
        urdf=m.urdf_path.read_text(),
    )


@contextmanager
def hub(tmp_path: Path) -> Iterator[Hub]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(BusConfig(listen=(endpoint,))) as session:
        h = Hub(session, endpoint, Keys(f"t{uuid.uuid4().hex[:8]}"), tmp_path)
        robot = encode(robot_description(h.keys.robot))
        robot_service = session.declare_queryable(
            h.keys.robot_service, lambda q: q.reply(h.keys.robot_service, robot)
        )
        try:
            yield h
        finally:
            robot_service.undeclare()
            for box in h.inboxes:
                box.close()
            for proc in h.procs.values():
                if proc.poll() is None:
                    proc.terminate()
            for proc in h.procs.values():
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def query(
    session: zenoh.Session,
    key: str,
    payload: bytes | None = None,
    *,
    consolidate: bool = False,
    timeout_s: float = 5.0,
) -> tuple[str, bytes]:
    """("ok", payload) or ("err", payload) of the first reply; ("none", b"") when nobody answered.

    Without ``consolidate`` replies are handed over as they arrive (no consolidation), so a server
    that answers but never ends its query is still tested on its answer.
    """
    mode = zenoh.ConsolidationMode.AUTO if consolidate else zenoh.ConsolidationMode.NONE
    for reply in session.get(key, payload=payload, timeout=timeout_s, consolidation=mode):
        if reply.ok is not None:
            return "ok", reply.ok.payload.to_bytes()
        return "err", reply.err.payload.to_bytes()
    return "none", b""


def rejected(counters: dict[str, int], key: str, reason: str) -> int:
    """The count for (key, reason), under the documented name ``rejected:<key>:<reason>``."""
    return counters.get(f"rejected:{key}:{reason}", 0)


# ---- planner (turnpath-hil planner) ----------------------------------------------------------------


def _planner(h: Hub, *args: str) -> None:
    h.start("planner", *args)
    h.wait_alive(h.keys.alive_planner, "planner")


def test_planner_accepts_odometry_goal_plan_request_and_path_query(tmp_path: Path) -> None:
    with hub(tmp_path) as h:
        k = h.keys
        paths, statuses = h.inbox(k.path, PathMessage), h.inbox(k.planner_status, PlannerStatus)
        _planner(h, str(FIG9A))
        put_odom, put_goal = h.publisher(k.odom), h.publisher(k.goal)

        # Odometry: the next plan starts at the odometry pose, not at the scenario's start. The
        # odometry and the goal are two keys, handed to the planner on two callback threads, so
        # a goal sent right after the odometry may overtake it: send both again (a new goal seq)
        # until a path starts there; a planner that ignores odometry never gets there.
        for seq in range(7, 12):
            put_odom(encode(Odometry(7, 0.14, 0.52, 0.55, 1.1, 0.0, 0.0, 0.0, 0.0)))
            put_goal(encode(GoalRequest(1.5, 2.5, seq=seq)))
            path = paths.wait_for(lambda p, seq=seq: p.goal_seq == seq)
            if path.start == (0.52, 0.55):
                break
        assert (path.status, path.start, path.goal) == ("ok", (0.52, 0.55), (1.5, 2.5))
        assert path.segments and path.turning_points and path.length > math.dist(path.start, path.goal)

        # A query on the path key answers with the latest path.
        kind, raw = query(h.session, k.path)
        assert kind == "ok", raw
        assert decode(PathMessage, raw) == path

        # PlanRequest on the plan service: a PathMessage reply.
        kind, raw = query(h.session, k.plan_service, encode(PlanRequest((0.5, 0.5), (1.5, 2.5))))
        assert kind == "ok", raw
        planned = decode(PathMessage, raw)
        assert planned.status == "ok" and planned.start == (0.5, 0.5) and planned.segments

        # A goal nobody can reach gets a typed no_path, not silence.
        put_goal(encode(GoalRequest(2.5, 2.5, seq=20)))  # inside obstacle 4 of fig9a
        refused = paths.wait_for(lambda p: p.goal_seq == 20)
        assert refused.status == "no_path" and refused.reason == "goal_blocked" and refused.segments == ()

        status = statuses.wait_for(lambda s: s.plans >= 2)
        assert status.state == "ready" and status.world == "paper-fig9a"
        assert [p.seq for p in paths.snapshot()] == sorted({p.seq for p in paths.snapshot()})  # seq increases
        assert paths.undecodable == [] and statuses.undecodable == []
        h.assert_running("planner")


def _planner_with_rejections(h: Hub) -> tuple[PlannerStatus, dict[str, tuple[str, bytes]]]:
    """Send every error case to the planner; the status that follows a good goal, and the service replies."""
    k = h.keys
    paths, statuses = h.inbox(k.path, PathMessage), h.inbox(k.planner_status, PlannerStatus)
    _planner(h, str(FIG9A))
    put_goal, put_odom = h.publisher(k.goal), h.publisher(k.odom)
    for _, payload, _ in GOAL_CASES:
        put_goal(payload)
    for _, payload, _ in ODOM_CASES:
        put_odom(payload)
    replies = {case: query(h.session, k.plan_service, payload) for case, payload, _ in PLAN_CASES}
    # Still working: a good goal after all that is planned, and its status carries the counters.
    put_goal(encode(GoalRequest(1.5, 2.5, seq=42)))
    path = paths.wait_for(lambda p: p.goal_seq == 42)
    assert path.status == "ok" and path.start == (0.5, 0.5)  # no rejected odometry was taken as the pose
    status = statuses.wait_for(lambda s: s.plans >= 1 and s.counters)
    h.assert_running("planner")
    return status, replies


def test_planner_rejects_every_documented_error_case(tmp_path: Path) -> None:
    with hub(tmp_path) as h:
        status, replies = _planner_with_rejections(h)
        k = h.keys
        expected: dict[tuple[str, str], int] = {}
        for key, cases in ((k.goal, GOAL_CASES), (k.odom, ODOM_CASES), (k.plan_service, PLAN_CASES)):
            for _, _, reason in cases:
                expected[(key, reason)] = expected.get((key, reason), 0) + 1
        counted = {kr: rejected(status.counters, *kr) for kr in expected}
        assert counted == expected, status.counters
        for case, (kind, text) in replies.items():
            assert kind == "err" and text.decode().startswith("rejected:"), (case, kind, text)


def test_planner_counters_use_the_documented_names(tmp_path: Path) -> None:
    with hub(tmp_path) as h:
        status, _ = _planner_with_rejections(h)
        sent = sum(1 for _, _, reason in GOAL_CASES if reason == "not_json")
        assert rejected(status.counters, h.keys.goal, "not_json") == sent, status.counters


def test_planner_answers_a_plain_query_with_its_reply_first(tmp_path: Path) -> None:
    with hub(tmp_path) as h:
        _planner(h, str(FIG9A))
        kind, raw = query(
            h.session,
            h.keys.plan_service,
            encode(PlanRequest((0.5, 0.5), (1.5, 2.5))),
            consolidate=True,
            timeout_s=2.0,
        )
        assert kind == "ok", raw


def test_planner_takes_the_world_from_the_world_service_and_counts_a_bad_one(tmp_path: Path) -> None:
    """No scenario file: the planner asks ``P/sim/srv/world`` (served here by the test)."""
    with hub(tmp_path) as h:
        k = h.keys
        world = WorldMessage(
            "served-by-test", (0.0, 0.0, 3.0, 3.0), (), 0.22, PoseMsg(0.5, 0.5, 0.0), (2.5, 2.5)
        )
        served: list[bytes] = [b"this is not a world"]
        asked = threading.Event()

        def on_query(q: zenoh.Query) -> None:
            q.reply(k.sim_service("world"), served[0])
            asked.set()

        queryable = h.session.declare_queryable(k.sim_service("world"), on_query)
        try:
            paths, statuses = h.inbox(k.path, PathMessage), h.inbox(k.planner_status, PlannerStatus)
            _planner(h)
            assert asked.wait(WAIT_S), "the planner never asked for the world"
            served[0] = encode(world)
            h.publisher(k.goal)(encode(GoalRequest(2.5, 2.5, seq=3)))
            path = paths.wait_for(lambda p: p.goal_seq == 3)
            assert path.status == "ok" and path.length == pytest.approx(math.dist((0.5, 0.5), (2.5, 2.5)))
            status = statuses.wait_for(lambda s: s.world == "served-by-test")
            assert rejected(status.counters, k.sim_service("world"), "not_json") >= 1, status.counters
            h.assert_running("planner")
        finally:
            queryable.undeclare()


# ---- controller (turnpath-hil controller) ----------------------------------------------------------


def _line_path(seq: int, start: tuple[float, float], end: tuple[float, float]) -> PathMessage:
    return PathMessage(
        seq, 1, "ok", "", start, end, 0.22, math.dist(start, end), 0.5, 0.1, (), (LineSegmentMsg(start, end),)
    )


def _odom(tick: int, x: float = 0.5, y: float = 0.5, yaw: float = 0.0) -> Odometry:
    return Odometry(tick, tick * 0.02, x, y, yaw, 0.0, 0.0, 0.0, 0.0)


def test_controller_answers_each_odometry_tick_and_follows_a_path(tmp_path: Path) -> None:
    with hub(tmp_path) as h:
        k = h.keys
        cmds, statuses = h.inbox(k.cmd_wheels, WheelCommand), h.inbox(k.controller_status, ControllerStatus)
        h.start("controller")
        h.wait_alive(k.alive_controller, "controller")
        put_odom, put_path = h.publisher(k.odom), h.publisher(k.path)

        put_odom(encode(_odom(0)))
        idle = cmds.wait_for(lambda c: c.tick == 0)
        assert (idle.left_rad_s, idle.right_rad_s) == (0.0, 0.0)  # no path: stand still

        put_path(encode(_line_path(1, (0.5, 0.5), (2.5, 0.5))))  # straight ahead, along +x
        for tick in range(1, 40):
            put_odom(encode(_odom(tick)))
            cmds.wait_for(lambda c, t=tick: c.tick == t)
        status = statuses.wait_for(lambda s: s.path_seq == 1 and s.mode != "idle")  # idle: "I hold it"
        assert status.mode == "line" and status.segment_index == 0
        last = cmds.wait_for(lambda c: c.tick == 39)
        assert last.left_rad_s > 0.5 and last.right_rad_s == pytest.approx(last.left_rad_s, rel=0.05)
        ticks = [c.tick for c in cmds.snapshot()]
        assert ticks == list(range(40))  # exactly one command per odometry sample, carrying its tick
        assert cmds.undecodable == [] and statuses.undecodable == []
        h.assert_running("controller")


def test_controller_ignores_every_documented_error_case_and_keeps_working(tmp_path: Path) -> None:
    with hub(tmp_path) as h:
        k = h.keys
        cmds = h.inbox(k.cmd_wheels, WheelCommand)
        statuses = h.inbox(k.controller_status, ControllerStatus)
        h.start("controller")
        h.wait_alive(k.alive_controller, "controller")
        put_odom, put_path = h.publisher(k.odom), h.publisher(k.path)
        path = {
            "seq": 9,
            "goal_seq": 1,
            "status": "ok",
            "reason": "",
            "start": [0.5, 0.5],
            "goal": [2.5, 0.5],
            "safety_radius": 0.22,
            "length": 2.0,
            "min_clearance": 0.5,
            "planning_ms": 0.1,
            "turning_points": [],
            "segments": [{"kind": "line", "start": [0.5, 0.5], "end": [2.5, 0.5]}],
        }
        path_cases = [(c, p, r) for c, p, r in error_cases(path, "length", "segments") if c != "oversize"]
        path_cases.append(
            ("oversize", json.dumps({"v": 1, **path, "pad": "x" * (1024 * 1024)}).encode(), "too_large")
        )
        for _, payload, _ in path_cases:
            put_path(payload)
        for _, payload, _ in ODOM_CASES:
            put_odom(payload)  # tick 3 in every one: none may be answered
        for tick in range(10, 20):  # like the lockstep simulator: the next tick after the answer
            put_odom(encode(_odom(tick)))
            cmds.wait_for(lambda c, t=tick: c.tick == t)
        assert [c.tick for c in cmds.snapshot()] == list(range(10, 20))
        assert all(c.left_rad_s == 0.0 == c.right_rad_s for c in cmds.snapshot())  # no bad path was taken
        assert statuses.wait_for(lambda s: s.tick >= 14).path_seq == -1
        h.assert_running("controller")


def test_controller_follows_the_highest_path_seq(tmp_path: Path) -> None:
    with hub(tmp_path) as h:
        k = h.keys
        cmds, statuses = h.inbox(k.cmd_wheels, WheelCommand), h.inbox(k.controller_status, ControllerStatus)
        h.start("controller")
        h.wait_alive(k.alive_controller, "controller")
        put_odom, put_path = h.publisher(k.odom), h.publisher(k.path)
        put_path(encode(_line_path(5, (0.5, 0.5), (2.5, 0.5))))
        for tick in range(0, 10):
            put_odom(encode(_odom(tick)))
            cmds.wait_for(lambda c, t=tick: c.tick == t)
        assert statuses.wait_for(lambda s: s.tick >= 5).path_seq == 5
        put_path(encode(_line_path(3, (0.5, 0.5), (0.5, 2.5))))  # an older plan, arriving late
        for tick in range(10, 20):
            put_odom(encode(_odom(tick)))
            cmds.wait_for(lambda c, t=tick: c.tick == t)
        assert statuses.wait_for(lambda s: s.tick >= 15).path_seq == 5


# ---- simulator (turnpath-hil sim) -----------------------------------------------------------------


class Driver:
    """Plays the controller in lockstep: answers each odometry tick with the command set by the test.

    The Zenoh callback only enqueues the tick; a thread of the test publishes the answer.
    """

    def __init__(self, h: Hub) -> None:
        self.keys = h.keys
        self._wheels = h.publisher(h.keys.cmd_wheels)
        self._twist = h.publisher(h.keys.cmd_twist)
        self._ticks: queue.SimpleQueue[int | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._command: tuple[str, float, float] = ("wheels", 0.0, 0.0)
        self._sub = h.session.declare_subscriber(h.keys.odom, self._on_odom)
        self._thread = threading.Thread(target=self._run, name="driver", daemon=True)
        self._thread.start()

    def _on_odom(self, sample: zenoh.Sample) -> None:
        self._ticks.put(json.loads(sample.payload.to_bytes())["tick"])

    def command(self, kind: str, a: float = 0.0, b: float = 0.0) -> None:
        """``wheels`` (left, right) [rad/s], ``twist`` (v [m/s], w [rad/s]) or ``silent`` (answer nothing)."""
        with self._lock:
            self._command = (kind, a, b)

    def _run(self) -> None:
        while (tick := self._ticks.get()) is not None:
            with self._lock:
                kind, a, b = self._command
            if kind == "wheels":
                self._wheels(encode(WheelCommand(tick, a, b)))
            elif kind == "twist":
                self._twist(encode(TwistCommand(tick, a, b)))

    def close(self) -> None:
        self._sub.undeclare()
        self._ticks.put(None)
        self._thread.join(5)


@contextmanager
def simulator(tmp_path: Path, *args: str) -> Iterator[tuple[Hub, Driver]]:
    """The PyBullet simulator on fig9a in lockstep (short tick deadline), and a driver answering it."""
    with hub(tmp_path) as h:
        driver = Driver(h)
        try:
            h.start("sim", str(FIG9A), "--tick-deadline", "0.2", *args)
            h.wait_alive(h.keys.alive_sim, "sim")
            yield h, driver
        finally:
            driver.close()


def sim_status(h: Hub) -> SimStatus:
    kind, raw = query(h.session, h.keys.sim_service("status"))
    assert kind == "ok", raw
    return decode(SimStatus, raw)


def service(h: Hub, name: str, request: Any = None) -> ServiceReply:
    key = h.keys.teleport if name == "teleport" else h.keys.sim_service(name)
    kind, raw = query(h.session, key, None if request is None else encode(request), timeout_s=30.0)
    assert kind == "ok", (name, raw)
    return decode(ServiceReply, raw)


def _near(a: float, b: float, tol: float) -> bool:
    return abs(a - b) <= tol


def test_sim_accepts_wheel_and_twist_commands_and_publishes_every_documented_output(tmp_path: Path) -> None:
    with simulator(tmp_path) as (h, driver):
        k = h.keys
        odom, truth = h.inbox(k.odom, Odometry), h.inbox(k.ground_truth, GroundTruth)
        clock, scan = h.inbox(k.clock, Clock), h.inbox(k.scan, LaserScan)

        driver.command("wheels", 4.0, 4.0)  # WheelCommand: the measured wheel speeds follow
        odom.wait_for(lambda o: _near(o.left_rad_s, 4.0, 0.2) and _near(o.right_rad_s, 4.0, 0.2))
        moved = truth.wait_for(lambda g: math.dist((g.x, g.y), (0.5, 0.5)) > 0.05)
        assert _near(moved.yaw, 1.1071, 0.05)  # straight ahead, along the start heading

        driver.command("twist", 0.1, 0.5)  # TwistCommand, converted with the §2 kinematics
        o = odom.wait_for(lambda o: _near(o.v_m_s, 0.1, 0.01) and _near(o.w_rad_s, 0.5, 0.05))
        assert o.left_rad_s == pytest.approx((0.1 - 0.5 * 0.08) / 0.033, abs=0.3)
        assert o.right_rad_s == pytest.approx((0.1 + 0.5 * 0.08) / 0.033, abs=0.3)

        c = clock.wait_for(lambda c: c.tick >= o.tick)
        assert c.t == pytest.approx(c.tick / 50.0)
        s = scan.wait_for(lambda s: s.tick >= 10)
        assert s.ranges and all(0.0 < r <= s.range_max for r in s.ranges)

        status = sim_status(h)
        assert status.mode == "lockstep" and not status.paused and status.scenario == "paper-fig9a"
        assert status.counters["commands"] > 0
        kind, raw = query(h.session, k.sim_service("world"))
        assert kind == "ok", raw
        world = decode(WorldMessage, raw)
        assert (world.name, len(world.obstacles), world.safety_radius, world.goal) == (
            "paper-fig9a",
            5,
            0.22,
            (1.5, 2.5),
        )
        for box in h.inboxes:
            assert box.undecodable == [], (box.key, box.undecodable[:3])
        h.assert_running("sim")


def test_sim_services_pause_step_resume_teleport_reset_load(tmp_path: Path) -> None:
    with simulator(tmp_path) as (h, driver):
        k = h.keys
        truth = h.inbox(k.ground_truth, GroundTruth)
        driver.command("wheels", 0.0, 0.0)
        truth.wait_for(lambda g: g.tick >= 5)

        assert service(h, "pause").ok
        paused = sim_status(h)
        assert paused.paused and sim_status(h).tick == paused.tick  # time stands still
        stepped = service(h, "step", StepRequest(10))  # answered after the ten ticks
        assert stepped.ok and stepped.tick == paused.tick + 10
        assert service(h, "resume").ok
        assert not sim_status(h).paused

        assert service(h, "teleport", TeleportRequest(PoseMsg(2.0, 0.5, 1.57))).ok
        g = truth.wait_for(lambda g: math.dist((g.x, g.y), (2.0, 0.5)) < 0.02)
        assert _near(g.yaw, 1.57, 0.02)

        reset = service(h, "reset", ResetRequest())  # {"v": 1}: the scenario's start
        assert reset.ok and reset.tick == 0
        truth.wait_for(lambda g: g.tick == 0 and math.dist((g.x, g.y), (0.5, 0.5)) < 0.02)

        fig10a = SCENARIOS / "paper" / "fig10a.yaml"
        assert service(h, "load", LoadRequest(str(fig10a))).ok
        kind, raw = query(h.session, k.sim_service("world"))
        assert kind == "ok" and decode(WorldMessage, raw).name == "paper-fig10a", raw
        assert sim_status(h).scenario == "paper-fig10a"
        h.assert_running("sim")


def test_sim_watchdog_and_contact_events(tmp_path: Path) -> None:
    with simulator(tmp_path) as (h, driver):
        k = h.keys
        odom, watchdog = h.inbox(k.odom, Odometry), h.inbox(k.watchdog, WatchdogEvent)
        contacts = h.inbox(k.contacts, ContactEvent)

        driver.command("wheels", 3.0, 3.0)
        odom.wait_for(lambda o: _near(o.left_rad_s, 3.0, 0.2))
        driver.command(
            "silent"
        )  # no command any more: after 0.25 s of sim time the watchdog stops the wheels
        event = watchdog.wait_for(lambda e: True)
        assert event.idle_s >= 0.25 - 1e-9
        odom.wait_for(lambda o: o.tick > event.tick and abs(o.left_rad_s) < 0.3 and abs(o.right_rad_s) < 0.3)

        assert service(h, "teleport", TeleportRequest(PoseMsg(0.25, 2.5, math.pi))).ok  # facing the west wall
        driver.command("wheels", 5.0, 5.0)
        hit = contacts.wait_for(lambda c: True)
        assert hit.other == "wall" and hit.x < 0.2 and hit.normal_force_n > 0
        assert sim_status(h).counters["contacts"] >= 1
        h.assert_running("sim")


WHEELS = {"tick": 0, "left_rad_s": 1.0, "right_rad_s": 1.0}
TWIST = {"tick": 0, "v_m_s": 0.1, "w_rad_s": 0.0}
WHEEL_CASES = [
    *error_cases(WHEELS, "left_rad_s", "right_rad_s"),
    ("beyond_1000_rad_s", json.dumps({"v": 1, **WHEELS, "left_rad_s": 1001.0}).encode(), "out_of_range"),
    ("float_tick", json.dumps({"v": 1, **WHEELS, "tick": 1.0}).encode(), "bad_type"),
]
TWIST_CASES = error_cases(TWIST, "v_m_s", "w_rad_s")
#: (service, payload, reason): malformed service requests.
SERVICE_CASES = [
    ("reset", b"{not json", "not_json"),
    ("reset", b'{"v": 2}', "bad_version"),
    ("step", b'{"v": 1, "n": 0}', "out_of_range"),
    ("step", b'{"v": 1, "n": 1.5}', "bad_type"),
    ("teleport", b'{"v": 1}', "missing_field"),
    ("teleport", b'{"v": 1, "pose": {"x": NaN, "y": 0.5, "yaw": 0.0}}', "not_finite"),
    ("teleport", b'{"v": 1, "pose": {"x": 1e308, "y": 0.5, "yaw": 0.0}}', "out_of_range"),
    ("load", b'{"v": 1, "path": "x.yaml", "force": true}', "unknown_field"),
    ("load", b'{"v": 1, "path": "' + b"x" * (64 * 1024) + b'"}', "too_large"),
]


def _service_key(k: Keys, name: str) -> str:
    return k.teleport if name == "teleport" else k.sim_service(name)


def _send_rejects(h: Hub) -> dict[str, tuple[str, bytes]]:
    """Publish every bad command and send every malformed service request; the service replies."""
    put_wheels, put_twist = h.publisher(h.keys.cmd_wheels), h.publisher(h.keys.cmd_twist)
    for _, payload, _ in WHEEL_CASES:
        put_wheels(payload)
    for _, payload, _ in TWIST_CASES:
        put_twist(payload)
    return {
        f"{name}:{reason}": query(h.session, _service_key(h.keys, name), payload, timeout_s=30.0)
        for name, payload, reason in SERVICE_CASES
    }


def test_sim_rejects_every_documented_error_case(tmp_path: Path) -> None:
    with simulator(tmp_path) as (h, driver):
        k = h.keys
        odom = h.inbox(k.odom, Odometry)
        driver.command("wheels", 4.0, 4.0)
        odom.wait_for(lambda o: _near(o.left_rad_s, 4.0, 0.2) and _near(o.right_rad_s, 4.0, 0.2))
        replies = _send_rejects(h)

        expected: dict[str, int] = {}
        for key, cases in ((k.cmd_wheels, WHEEL_CASES), (k.cmd_twist, TWIST_CASES)):
            for _, _, reason in cases:
                expected[f"rejected:{key}:{reason}"] = expected.get(f"rejected:{key}:{reason}", 0) + 1
        for name, _, reason in SERVICE_CASES:
            tag = f"rejected:{_service_key(k, name)}:{reason}"
            expected[tag] = expected.get(tag, 0) + 1
        # The commands were published before the service requests were answered, and the simulator
        # handles its inbox in order: the counters are complete in the first status after them.
        status = sim_status(h)
        assert {tag: status.counters.get(tag, 0) for tag in expected} == expected, status.counters

        for case, (kind, raw) in replies.items():  # an error reply "rejected:<reason>: ..."
            reason = case.split(":")[1]
            assert kind == "err" and raw.decode().startswith(f"rejected:{reason}"), (case, kind, raw)
        # A rejected command changes nothing: the last valid one stays in force.
        after = odom.wait_for(lambda o: o.tick > status.tick)
        assert _near(after.left_rad_s, 4.0, 0.2) and _near(after.right_rad_s, 4.0, 0.2), after
        h.assert_running("sim")
