"""Scenario files: the one YAML source every process reads, validated once, at the edge.

A file becomes a frozen :class:`Scenario` in SI units, or a :class:`~turnpath_hil.errors.ScenarioError`
whose message names the file, the field path and the bad value::

    fig9a.yaml: obstacles[2].polygon: needs at least 3 points, got 2

The format is documented in ``docs/scenarios.md``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from shapely.geometry import Point, Polygon

from turnpath_hil.errors import RobotModelError, ScenarioError
from turnpath_hil.robot_model import RobotModel, load_robot_model
from turnpath_hil.verdict import DEFAULT_GOAL_TOLERANCE_M, Expect
from turnpath_hil.world import (
    DEFAULT_OBSTACLE_HEIGHT_M,
    Bounds,
    CircleObstacle,
    Obstacle,
    PolygonObstacle,
    Pose2D,
    World,
)

__all__ = ["RobotSpec", "Scenario", "load_scenario", "parse_scenario", "world_clearance"]

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Any coordinate beyond this (in metres) is taken for a typo: 100 km.
MAX_ABS_COORDINATE_M = 1.0e5
TOP_KEYS = (
    "name",
    "description",
    "units",
    "bounds",
    "obstacles",
    "robot",
    "robots",
    "safety_radius",
    "goal",
    "expect",
)
EXPECT_KEYS = ("outcome", "goal_tolerance", "max_time", "min_clearance", "max_cross_track")
OBSTACLE_KEYS = ("polygon", "circle", "height", "name")
ROBOT_KEYS = ("start", "urdf")
ROBOTS_KEYS = ("name", "start", "goal", "urdf")
#: The namespace of the one robot of a ``robot:`` scenario (the bus's default robot namespace).
DEFAULT_ROBOT_NAME = "robot"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats such as ``1e9`` (PyYAML would keep them as strings)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


@dataclass(frozen=True)
class RobotSpec:
    """One robot of a scenario: its bus namespace, start pose, goal and description."""

    name: str
    start: Pose2D
    goal: tuple[float, float] | None  # [m]
    urdf: Path

    @property
    def model(self) -> RobotModel:
        return load_robot_model(self.urdf)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario in SI units (m, rad)."""

    name: str
    world: World
    safety_radius: float  # R of the danger circles [m]
    start: Pose2D
    goal: tuple[float, float] | None  # [m]; None when the file names no goal
    source: Path | None  # the file it came from
    urdf: Path  # robot description used for the footprint check
    description: str = ""
    robots: tuple[RobotSpec, ...] = ()  # every robot; ``start``/``goal``/``urdf`` are the first one's
    expect: Expect = dataclasses.field(default_factory=Expect)  # what a run must show (``expect:``)

    @property
    def robot(self) -> RobotModel:
        return load_robot_model(self.urdf)


