"""The planner service with a long plan in flight: real process, real Zenoh sessions on loopback.

The world (10,000 random obstacles from :mod:`turnpath_hil.scenegen`, served by the test on the
simulator's world service) makes a cold plan across it take a long time while a plan next to the
start is a straight line. What is checked is ordering, never a duration: while the long plan runs,
the service publishes ``planning`` and answers a path query with the *previous* path (so the loop
was not blocked by the plan); a newer goal supersedes it (its path is never published, a goal
queued behind a newer one is not even planned); the World is prepared once per world message.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh

from tests.bus.test_conformance import hub, query
from turnpath_hil.bus import decode, encode
from turnpath_hil.bus.messages import (
    CircleMsg,
    GoalRequest,
    PathMessage,
    PlannerStatus,
    PlanRequest,
    PolygonMsg,
    PoseMsg,
    WorldMessage,
)
from turnpath_hil.scenegen import random_world
from turnpath_hil.world import CircleObstacle

pytestmark = pytest.mark.slow

HANG_S = 180.0  # wall seconds: a hang guard for the long plan, not a timing claim
N_OBSTACLES = 10_000
DENSITY = 2.5  # obstacles per m² (1,000 in 20 x 20 m, bench/planner.py's family)


def big_world() -> tuple[WorldMessage, dict[str, tuple[float, float]]]:
    """A seeded world message and its named goals (all kept free of obstacles)."""
    side = math.sqrt(N_OBSTACLES / DENSITY)
    goals = {
        "start": (0.5, side / 2),
        "near": (1.5, side / 2),  # seen from the start: the straight line, at once
        "near_low": (1.5, side / 2 - 1.0),  # a short plan
        "far": (side - 0.5, side / 2),
        "far_low": (side - 0.5, side / 2 - 3.0),
        "far_high": (side - 0.5, side / 2 + 3.0),
    }
    world = random_world(
        np.random.default_rng(13),
        N_OBSTACLES,
        size_m=side,
        obstacle_radius_m=(0.05, 0.15),
        circle_fraction=0.1,
        keep_free=tuple(goals.values()),
        keep_free_radius_m=0.4,
    )
    obstacles = tuple(
        CircleMsg(o.center, o.radius, o.height)
        if isinstance(o, CircleObstacle)
        else PolygonMsg(o.points, o.height)
        for o in world.obstacles
    )
    b = world.bounds
    msg = WorldMessage(
        "big-10k", (b.xmin, b.ymin, b.xmax, b.ymax), obstacles, 0.2, PoseMsg(*goals["start"], 0.0), None
    )
    return msg, goals


def test_a_long_plan_leaves_the_service_responsive_and_a_newer_goal_supersedes_it(tmp_path: Path) -> None:
    world, at = big_world()
    served = encode(world)
    assert len(served) < WorldMessage.MAX_BYTES
    with hub(tmp_path) as h:
        k = h.keys
        asked = threading.Event()

        def on_world_query(q: zenoh.Query) -> None:
            q.reply(k.sim_service("world"), served)
            asked.set()

        queryable = h.session.declare_queryable(k.sim_service("world"), on_world_query)
        try:
            paths, statuses = h.inbox(k.path, PathMessage), h.inbox(k.planner_status, PlannerStatus)
            h.start("planner")
            h.wait_alive(k.alive_planner, "planner")
            assert asked.wait(HANG_S), "the planner never asked for the world"
            put_goal = h.publisher(k.goal)

            put_goal(encode(GoalRequest(*at["near"], seq=1)))
            first = paths.wait_for(lambda p: p.goal_seq == 1, HANG_S)
            assert first.status == "ok" and len(first.segments) == 1 and first.start == at["start"]

            # The long plan (far_low: about 3 s of CPU here, the longest only cold): while it runs
            # the loop says so and answers with the previous path.
            put_goal(encode(GoalRequest(*at["far_low"], seq=2)))
            busy = statuses.wait_for(lambda s: s.state == "planning" and s.plans >= 1, HANG_S)
            assert busy.world == "big-10k"
            kind, raw = query(h.session, k.path, timeout_s=HANG_S)
            assert kind == "ok", raw
            assert decode(PathMessage, raw) == first  # answered while goal 2 was in work
            assert not [p for p in paths.snapshot() if p.goal_seq == 2], "goal 2 finished too soon to test"

            # Newer goals: 3 waits behind 2 and is overtaken by 4 before it starts; 2's result is dropped.
            # 4 is a short plan: what is checked is that it is the one published, not how long it took.
            put_goal(encode(GoalRequest(*at["far"], seq=3)))
            put_goal(encode(GoalRequest(*at["near_low"], seq=4)))
            last = paths.wait_for(lambda p: p.goal_seq == 4, HANG_S)
            assert last.status == "ok" and last.goal == at["near_low"] and last.seq > first.seq
            # The plan service goes through the same worker, after goal 4: its answer comes after.
            kind, raw = query(
                h.session, k.plan_service, encode(PlanRequest(at["start"], at["near"])), timeout_s=HANG_S
            )
            assert kind == "ok", raw
            assert decode(PathMessage, raw).length == pytest.approx(1.0)
            assert [p.goal_seq for p in paths.snapshot()] == [1, 4]
            ready = statuses.wait_for(lambda s: s.state == "ready" and s.plans >= 4, HANG_S)
            # Planned: 1, 2 (dropped), 4 and the service request; 3 never ran.
            assert ready.plans == 4, ready

            # Back to the path key: the newest published path.
            kind, raw = query(h.session, k.path, timeout_s=HANG_S)
            assert kind == "ok" and decode(PathMessage, raw) == last
            h.assert_running("planner")
        finally:
            queryable.undeclare()
        # One World and one PreparedWorld for the one world message, however often it was polled.
        log = (tmp_path / "planner.log").read_text(errors="replace")
        assert log.count("prepared world 'big-10k'") == 1, log[-3000:]
