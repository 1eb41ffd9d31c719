"""The scenario loader: good files become SI objects, bad ones one exact message naming file, field, value."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from tests.conftest import FIXTURES
from turnpath_hil.errors import ScenarioError
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

BAD = sorted((FIXTURES / "bad_scenarios").glob("*.yaml"))


def expected_message(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name} must start with '# expect: <message>'"
    return first[len("# expect: ") :]


def test_there_are_at_least_twenty_bad_fixtures() -> None:
    assert len(BAD) >= 20


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_scenario_fails_with_its_exact_message(path: Path) -> None:
    with pytest.raises(ScenarioError, match=f"^{re.escape(expected_message(path))}$"):
        load_scenario(path)


def test_units_are_converted_to_si(tmp_path: Path) -> None:
    f = tmp_path / "cm.yaml"
    f.write_text(
        "name: cm\nunits: cm\nbounds: [0, 0, 500, 400]\n"
        "obstacles:\n  - polygon: [[110, 110], [190, 110], [190, 190], [110, 190]]\n    height: 30\n"
        "  - circle: [300, 300, 20]\n"
        "robot:\n  start: [50, 50, 1.5]\nsafety_radius: 22\ngoal: [150, 250]\n"
    )
    s = load_scenario(f)
    assert s.world.bounds.xmax == pytest.approx(5.0) and s.world.bounds.ymax == pytest.approx(4.0)
    poly, circle = s.world.obstacles
    assert isinstance(poly, PolygonObstacle) and poly.points[1] == pytest.approx((1.9, 1.1))
    assert poly.height == pytest.approx(0.3)
    assert isinstance(circle, CircleObstacle) and circle.radius == pytest.approx(0.2)
    assert s.safety_radius == pytest.approx(0.22)
    (robot,) = s.robots
    start = robot.start
    assert (start.x, start.y, start.yaw) == pytest.approx((0.5, 0.5, 1.5))  # yaw is never scaled
    assert robot.goal == pytest.approx((1.5, 2.5))
    assert s.source == f.resolve()


def test_closed_ring_and_missing_goal_are_accepted(tmp_path: Path) -> None:
    f = tmp_path / "ring.yaml"
    f.write_text(
        "bounds: [0, 0, 4, 4]\nobstacles:\n  - polygon: [[1, 1], [2, 1], [2, 2], [1, 1]]\n"
        "robot:\n  start: [0.5, 3.5, 0]\nsafety_radius: 0.2\n"
    )
    s = load_scenario(f)
    assert len(s.world.obstacles[0].points) == 3  # type: ignore[union-attr]
    assert s.robots[0].goal is None and s.name == "ring"


def test_yaml_1_2_exponent_floats_are_numbers(tmp_path: Path) -> None:
    f = tmp_path / "exp.yaml"
    f.write_text("bounds: [0, 0, 4e0, 4E0]\nrobot:\n  start: [5e-1, 0.5, 0]\nsafety_radius: 2.2e-1\n")
    s = load_scenario(f)
    assert s.world.bounds.xmax == 4.0 and math.isclose(s.safety_radius, 0.22)


def test_missing_file_names_it(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"nope\.yaml: no such file"):
        load_scenario(tmp_path / "nope.yaml")


TWO_ROBOTS = """
bounds: [0, 0, 4, 4]
robots:
  - name: r1
    start: [0.5, 0.5, 0]
    goal: [3.5, 0.5]
  - name: r2
    start: [0.5, 3.5, 0]
    goal: [3.5, 3.5]
safety_radius: 0.2
"""


def test_several_robots_each_with_a_namespace_and_goal(tmp_path: Path) -> None:
    f = tmp_path / "two.yaml"
    f.write_text(TWO_ROBOTS)
    s = load_scenario(f)
    assert [r.name for r in s.robots] == ["r1", "r2"]
    assert s.name == "two"  # the file's, not the last robot's
    assert s.robots[1].goal == (3.5, 3.5) and s.robots[1].start.y == 3.5
    for removed in ("start", "goal", "urdf", "robot"):  # robots is the one source: no first-robot twins
        assert not hasattr(s, removed), removed


def test_a_scenario_has_at_least_one_robot() -> None:
    with pytest.raises(ScenarioError, match=r"^empty: robots: a scenario needs at least one robot$"):
        Scenario(name="empty", world=World(Bounds(0, 0, 1, 1)), safety_radius=0.2, robots=())


def test_single_robot_is_named_robot(tmp_path: Path) -> None:
    f = tmp_path / "one.yaml"
    f.write_text("bounds: [0, 0, 4, 4]\nrobot:\n  start: [0.5, 0.5, 0]\nsafety_radius: 0.2\ngoal: [3, 3]\n")
    (robot,) = load_scenario(f).robots
    assert (robot.name, robot.goal) == ("robot", (3.0, 3.0))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("name: r2", "name: r1"), "two.yaml: robots[1].name: is used twice, got 'r1'"),
        (
            ("start: [0.5, 3.5, 0]", "start: [0.6, 0.6, 0]"),
            "two.yaml: robots[1].start: is closer than 2 R to robots[0].start, got [0.6, 0.6, 0]",
        ),
        (
            ("goal: [3.5, 3.5]", "goal: [5.5, 3.5]"),
            "two.yaml: robots[1].goal: lies outside the bounds [0.0, 0.0, 4.0, 4.0], got [5.5, 3.5]",
        ),
        (
            ("name: r2", "name: 'r 2'"),
            "two.yaml: robots[1].name: must be letters, digits, '_' or '-', got 'r 2'",
        ),
        (
            ("safety_radius: 0.2", "safety_radius: 0.2\ngoal: [1, 1]"),
            "two.yaml: goal: with 'robots', each robot names its own goal",
        ),
        (
            ("robots:", "robot: {start: [2, 2, 0]}\nrobots:"),
            "two.yaml: robot: give exactly one of 'robot' (with a top-level 'goal') or 'robots' (a list)",
        ),
    ],
    ids=["duplicate-name", "starts-too-close", "goal-outside", "bad-name", "top-level-goal", "both-forms"],
)
def test_bad_robot_lists(tmp_path: Path, edit: tuple[str, str], message: str) -> None:
    f = tmp_path / "two.yaml"
    f.write_text(TWO_ROBOTS.replace(*edit, 1))
    with pytest.raises(ScenarioError, match=f"^{re.escape(message)}$"):
        load_scenario(f)