class _Reader:
    """Walks the parsed YAML, keeping the field path for error messages."""

    def __init__(self, label: str, scale: float = 1.0) -> None:
        self.label = label
        self.scale = scale

    def fail(self, path: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.label}: {path}: {message}" if path else f"{self.label}: {message}")

    def mapping(self, value: Any, path: str, allowed: Sequence[str]) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, f"must be a mapping, got {_show(value)}")
        for key in value:
            if not isinstance(key, str) or key not in allowed:
                hint = difflib.get_close_matches(str(key), allowed, n=1)
                more = f", did you mean {hint[0]!r}?" if hint else f" (allowed: {', '.join(allowed)})"
                where = f"{path}.{key}" if path else str(key)
                raise self.fail(where, f"unknown key{more}")
        return value

    def number(self, value: Any, path: str, *, length: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(path, f"must be a number, got {_show(value)}")
        number = float(value)
        if not math.isfinite(number):
            raise self.fail(path, f"must be finite, got {_show(value)}")
        if length:
            number *= self.scale
            if abs(number) > MAX_ABS_COORDINATE_M:
                raise self.fail(path, f"is beyond ±{MAX_ABS_COORDINATE_M:g} m, got {_show(value)}")
        return number

    def numbers(
        self, value: Any, path: str, n: int, what: str, *, lengths: int | None = None
    ) -> tuple[float, ...]:
        if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) != n:
            raise self.fail(path, f"must be a list of {n} numbers [{what}], got {_show(value)}")
        upto = n if lengths is None else lengths
        return tuple(self.number(v, f"{path}[{i}]", length=i < upto) for i, v in enumerate(value))


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def parse_scenario(data: Any, label: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    """Validate already-parsed YAML ``data``; ``label`` prefixes every error message."""
    r = _Reader(label)
    if data is None:
        raise r.fail("", "the file is empty")
    if not isinstance(data, Mapping):
        raise r.fail("", f"the top level must be a mapping of fields, got {_show(data)}")
    top = r.mapping(data, "", TOP_KEYS)
    for required in ("bounds", "safety_radius"):
        if required not in top:
            raise r.fail(required, "is required")

    units = top.get("units", "m")
    if units not in UNITS:
        raise r.fail("units", f"must be one of m, cm, mm, got {_show(units)}")
    r.scale = UNITS[units]

    name = top.get("name", Path(label).stem)
    if not isinstance(name, str) or not name:
        raise r.fail("name", f"must be a non-empty string, got {_show(name)}")
    description = top.get("description", "")
    if not isinstance(description, str):
        raise r.fail("description", f"must be a string, got {_show(description)}")

    xmin, ymin, xmax, ymax = r.numbers(top["bounds"], "bounds", 4, "xmin, ymin, xmax, ymax", lengths=4)
    if not (xmin < xmax and ymin < ymax):
        raise r.fail("bounds", f"needs xmin < xmax and ymin < ymax, got {_show(top['bounds'])}")
    bounds = Bounds(xmin, ymin, xmax, ymax)

    raw_obstacles = top.get("obstacles", [])
    if raw_obstacles is None:
        raw_obstacles = []
    if not isinstance(raw_obstacles, list):
        raise r.fail("obstacles", f"must be a list, got {_show(raw_obstacles)}")
    obstacles = tuple(_obstacle(r, item, f"obstacles[{i}]", bounds) for i, item in enumerate(raw_obstacles))

    safety_radius = r.number(top["safety_radius"], "safety_radius", length=True)
    if safety_radius <= 0:
        raise r.fail("safety_radius", f"must be positive, got {_show(top['safety_radius'])}")

    world = World(bounds=bounds, obstacles=obstacles)
    if ("robot" in top) == ("robots" in top):
        raise r.fail("robot", "give exactly one of 'robot' (with a top-level 'goal') or 'robots' (a list)")
    if "robots" in top:
        if "goal" in top:
            raise r.fail("goal", "with 'robots', each robot names its own goal")
        items = top["robots"]
        if not isinstance(items, list) or not items:
            raise r.fail("robots", f"must be a non-empty list of robots, got {_show(items)}")
        robots = tuple(
            _robot(
                r,
                item,
                f"robots[{i}]",
                world,
                safety_radius,
                base_dir,
                None,
                named=True,
                raw_radius=top["safety_radius"],
            )
            for i, item in enumerate(items)
        )
        names = [rb.name for rb in robots]
        for i, robot_name in enumerate(names):
            if robot_name in names[:i]:
                raise r.fail(f"robots[{i}].name", f"is used twice, got {robot_name!r}")
        for i, a in enumerate(robots):
            for j in range(i):
                b = robots[j]
                if math.hypot(a.start.x - b.start.x, a.start.y - b.start.y) < 2 * safety_radius:
                    raise r.fail(
                        f"robots[{i}].start",
                        f"is closer than 2 R to robots[{j}].start, got {_show(items[i]['start'])}",
                    )
    else:
        robots = (
            _robot(
                r,
                top["robot"],
                "robot",
                world,
                safety_radius,
                base_dir,
                top.get("goal"),
                named=False,
                raw_radius=top["safety_radius"],
            ),
        )

    expect = _expect(r, top.get("expect", {}))
    first = robots[0]
    return Scenario(
        name=name,
        world=world,
        safety_radius=safety_radius,
        start=first.start,
        goal=first.goal,
        source=None,
        urdf=first.urdf,
        description=description,
        robots=robots,
        expect=expect,
    )


def _expect(r: _Reader, raw: Any) -> Expect:
    """The ``expect:`` block: lengths in the file's units, times in seconds of sim time."""
    block = r.mapping({} if raw is None else raw, "expect", EXPECT_KEYS)
    outcome = block.get("outcome", "reached")
    if outcome not in ("reached", "no_path"):
        raise r.fail("expect.outcome", f"must be reached or no_path, got {_show(outcome)}")

    def positive(key: str, *, length: bool) -> float | None:
        if key not in block:
            return None
        value = r.number(block[key], f"expect.{key}", length=length)
        if value <= 0:
            raise r.fail(f"expect.{key}", f"must be positive, got {_show(block[key])}")
        return value

    tolerance = positive("goal_tolerance", length=True)
    max_time = positive("max_time", length=False)
    if max_time is not None and max_time > 1.0e7:
        raise r.fail("expect.max_time", f"must be at most 1e7 s, got {_show(block['max_time'])}")
    return Expect(
        outcome=outcome,
        goal_tolerance_m=DEFAULT_GOAL_TOLERANCE_M if tolerance is None else tolerance,
        max_time_s=max_time,
        min_clearance_m=positive("min_clearance", length=True),
        max_cross_track_m=positive("max_cross_track", length=True),
    )


def _robot(
    r: _Reader,
    raw: Any,
    path: str,
    world: World,
    safety_radius: float,
    base_dir: Path | None,
    top_goal: Any,
    *,
    named: bool,
    raw_radius: Any,
) -> RobotSpec:
    robot = r.mapping(raw, path, ROBOTS_KEYS if named else ROBOT_KEYS)
    name = DEFAULT_ROBOT_NAME
    if named:
        name = robot.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_\-]+", name):
            raise r.fail(f"{path}.name", f"must be letters, digits, '_' or '-', got {_show(name)}")
    if "start" not in robot:
        raise r.fail(f"{path}.start", "is required")
    sx, sy, syaw = r.numbers(robot["start"], f"{path}.start", 3, "x, y, yaw_rad", lengths=2)
    urdf_value = robot.get("urdf")
    if urdf_value is None:
        urdf = Path(os.environ.get("TURNPATH_HIL_URDF") or load_robot_model().urdf_path)
    elif isinstance(urdf_value, str):
        urdf = Path(urdf_value) if Path(urdf_value).is_absolute() else (base_dir or Path.cwd()) / urdf_value
    else:
        raise r.fail(f"{path}.urdf", f"must be a path string, got {_show(urdf_value)}")
    try:
        model = load_robot_model(urdf)
    except RobotModelError as exc:
        raise r.fail(f"{path}.urdf", str(exc)) from None
    if safety_radius <= model.footprint_radius_m:
        raise r.fail(
            "safety_radius",
            f"must exceed the robot's footprint radius {model.footprint_radius_m:g} m, "
            f"got {_show(raw_radius)} ({safety_radius:g} m)",
        )
    _check_clear(r, world, (sx, sy), safety_radius, f"{path}.start", robot["start"])
    goal_raw, goal_path = (robot.get("goal"), f"{path}.goal") if named else (top_goal, "goal")
    goal = None
    if goal_raw is not None:
        goal = r.numbers(goal_raw, goal_path, 2, "x, y", lengths=2)
        _check_clear(r, world, goal, safety_radius, goal_path, goal_raw)
    return RobotSpec(name=name, start=Pose2D(sx, sy, syaw), goal=goal, urdf=urdf)  # type: ignore[arg-type]


