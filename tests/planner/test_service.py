"""PlannerLoop through an in-memory bus with a virtual clock: exact times of paths, parts, statuses.

No network, no threads, no sleeping: the clock moves only while the loop waits, and plans take
the virtual time the test gives them (tests/planner/membus.py), so every path, status and reply
is asserted at its exact time. The Zenoh shell is tested as a process in
tests/bus/test_conformance.py and tests/nodes/test_planner_service.py.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import pytest

from tests.conftest import SCENARIOS
from tests.planner.membus import MemoryBus, VirtualWorker
from turnpath_hil.bus.codec import decode, encode
from turnpath_hil.bus.convert import world_message
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.messages import (
    PathMessage,
    PlannerStatus,
    PlanRequest,
    PolygonMsg,
    PoseMsg,
    RobotStart,
    WorldMessage,
)
from turnpath_hil.bus.paging import assemble, path_parts
from turnpath_hil.planner.service import (
    GoalIn,
    OdomIn,
    PlanJob,
    PlannerConfig,
    PlannerLoop,
    WorldReply,
)
from turnpath_hil.scenario import load_scenario
from turnpath_hil.scenegen import slalom, write_scenario

KEYS = Keys("t", "robot")
FIG9A = SCENARIOS / "paper" / "fig9a.yaml"
FIRST_SEQ = 1000


@pytest.fixture(scope="module")
def fig9a() -> WorldMessage:
    return world_message(load_scenario(FIG9A))


@pytest.fixture(scope="module")
def slalom3(tmp_path_factory: pytest.TempPathFactory) -> WorldMessage:
    """A world whose path has 3 parts (29 segments)."""
    path = write_scenario(tmp_path_factory.mktemp("slalom") / "slalom.yaml", slalom(3))
    return world_message(load_scenario(path))


def run(
    bus: MemoryBus,
    *,
    world: WorldMessage | None = None,
    keys: Keys = KEYS,
    plan_s: Callable[[PlanJob], float] = lambda job: 0.25,
    until: float = 5.0,
) -> tuple[PlannerLoop, VirtualWorker]:
    """Run a loop on ``bus`` until virtual time ``until`` (``world`` None: from the world service)."""
    worker = VirtualWorker(bus, plan_s)
    loop = PlannerLoop(
        keys, bus, bus, worker, world=world, stop=bus.stop, clock=bus.clock, first_seq=FIRST_SEQ
    )
    bus.horizon_s = until
    assert loop.run() == 0
    loop.close()
    return loop, worker


def test_a_goal_is_planned_and_published_in_parts_then_whole(slalom3: WorldMessage) -> None:
    bus = MemoryBus()
    bus.goal(2.3, 0.3, seq=1, at=0.1)
    loop, worker = run(bus, world=slalom3, until=2.0)
    [path] = bus.paths()
    parts = bus.parts()
    # docs/protocol.md: every part, in order, then the whole path with the same seq, all at once
    # when the plan is done (0.1 s + 0.25 s of planning).
    assert len(parts) == 3 and [p.part for p in parts] == [0, 1, 2]
    assert parts == list(path_parts(path)) and assemble(parts) == path
    after_plan = [p.topic for p in bus.published if p.at == pytest.approx(0.35)]
    assert after_plan == ["path_part", "path_part", "path_part", "path", "status"]
    assert (path.seq, path.goal_seq, path.status) == (FIRST_SEQ + 1, 1, "ok")
    assert path.start == (0.4, 1.3) and path.goal == (2.3, 0.3)  # from the world's start: no odometry
    assert len(path.segments) == 29 and path.planning_ms == pytest.approx(250.0)
    assert worker.loaded == ["slalom"] and worker.started == [(0.1, 1)]
    assert (loop.latest, loop.plans, loop.superseded) == (path, 1, 0)


def test_statuses_in_order_with_the_world_from_the_simulator(fig9a: WorldMessage) -> None:
    bus = MemoryBus(serving=encode(fig9a), world_latency_s=0.05)
    bus.goal(1.5, 2.5, seq=1, at=0.2)
    _, worker = run(bus, until=2.5)
    # A poll at 0 (world asked, status published), the world at 0.05 (ready: a change), the goal
    # at 0.2 asks the world again and is planned on its answer at 0.25 (planning), done at 0.5.
    assert bus.statuses() == [
        (0.0, "waiting_world", 0),
        (pytest.approx(0.05), "ready", 0),
        (pytest.approx(0.25), "planning", 0),
        (pytest.approx(0.5), "ready", 1),
        (1.0, "ready", 1),
        (2.0, "ready", 1),
    ]
    assert [t for t, _ in bus.asks] == [0.0, pytest.approx(0.2), 1.0, 2.0]
    [path] = bus.paths()
    assert path.start == (0.5, 0.5)
    assert [p.at for p in bus.published if p.topic == "path"] == [pytest.approx(0.5)]
    # The same bytes every poll: one world, prepared once.
    assert worker.loaded == ["paper-fig9a"]
    assert bus.of("status")[-1] == PlannerStatus("ready", "paper-fig9a", 1, 250.0, {})


def test_a_goal_waits_for_its_world_request_at_most_the_time_out(fig9a: WorldMessage) -> None:
    bus = MemoryBus(serving=encode(fig9a))
    bus.at(1.1, lambda: setattr(bus, "serving", None))  # the simulator stops answering
    bus.goal(1.5, 2.5, seq=1, at=1.2)
    run(bus, until=3.0)
    [path] = bus.paths()
    # Asked at 1.2, given up at 1.7 (PlannerConfig.world_timeout_s), planned on the world known.
    assert [p.at for p in bus.published if p.topic == "path"] == [pytest.approx(1.7 + 0.25)]
    assert path.status == "ok" and path.start == (0.5, 0.5)
    assert PlannerConfig().world_timeout_s == 0.5


def test_a_newer_goal_supersedes_an_older_one_mid_plan(fig9a: WorldMessage) -> None:
    bus = MemoryBus()
    bus.goal(1.5, 2.5, seq=1, at=0.0)  # planned 0 .. 1.0
    bus.goal(0.5, 2.5, seq=2, at=0.2)  # queued behind 1, overtaken by 3: never planned
    bus.goal(2.5, 0.5, seq=3, at=0.4)  # planned 1.0 .. 2.0
    bus.goal(2.5, 0.5, seq=3, at=0.6)  # a resend of the goal in work: nothing
    loop, worker = run(bus, world=fig9a, plan_s=lambda job: 1.0, until=2.5)
    assert worker.started == [(0.0, 1), (1.0, 3)]
    [path] = bus.paths()
    assert (path.goal_seq, path.goal, path.seq) == (3, (2.5, 0.5), FIRST_SEQ + 1)
    assert bus.published[-2].at == 2.0 and {p.goal_seq for p in bus.parts()} == {3}
    assert (loop.plans, loop.superseded) == (2, 2)  # 1 planned and dropped; 2 skipped unplanned
    # planning from the first goal until every job is back; no ready between the jobs.
    assert bus.statuses() == [
        (0.0, "ready", 0),
        (0.0, "planning", 0),
        # goal 1's plan back and dropped, the poll, goal 2's job back unplanned
        (1.0, "planning", 1),
        (1.0, "planning", 1),
        (1.0, "planning", 1),
        (2.0, "ready", 2),
        (2.0, "ready", 2),  # the poll
    ]


def test_a_lost_part_is_asked_again(slalom3: WorldMessage) -> None:
    bus = MemoryBus()
    early = bus.query(KEYS.path_parts, at=0.05)  # before the first plan: no reply, ended at once
    bus.goal(2.3, 0.3, seq=1, at=0.1)
    one = bus.query(KEYS.path_part(1), at=1.0)
    every = bus.query(KEYS.path_parts, at=1.1)
    everything = bus.query("t/**", at=1.2)
    whole = bus.query(KEYS.path, at=1.3)
    loop, _ = run(bus, world=slalom3, until=2.0)
    parts = bus.parts()
    assert bus.answers_to(early) == [] and bus.times_finished(early) == [0.05]
    assert [(a.key, a.message) for a in bus.answers_to(one)] == [(KEYS.path_part(1), parts[1])]
    for query in (every, everything):
        answers = bus.answers_to(query)
        assert [a.key for a in answers] == [KEYS.path_part(k) for k in range(3)]
        assert [a.message for a in answers] == parts
    assert [(a.key, a.message) for a in bus.answers_to(whole)] == [(KEYS.path, loop.latest)]
    assert [len(bus.times_finished(q)) for q in (early, one, every, everything, whole)] == [1] * 5
    assert loop.rejects.total == 0


def test_a_malformed_message_is_rejected_and_counted_and_the_loop_goes_on(fig9a: WorldMessage) -> None:
    bus = MemoryBus(serving=b'{"v": 1, "name": "half a world"')
    bus.send(GoalIn(b"not json"), 0.1)
    bus.send(OdomIn(b'{"v": 1, "tick": 1}'), 0.1)
    no_world = bus.query(KEYS.plan_service, encode(PlanRequest((0.5, 0.5), (1.5, 2.5))), at=0.1)
    bus.at(0.5, lambda: setattr(bus, "serving", encode(fig9a)))  # a good world from then on
    bus.goal(1.5, 2.5, seq=42, at=1.5)
    plan = bus.query(KEYS.plan_service, encode(PlanRequest((0.5, 0.5), (1.5, 2.5))), at=1.6)
    garbled = bus.query(KEYS.plan_service, b"\xff", at=1.6)
    bad_plan = bus.query(KEYS.plan_service, b'{"v": 1, "start": [0.5, 0.5]}', at=1.6)
    loop, _ = run(bus, until=2.5)
    assert [a.error for a in bus.answers_to(no_world)] == ["no world yet"]  # the world was bad
    counters = bus.of("status")[-1].counters
    assert counters == {
        f"rejected:{KEYS.goal}:not_json": 1,
        f"rejected:{KEYS.odom}:missing_field": 1,
        f"rejected:{KEYS.sim_service('world')}:not_json": 1,
        f"rejected:{KEYS.plan_service}:missing_field": 1,
        f"rejected:{KEYS.plan_service}:not_json": 1,
    }
    for query in (bad_plan, garbled):
        [answer] = bus.answers_to(query)
        assert answer.error is not None and answer.error.startswith("rejected: "), answer
    # Still working: the world taken at the poll of 1.0, the goal planned, the request answered
    # after it (one worker), each query ended once.
    [path] = bus.paths()
    assert path.goal_seq == 42 and path.start == (0.5, 0.5)  # no rejected odometry taken as the pose
    [answer] = bus.answers_to(plan)
    assert answer.key == KEYS.plan_service and answer.at == pytest.approx(1.5 + 0.25 + 0.25)
    assert isinstance(answer.message, PathMessage) and answer.message.seq == 0
    assert answer.message.segments == path.segments
    for query in (bad_plan, no_world, plan, garbled):
        assert len(bus.times_finished(query)) == 1
    assert loop.world is not None and loop.world.name == "paper-fig9a"


def lanes(n: int = 4) -> WorldMessage:
    """A 4 x n m world split by walls into n lanes, robot ``rK`` starting at the left of lane K."""
    walls = tuple(
        PolygonMsg(((0.0, k - 0.05), (4.0, k - 0.05), (4.0, k + 0.05), (0.0, k + 0.05)), 0.5)
        for k in range(1, n)
    )
    robots = tuple(RobotStart(f"r{k + 1}", PoseMsg(0.5, k + 0.5, 0.0), (3.5, k + 0.5)) for k in range(n))
    first = robots[0]  # for the world's own start and goal fields; each loop reads its robot's entry
    return WorldMessage("lanes", (0.0, 0.0, 4.0, float(n)), walls, 0.2, first.start, first.goal, robots)


def test_each_robot_is_planned_from_its_own_start_then_its_own_odometry() -> None:
    world = lanes()
    for robot in world.robots:
        keys = KEYS.for_robot(robot.name)
        assert robot.goal is not None
        lane_y = robot.start.y
        bus = MemoryBus(serving=encode(world))
        bus.goal(*robot.goal, seq=1, at=0.1)
        bus.odom(1.0, lane_y + 0.1, at=1.0)
        bus.goal(3.0, lane_y, seq=2, at=1.1)
        run(bus, keys=keys, until=2.0)
        first, second = bus.paths()
        assert first.status == "ok" and first.start == (0.5, lane_y), robot.name
        assert first.segments[0].start == first.start and first.length == pytest.approx(3.0)
        assert second.start == (1.0, lane_y + 0.1) and second.goal_seq == 2, robot.name
        assert math.dist(second.start, second.goal) == pytest.approx(second.length, abs=1e-9)


def test_a_run_end_forgets_the_goal_the_path_the_pose_and_the_world(fig9a: WorldMessage) -> None:
    bus = MemoryBus(serving=encode(fig9a))
    bus.odom(1.0, 0.6, at=0.05)
    bus.goal(1.5, 2.5, seq=1, at=0.1)
    bus.run_end(at=1.5)
    after = bus.query(KEYS.path, at=1.6)
    bus.goal(1.5, 2.5, seq=1, at=2.2)  # the same goal, for the next run: planned again
    _, worker = run(bus, until=3.0)
    first, second = bus.paths()
    assert first.start == (1.0, 0.6) and second.start == (0.5, 0.5)  # the pose is forgotten
    assert second.seq == first.seq + 1
    assert bus.answers_to(after) == []  # no path after the run's end
    assert (2.0, "waiting_world", 1) in bus.statuses()  # the world forgotten until the next answer
    assert worker.loaded == ["paper-fig9a", "paper-fig9a"]  # the world taken again after the end


def test_two_runs_give_the_same_outputs_at_the_same_times(slalom3: WorldMessage) -> None:
    def once() -> list[tuple[float, str, bytes]]:
        bus = MemoryBus(serving=encode(slalom3), world_latency_s=0.01)
        bus.goal(2.3, 0.3, seq=1, at=0.1)
        bus.goal(2.3, 1.2, seq=2, at=0.2)
        bus.odom(0.5, 1.2, at=0.3)
        bus.goal(2.3, 0.3, seq=3, at=0.4)
        bus.query(KEYS.path_parts, at=1.0)
        run(bus, plan_s=lambda job: 0.05 * len(job.world.obstacles), until=2.0)
        return [(p.at, p.topic, encode(p.message)) for p in bus.published]

    first = once()
    assert first == once()
    paths = [decode(PathMessage, raw) for _, topic, raw in first if topic == "path"]
    assert [p.goal_seq for p in paths] == [3]  # 1 and 2 each overtaken while being planned


def test_a_service_backlog_beyond_the_limit_is_busy(fig9a: WorldMessage) -> None:
    bus = MemoryBus()
    request = encode(PlanRequest((0.5, 0.5), (1.5, 2.5)))
    queries = [bus.query(KEYS.plan_service, request, at=0.1) for _ in range(3)]
    worker = VirtualWorker(bus)
    loop = PlannerLoop(
        KEYS,
        bus,
        bus,
        worker,
        config=PlannerConfig(service_backlog=2),
        world=fig9a,
        stop=bus.stop,
        clock=bus.clock,
    )
    bus.horizon_s = 1.0
    loop.run()
    assert [[a.error for a in bus.answers_to(q)] for q in queries] == [[None], [None], ["busy"]]
    assert [a.at for q in queries[:2] for a in bus.answers_to(q)] == [pytest.approx(0.35), pytest.approx(0.6)]
    assert loop.status().counters == {f"rejected:{KEYS.plan_service}:busy": 1}


def test_a_late_world_answer_is_ignored(fig9a: WorldMessage) -> None:
    bus = MemoryBus()  # nobody answers: request 1 (the poll at 0) is given up at 0.5
    bus.send(WorldReply(1, encode(fig9a)), 0.7)
    loop, _ = run(bus, until=0.9)
    assert loop.world is None and bus.statuses()[-1][1] == "waiting_world"


def test_the_config_is_validated() -> None:
    with pytest.raises(ValueError, match=re.escape("poll_s must be > 0, got 0.0")):
        PlannerConfig(poll_s=0.0)
    with pytest.raises(ValueError, match=re.escape("service_backlog must be >= 1, got 0")):
        PlannerConfig(service_backlog=0)
