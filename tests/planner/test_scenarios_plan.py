"""Every shipped scenario loads and plans with its expected outcome; small ones match the reference."""

from __future__ import annotations

import pytest

from tests.conftest import SCENARIOS
from tests.planner._check import g1_defect, sampled_clearance
from turnpath_hil.bus import decode, encode
from turnpath_hil.bus.convert import path_message, segments_of
from turnpath_hil.bus.messages import PathMessage
from turnpath_hil.path_check import path_facts
from turnpath_hil.planner import NoPath, PlannedPath, plan_path, plan_reference
from turnpath_hil.scenario import load_scenario
from turnpath_hil.verdict import Expect, path_checks

#: Expected outcome per file: "ok" or the no-path reason.
EXPECTED = {
    **{f"paper/fig{f}.yaml": "ok" for f in ("9a", "9b", "9c", "10a", "10b", "10c", "11a", "11b", "11c")},
    **{f"paper/fig12{c}.yaml": "ok" for c in "abc"},
    "families/cup.yaml": "ok",
    "families/c_shape.yaml": "ok",
    "families/trap.yaml": "ok",
    "families/touching.yaml": "ok",
    "families/overlapping.yaml": "ok",
    "families/gap_narrow.yaml": "gap_too_narrow",
    "families/gap_narrow_around.yaml": "ok",
    "families/gap_wide.yaml": "ok",
    "families/enclosed_goal.yaml": "goal_enclosed",
    "families/enclosed_by_gaps.yaml": "gap_too_narrow",
    "families/maze.yaml": "ok",
    "families/random_10.yaml": "ok",
    "families/random_50.yaml": "ok",
    "families/random_200.yaml": "ok",
    "families/two_robots.yaml": "ok",  # the first robot; tests/nodes/test_multi_robot.py drives both
    "disturbed/fig9a_moderate.yaml": "ok",
    "disturbed/fig9a_shove_wet_floor.yaml": "ok",
    # the first robot; tests/nodes/test_fleet.py drives every robot of these
    **{f"fleet/{name}.yaml": "ok" for name in ("four_lanes", "fleet_8", "fleet_16", "crossing")},
}
#: Scenes small enough for the (slow) reference in CI.
REFERENCE_MAX_OBSTACLES = 12


def test_every_shipped_scenario_has_an_expectation():
    shipped = {p.relative_to(SCENARIOS).as_posix() for p in SCENARIOS.rglob("*.yaml")}
    assert shipped == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED), ids=lambda n: n.removesuffix(".yaml"))
def test_scenario_plans_as_expected(name):
    sc = load_scenario(SCENARIOS / name)
    for robot in sc.robots:  # each robot from its own start to its own goal
        assert robot.goal is not None
        start = (robot.start.x, robot.start.y)
        res = plan_path(sc.world, start, robot.goal, sc.safety_radius)
        if EXPECTED[name] != "ok":
            assert isinstance(res, NoPath) and res.reason == EXPECTED[name]
        else:
            assert isinstance(res, PlannedPath), res
            assert sampled_clearance(sc.world, res) >= sc.safety_radius - 1e-6
            assert max(g1_defect(res)) < 1e-6
            # What run checks of a path under test, on the path as it crosses the wire: every check
            # holds, and the curvature and G1 that a scenario may demand hold too.
            wire = path_message(
                res, seq=1, goal_seq=1, start=start, goal=robot.goal, safety_radius=sc.safety_radius
            )
            facts = path_facts(sc.world, segments_of(decode(PathMessage, encode(wire))), start, robot.goal)
            strict = Expect(path_g1=True, max_path_curvature_per_m=1 / sc.safety_radius + 1e-9)
            failed = [c for c in path_checks(strict, robot.name, [facts], sc.safety_radius) if not c.passed]
            assert failed == [], failed
            # The closed loop drives at 0.25 m/s and must finish within 60 s of sim time.
            assert res.length < 0.25 * 60
        if len(sc.world.obstacles) <= REFERENCE_MAX_OBSTACLES:
            ref = plan_reference(sc.world, start, robot.goal, sc.safety_radius)
            assert isinstance(ref, NoPath) == isinstance(res, NoPath)
            if isinstance(res, PlannedPath):
                assert res.length == pytest.approx(ref.length, rel=1e-9)


def test_gap_families_behave_as_their_names_say():
    wide = load_scenario(SCENARIOS / "families" / "gap_wide.yaml")
    (robot,) = wide.robots
    p = plan_path(wide.world, (robot.start.x, robot.start.y), robot.goal, wide.safety_radius)
    assert isinstance(p, PlannedPath) and p.turning_points == ()  # straight through the opening
    around = load_scenario(SCENARIOS / "families" / "gap_narrow_around.yaml")
    (robot,) = around.robots
    q = plan_path(around.world, (robot.start.x, robot.start.y), robot.goal, around.safety_radius)
    assert isinstance(q, PlannedPath) and q.length > 1.5 * 2.4  # forced round the barrier's end


def test_paper_fig12_starts_in_a_local_minimum():
    """Fig. 12: the straight line to the target is blocked by the cup the robot starts in."""
    for c in "abc":
        sc = load_scenario(SCENARIOS / "paper" / f"fig12{c}.yaml")
        (robot,) = sc.robots
        p = plan_path(sc.world, (robot.start.x, robot.start.y), robot.goal, sc.safety_radius)
        assert isinstance(p, PlannedPath)
        # Leaves the cup downwards first (away from the target).
        assert p.turning_points[0][1] < robot.start.y
