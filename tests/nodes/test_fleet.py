"""Several robots in one world through the real processes of ``run`` (``turnpath_hil.launch``):
each robot planned from its own start (four lanes split by walls), fleets of 8 and 16 robots in
lockstep with our controllers and with a mix of outside ones (examples/external_controller.py).

Real PyBullet, real Zenoh on loopback, a fresh port and prefix each. The 16-robot and the mixed
fleets are ``soak`` (README's soak command): the default command keeps the 8-robot fleet only.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

import turnpath_hil as th
from tests.conftest import REPO, SCENARIOS, free_port
from turnpath_hil.bus import BusConfig, Keys, decode, open_session
from turnpath_hil.bus.messages import PathMessage

pytestmark = pytest.mark.slow

FLEET = SCENARIOS / "fleet"
FOUR_LANES = FLEET / "four_lanes.yaml"


@contextmanager
def paths_seen(endpoint: str, prefix: str, names: list[str]) -> Iterator[dict[str, PathMessage]]:
    """Every robot's published path (``P/N/path``) while the run lasts: subscribed, and asked for
    once (the planner answers a query with its latest path) in case one went out before."""
    got: dict[str, PathMessage] = {}
    lock = threading.Lock()

    def take(key: str, payload: bytes) -> None:
        name = key.split("/")[-2]
        msg = decode(PathMessage, payload)
        with lock:
            if name not in got or msg.seq > got[name].seq:
                got[name] = msg

    with open_session(BusConfig(connect=(endpoint,), connect_timeout_s=30.0)) as session:
        sub = session.declare_subscriber(
            f"{prefix}/*/path", lambda s: take(str(s.key_expr), s.payload.to_bytes())
        )
        try:
            for name in names:
                for reply in session.get(Keys(prefix, name).path, timeout=2.0):
                    if reply.ok is not None:
                        take(str(reply.ok.key_expr), reply.ok.payload.to_bytes())
            yield got
        finally:
            sub.undeclare()


def test_four_lanes_each_robot_planned_from_its_own_start_and_every_robot_reaches() -> None:
    """A world split by walls into four lanes: a path from another robot's start would be
    ``goal_enclosed`` (robots 2-4 from robot 1's start), so each robot's path must begin at its own."""
    sc = th.load_scenario(FOUR_LANES)
    names = [r.name for r in sc.robots]
    assert len(names) == 4
    for i in range(1, 4):  # the shape makes the point: from the first robot's start, no path
        first = (sc.robots[0].start.x, sc.robots[0].start.y)
        assert isinstance(th.plan(sc, robot=i, start=first), th.NoPath)
    prefix = f"t{uuid.uuid4().hex[:8]}"
    with th.launch(sc, port=free_port(), prefix=prefix, wall_timeout_s=180.0) as run:
        assert run.ready(60.0)
        with paths_seen(run.endpoint, run.prefix, names) as paths:
            summary = run.wait(240.0)
    assert summary.outcome == "reached" and summary.passed, summary
    assert [r.robot for r in summary.robots] == names
    assert sorted(paths) == sorted(names)
    for spec in sc.robots:
        path = paths[spec.name]
        assert path.status == "ok", path
        first = path.segments[0]
        x0, y0 = first.start if first.KIND == "line" else (
            first.center[0] + first.radius * math.cos(first.start_angle),
            first.center[1] + first.radius * math.sin(first.start_angle),
        )  # fmt: skip
        assert math.hypot(x0 - spec.start.x, y0 - spec.start.y) < 1e-6, (spec.name, path.segments[0])
        assert path.start == pytest.approx((spec.start.x, spec.start.y), abs=1e-9)
        assert path.goal == pytest.approx(spec.goal, abs=1e-9)
    for robot in summary.robots:
        assert robot.reached and robot.contacts == 0, robot
        assert robot.max_cross_track_m <= 0.1, robot  # no detour from another lane's start


def _outside_controller(endpoint: str, prefix: str, robot: str, log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen(
            [sys.executable, str(REPO / "examples" / "external_controller.py"), "--connect", endpoint,
             "--prefix", prefix, "--robot", robot],
            stdin=subprocess.DEVNULL, stdout=out, stderr=out,
        )  # fmt: skip


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def drive_fleet(
    scenario: Path, tmp_path: Path, outside: tuple[str, ...] = ()
) -> tuple[th.Scenario, th.RunSummary]:
    """``launch`` the scenario in lockstep, the robots in ``outside`` each driven by its own
    examples/external_controller.py process, ours for the rest; the summary."""
    sc = th.load_scenario(scenario)
    procs: list[subprocess.Popen[bytes]] = []
    options = {"port": free_port(), "prefix": f"t{uuid.uuid4().hex[:8]}", "log_dir": tmp_path}
    try:
        with th.launch(sc, external_controllers=outside, wall_timeout_s=400.0, start_timeout_s=120.0,
                       **options) as run:  # fmt: skip
            assert run.ready(120.0)
            for name in outside:
                log = tmp_path / f"outside-{name}.log"
                procs.append(_outside_controller(run.endpoint, run.prefix, name, log))
            summary = run.wait(450.0)
    finally:
        _stop(procs)
    return sc, summary


def check_fleet(sc: th.Scenario, summary: th.RunSummary, tmp_path: Path) -> None:
    """Every robot has its verdict in the summary, reached, untouched, on its own path."""
    logs = "\n".join(
        f"{p.name}: {p.read_text(errors='replace')[-800:]}" for p in sorted(tmp_path.glob("*.log"))
    )
    names = [r.name for r in sc.robots]
    assert [r.robot for r in summary.robots] == names
    assert summary.outcome == "reached" and summary.passed, (summary, logs)
    assert summary.missed_deadlines == 0, summary  # lockstep: every command of every tick in time
    for robot in summary.robots:
        assert robot.outcome == "reached" and robot.reached, robot
        assert robot.contacts == 0 and robot.watchdog_events == 0, robot
        assert robot.goal_error_m <= 0.05 and robot.max_cross_track_m <= 0.1, robot
        assert robot.driven_length_m > 0.9 * robot.planned_length_m > 2.5, robot


def test_a_fleet_of_8_robots_in_lockstep_with_our_controllers(tmp_path: Path) -> None:
    sc, summary = drive_fleet(FLEET / "fleet_8.yaml", tmp_path)
    check_fleet(sc, summary, tmp_path)
    assert sorted(p.name for p in tmp_path.glob("controller*.log")) == [
        f"controller-{r.name}.log" for r in sc.robots
    ]


@pytest.mark.soak
def test_a_fleet_of_16_robots_in_lockstep_with_our_controllers(tmp_path: Path) -> None:
    sc, summary = drive_fleet(FLEET / "fleet_16.yaml", tmp_path)
    check_fleet(sc, summary, tmp_path)


@pytest.mark.soak
@pytest.mark.parametrize(
    ("name", "outside"),
    [
        pytest.param("fleet_8", ("f02", "f05", "f07"), id="8-robots-3-outside"),
        pytest.param("fleet_16", ("f01", "f04", "f08", "f11", "f16"), id="16-robots-5-outside"),
    ],
)
def test_a_fleet_with_outside_controllers_among_ours(
    tmp_path: Path, name: str, outside: tuple[str, ...]
) -> None:
    sc, summary = drive_fleet(FLEET / f"{name}.yaml", tmp_path, outside)
    check_fleet(sc, summary, tmp_path)
    ours = sorted(p.name for p in tmp_path.glob("controller*.log"))
    assert ours == [f"controller-{r.name}.log" for r in sc.robots if r.name not in outside]