def _obstacle(r: _Reader, item: Any, path: str, bounds: Bounds) -> Obstacle:
    obs = r.mapping(item, path, OBSTACLE_KEYS)
    kinds = [k for k in ("polygon", "circle") if k in obs]
    if len(kinds) != 1:
        raise r.fail(path, f"needs exactly one of 'polygon' or 'circle', got {_show(sorted(obs))}")
    height = DEFAULT_OBSTACLE_HEIGHT_M
    if "height" in obs:
        height = r.number(obs["height"], f"{path}.height", length=True)
        if height <= 0:
            raise r.fail(f"{path}.height", f"must be positive, got {_show(obs['height'])}")
    if "name" in obs and not isinstance(obs["name"], str):
        raise r.fail(f"{path}.name", f"must be a string, got {_show(obs['name'])}")

    if kinds[0] == "circle":
        cx, cy, radius = r.numbers(obs["circle"], f"{path}.circle", 3, "cx, cy, radius", lengths=3)
        if radius <= 0:
            raise r.fail(f"{path}.circle[2]", f"radius must be positive, got {_show(obs['circle'][2])}")
        return CircleObstacle(center=(cx, cy), radius=radius, height=height)

    raw = obs["polygon"]
    where = f"{path}.polygon"
    if not isinstance(raw, list):
        raise r.fail(where, f"must be a list of [x, y] points, got {_show(raw)}")
    points = [r.numbers(p, f"{where}[{i}]", 2, "x, y", lengths=2) for i, p in enumerate(raw)]
    if len(points) >= 2 and points[0] == points[-1]:
        points = points[:-1]  # a closed ring written out in full
    if len(points) < 3:
        raise r.fail(where, f"needs at least 3 points, got {len(points)}")
    for i in range(len(points)):
        if points[i] == points[(i + 1) % len(points)]:
            raise r.fail(
                f"{where}[{(i + 1) % len(points)}]",
                f"repeats the previous point, got {_show(list(points[i]))}",
            )
    poly = Polygon(points)
    if not poly.is_valid or not poly.exterior.is_simple:
        raise r.fail(where, "is self-intersecting (edges must not cross)")
    if poly.area <= 0:
        raise r.fail(where, "has zero area")
    return PolygonObstacle(points=tuple((float(x), float(y)) for x, y in points), height=height)


def world_clearance(world: World, x: float, y: float) -> float:
    """Distance from (x, y) to the nearest obstacle or wall [m]; negative outside the bounds.

    >>> w = World(Bounds(0, 0, 4, 4), (CircleObstacle((2.0, 2.0), 0.5),))
    >>> round(world_clearance(w, 1.0, 2.0), 3)
    0.5
    """
    b = world.bounds
    wall = min(x - b.xmin, b.xmax - x, y - b.ymin, b.ymax - y)
    p = Point(x, y)
    best = wall
    for obs in world.obstacles:
        if isinstance(obs, CircleObstacle):
            d = math.hypot(x - obs.center[0], y - obs.center[1]) - obs.radius
        else:
            poly = Polygon(obs.points)
            d = 0.0 if poly.covers(p) else poly.exterior.distance(p)
        best = min(best, d)
    return best


def _check_clear(r: _Reader, world: World, xy: Sequence[float], radius: float, path: str, raw: Any) -> None:
    x, y = xy[0], xy[1]
    if not world.bounds.contains(x, y):
        raise r.fail(path, f"lies outside the bounds {_show(_bounds_list(world.bounds))}, got {_show(raw)}")
    clearance = world_clearance(world, x, y)
    if clearance < radius:
        if clearance <= 0:
            what = "lies inside an obstacle"
        else:
            what = f"is {clearance:.4g} m from an obstacle or wall, closer than safety_radius {radius:g} m"
        raise r.fail(path, f"{what}, got {_show(raw)}")


def _bounds_list(b: Bounds) -> list[float]:
    return [b.xmin, b.ymin, b.xmax, b.ymax]


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario file; raise :class:`ScenarioError` naming file, field and value."""
    p = Path(path)
    label = p.name
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(f"{label}: invalid YAML{where}: {problem}") from None
    scenario = parse_scenario(data, label=label, base_dir=p.resolve().parent)
    return dataclasses.replace(scenario, source=p.resolve())
