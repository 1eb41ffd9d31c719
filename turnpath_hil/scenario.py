"""Scenario files: the one YAML source every process reads, validated once, at the edge.

A file becomes a frozen :class:`Scenario` in SI units, or a :class:`~turnpath_hil.errors.ScenarioError`
whose message names the file, the field path and the bad value::

    fig9a.yaml: obstacles[2].polygon: needs at least 3 points, got 2

The format is documented in ``docs/scenarios.md``.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np
import numpy.typing as npt
import shapely
import yaml
from shapely.geometry import Polygon

from turnpath_hil.bundled import resolve_scenario
from turnpath_hil.disturbances import Disturbances, FloorPatch, Push
from turnpath_hil.errors import RobotModelError, ScenarioError
from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.limits import (
    CLEARANCE_TOL_M,
    MAX_ABS_COORDINATE_M,
    MAX_ABS_FLOAT,
    MAX_FILE_BYTES,
    MAX_NAME_CHARS,
    MAX_OBSTACLES,
    MAX_POLYGON_VERTICES,
    MAX_STR,
    MAX_VERTICES,
)
from turnpath_hil.robot_model import RobotModel, load_robot_model
from turnpath_hil.verdict import DEFAULT_GOAL_TOLERANCE_M, Expect
from turnpath_hil.world import (
    DEFAULT_OBSTACLE_HEIGHT_M,
    Bounds,
    CircleObstacle,
    Obstacle,
    PolygonObstacle,
    World,
)

__all__ = ["RobotSpec", "Scenario", "load_scenario", "parse_scenario", "world_clearance"]

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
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
    "disturbances",
    "coordination",
)
#: ``coordination:`` values: ``none`` (the default: each controller drives its own robot) or
#: ``priority`` (robots in file order; :mod:`turnpath_hil.control.priority`).
COORDINATION_MODES = ("none", "priority")
EXPECT_KEYS = (
    "outcome",
    "goal_tolerance",
    "max_time",
    "min_clearance",
    "max_cross_track",
    "path_g1",
    "max_path_curvature_per_m",
    "min_robot_separation_m",
)
OBSTACLE_KEYS = ("polygon", "circle", "height", "name")
ROBOT_KEYS = ("start", "urdf", "wheel_joints", "max_wheel_speed")
ROBOTS_KEYS = ("name", "start", "goal", "urdf", "wheel_joints", "max_wheel_speed")
DISTURBANCE_KEYS = (
    "command_delay_ticks",
    "command_delay_jitter_ticks",
    "command_loss",
    "odometry_loss",
    "encoder_noise_rad",
    "wheel_slip",
    "lidar_noise_m",
    "pushes",
    "floor",
)
PUSH_KEYS = ("robot", "at_s", "force_n", "duration_s")
FLOOR_KEYS = ("polygon", "friction")
#: Upper bounds of the disturbance values (beyond them a run means nothing).
MAX_DELAY_TICKS = 1000
MAX_PUSH_FORCE_N = 1000.0
MAX_FRICTION = 10.0  # Bullet clamps a combined friction coefficient to 10
#: The namespace of the one robot of a ``robot:`` scenario (the bus's default robot namespace).
DEFAULT_ROBOT_NAME = "robot"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats such as ``1e9`` (PyYAML would keep them as strings)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)

#: A plain scalar that YAML (with the resolver above) and JSON read as the same int or float.
_NUMBER = re.compile(r"-?(?:0|[1-9][0-9]*)(\.[0-9]+)?([eE][-+]?[0-9]+)?")
#: Below this size a YAML syntax error is re-read by the pure-Python parser for its wording.
_CANONICAL_ERROR_BYTES = 1024 * 1024


class _NotPlain(Exception):
    """The document uses a YAML feature the event reader leaves to the full loader (tags, merges)."""


def _read_yaml(text: str) -> Any:
    """``yaml.load(text, Loader=_Loader)``, built from libyaml's events without the node tree.

    The full loader composes every scalar into a node before constructing it: a 5.6 MB file of
    60,000 obstacles took 8 s and 530 MB that way (libyaml's parser), 26 s and 750 MB in pure
    Python. Reading events keeps only the result (docs/benchmarks.md, "Loading scenarios"). The
    value is the full loader's: plain numbers in the form JSON shares with YAML are converted
    directly, every other scalar through the loader's own resolver and constructors, and a
    document with explicit tags or merge keys is handed to the full loader.
    """
    try:
        fast = _split_obstacles(text)
        if fast is not None:
            rest, obstacles = fast
            data = _read_events(rest)
            if isinstance(data, dict) and data.get("obstacles") == _SENTINEL:
                data["obstacles"] = obstacles
                return data
        return _read_events(text)
    except _NotPlain:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError:
        if len(text) <= _CANONICAL_ERROR_BYTES:
            return yaml.load(text, Loader=_Loader)  # raises, worded as the pure-Python parser words it
        raise


def _read_events(text: str) -> Any:
    from yaml._yaml import CParser  # libyaml, shipped with PyYAML's wheels

    parser = CParser(text)
    helper = _Loader("")
    constructors = helper.yaml_constructors
    number = _NUMBER.fullmatch
    anchors: dict[str, Any] = {}
    # Open collections: (container, pending key or _NO_KEY); a mapping alternates key, value.
    stack: list[list[Any]] = []
    root: Any = None
    documents = 0

    def add(value: Any) -> None:
        nonlocal root
        if not stack:
            root = value
            return
        top = stack[-1]
        container = top[0]
        if type(container) is list:
            container.append(value)
        elif top[1] is _NO_KEY:
            try:
                hash(value)
            except TypeError:
                raise _NotPlain from None  # the full loader words the error
            top[1] = value
        else:
            container[top[1]] = value
            top[1] = _NO_KEY

    while True:
        event: Any = parser.get_event()  # dispatched on its type below; never None before StreamEnd
        kind = type(event)
        if kind is yaml.ScalarEvent:
            value_text = event.value
            if event.tag is not None and event.tag != "!":
                raise _NotPlain
            match = number(value_text) if event.implicit[0] else None
            if match is not None:
                value: Any = float(value_text) if match[1] or match[2] else int(value_text)
            else:
                # ignore: types-PyYAML leaves BaseResolver.resolve unannotated (it returns the tag, a str)
                tag = helper.resolve(yaml.ScalarNode, value_text, event.implicit)  # type: ignore[no-untyped-call]
                construct = constructors.get(tag)
                if construct is None:
                    raise _NotPlain  # e.g. the merge key '<<'
                value = construct(helper, yaml.ScalarNode(tag, value_text, style=event.style))
            if event.anchor is not None:
                anchors[event.anchor] = value
            add(value)
        elif kind is yaml.SequenceStartEvent or kind is yaml.MappingStartEvent:
            if event.tag is not None and event.tag != "!":
                raise _NotPlain
            container: Any = [] if kind is yaml.SequenceStartEvent else {}
            if event.anchor is not None:
                anchors[event.anchor] = container
            add(container)
            stack.append([container, _NO_KEY])
        elif kind is yaml.SequenceEndEvent or kind is yaml.MappingEndEvent:
            stack.pop()
        elif kind is yaml.AliasEvent:
            if event.anchor not in anchors:
                raise _NotPlain
            add(anchors[event.anchor])
        elif kind is yaml.DocumentStartEvent:
            documents += 1
            if documents > 1:
                raise _NotPlain  # the full loader says "expected a single document"
        elif kind is yaml.StreamEndEvent:
            return root


_NO_KEY = object()

# The obstacles block of a big world, one obstacle per line in flow style, read line by line:
#   obstacles:
#     - polygon: [[1.0, 2.0], [1.5, 2.0], [1.5, 2.5]]
#       height: 0.3
#     - circle: [3.0, 3.0, 0.2]
# Numbers in the form JSON shares with YAML, so json.loads reads each value as YAML does.
_SENTINEL = "__turnpath_hil_obstacles_block__"
_NUM = r"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?"
_PAIR = rf"\[ *{_NUM} *, *{_NUM} *\]"
_VALUE = rf"\[ *{_PAIR}(?: *, *{_PAIR})* *\]|\[ *{_NUM} *, *{_NUM} *, *{_NUM} *\]|{_NUM}"
_BLOCK_LINE = re.compile(rf"( *)(- )?(polygon|circle|height): +({_VALUE})(?: +#.*)? *")
_OBSTACLES_KEY = re.compile(r"^obstacles: *(?:#.*)?$", re.M)


def _split_obstacles(text: str) -> tuple[str, list[dict[str, Any]]] | None:
    """(the text with its obstacles block replaced by a placeholder, the block's items), or None
    when the file has no block in exactly the one-obstacle-per-line form above."""
    keys = list(_OBSTACLES_KEY.finditer(text))
    if len(keys) != 1 or _SENTINEL in text:
        return None
    head_end = keys[0].end()
    lines = text[head_end + 1 :].split("\n") if head_end < len(text) else []
    items: list[dict[str, Any]] = []
    slots: list[tuple[dict[str, Any], str]] = []
    values: list[str] = []
    indent = -1
    used = 0
    match = _BLOCK_LINE.fullmatch
    for line in lines:
        m = match(line)
        if m is None:
            stripped = line.strip()
            if not stripped or stripped.startswith("#"):
                used += 1
                continue
            if line[0] in " -\t":
                return None  # some other shape inside the block: leave it to the YAML reader
            break  # the next top-level key
        spaces, dash, key, value = m.groups()
        if dash:
            if indent < 0:
                indent = len(spaces)
            elif len(spaces) != indent:
                return None
            items.append({})
        elif not items or len(spaces) != indent + 2:
            return None
        slots.append((items[-1], key))
        values.append(value)
        used += 1
    if not items:
        return None
    for (item, key), value in zip(slots, json.loads("[" + ",".join(values) + "]"), strict=True):
        item[key] = value  # in file order: a repeated key keeps its last value, as in YAML
    rest = lines[used:]
    return text[: keys[0].start()] + f"obstacles: {_SENTINEL}\n" + "\n".join(rest), items


@dataclass(frozen=True)
class RobotSpec:
    """One robot of a scenario: its bus namespace, start pose, goal and description."""

    name: str
    start: PlanarPose
    goal: tuple[float, float] | None  # [m]
    urdf: Path
    wheel_joints: tuple[str, str] | None = None  # (left, right) joint names; None: found in the URDF
    max_wheel_speed_rad_s: float | None = None  # replaces the URDF's wheel speed limit [rad/s]

    @property
    def model(self) -> RobotModel:
        return load_robot_model(
            self.urdf, wheel_joints=self.wheel_joints, max_wheel_speed_rad_s=self.max_wheel_speed_rad_s
        )


@dataclass(frozen=True)
class Scenario:
    """A validated scenario in SI units (m, rad).

    ``robots`` is the one source of every robot's name, start, goal and description: a ``robot:``
    file gives one, named :data:`DEFAULT_ROBOT_NAME`; a ``robots:`` file gives its list in file
    order. It is never empty.
    """

    name: str
    world: World
    safety_radius: float  # R of the danger circles [m]
    robots: tuple[RobotSpec, ...]  # every robot, in file order; at least one
    source: Path | None = None  # the file it came from
    description: str = ""
    expect: Expect = dataclasses.field(default_factory=Expect)  # what a run must show (``expect:``)
    disturbances: Disturbances = dataclasses.field(default_factory=Disturbances)  # ``disturbances:``
    coordination: Literal["none", "priority"] = "none"  # ``coordination:``, one of COORDINATION_MODES

    def __post_init__(self) -> None:
        if not self.robots:
            raise ScenarioError(f"{self.name}: robots: a scenario needs at least one robot")

    def one_robot(self, name: str | None = None) -> RobotSpec:
        """The robot called ``name``; with ``None``, the scenario's only robot. For the one-robot
        helpers (:func:`turnpath_hil.plan`, ``turnpath-hil plan``): a :class:`ScenarioError`
        listing the robots when ``name`` is none of them, or is ``None`` and there are several."""
        names = ", ".join(spec.name for spec in self.robots)
        if name is None:
            if len(self.robots) == 1:
                return self.robots[0]
            raise ScenarioError(f"{self.label}: robots: {len(self.robots)} robots ({names}); name one")
        for spec in self.robots:
            if spec.name == name:
                return spec
        raise ScenarioError(f"{self.label}: robots: no robot named {name!r} (robots: {names})")

    @property
    def label(self) -> str:
        """The file name for messages (the scenario's name when it came from no file)."""
        return self.source.name if self.source is not None else self.name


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
        try:
            number = float(value)
        except OverflowError:  # an integer literal beyond the float range
            number = math.inf
        if not math.isfinite(number):
            raise self.fail(path, f"must be finite, got {_show(value)}")
        if length:
            number *= self.scale
            if abs(number) > MAX_ABS_COORDINATE_M:
                raise self.fail(path, f"is beyond ±{MAX_ABS_COORDINATE_M:g} m, got {_show(value)}")
        elif abs(number) > MAX_ABS_FLOAT:
            raise self.fail(path, f"is beyond ±{MAX_ABS_FLOAT:g}, got {_show(value)}")
        return number

    def string(self, value: Any, path: str, *, name: bool = False) -> str:
        """A str of at most MAX_STR characters; a ``name`` also printable on one line."""
        if not isinstance(value, str) or (name and not value):
            raise self.fail(path, f"must be a {'non-empty ' if name else ''}string, got {_show(value)}")
        if len(value) > MAX_STR:
            raise self.fail(path, f"is longer than {MAX_STR} characters, got {len(value)}")
        if name and not value.isprintable():
            raise self.fail(path, f"must not hold control characters or lone surrogates, got {_show(value)}")
        if not name and any("\ud800" <= ch <= "\udfff" for ch in value):
            raise self.fail(path, f"must not hold lone surrogates, got {_show(value)}")
        return value

    @overload
    def numbers(
        self, value: Any, path: str, n: Literal[2], what: str, *, lengths: int | None = None
    ) -> tuple[float, float]: ...
    @overload
    def numbers(
        self, value: Any, path: str, n: Literal[3], what: str, *, lengths: int | None = None
    ) -> tuple[float, float, float]: ...
    @overload
    def numbers(
        self, value: Any, path: str, n: Literal[4], what: str, *, lengths: int | None = None
    ) -> tuple[float, float, float, float]: ...
    def numbers(
        self, value: Any, path: str, n: int, what: str, *, lengths: int | None = None
    ) -> tuple[float, ...]:
        if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) != n:
            raise self.fail(path, f"must be a list of {n} numbers [{what}], got {_show(value)}")
        upto = n if lengths is None else lengths
        return tuple(self.number(v, f"{path}[{i}]", length=i < upto) for i, v in enumerate(value))


def _show(value: Any) -> str:
    text = repr(value)  # repr escapes control characters and surrogates: the message stays printable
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

    name = r.string(top.get("name", Path(label).stem), "name", name=True)
    description = r.string(top.get("description", ""), "description")

    xmin, ymin, xmax, ymax = r.numbers(top["bounds"], "bounds", 4, "xmin, ymin, xmax, ymax", lengths=4)
    if not (xmin < xmax and ymin < ymax):
        raise r.fail("bounds", f"needs xmin < xmax and ymin < ymax, got {_show(top['bounds'])}")
    bounds = Bounds(xmin, ymin, xmax, ymax)

    raw_obstacles = top.get("obstacles", [])
    if raw_obstacles is None:
        raw_obstacles = []
    if not isinstance(raw_obstacles, list):
        raise r.fail("obstacles", f"must be a list, got {_show(raw_obstacles)}")
    obstacles, polygons = _obstacles(r, raw_obstacles, bounds)

    safety_radius = r.number(top["safety_radius"], "safety_radius", length=True)
    if safety_radius <= 0:
        raise r.fail("safety_radius", f"must be positive, got {_show(top['safety_radius'])}")

    world = World(bounds=bounds, obstacles=obstacles)
    clearance = _Clearance(world, polygons)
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
                clearance,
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
                clearance,
                safety_radius,
                base_dir,
                top.get("goal"),
                named=False,
                raw_radius=top["safety_radius"],
            ),
        )

    expect = _expect(r, top.get("expect", {}))
    disturbances = _disturbances(r, top.get("disturbances"), [rb.name for rb in robots], bounds)
    coordination = top.get("coordination", "none")
    if coordination not in COORDINATION_MODES:
        raise r.fail("coordination", f"must be none or priority, got {_show(coordination)}")
    return Scenario(
        name=name,
        world=world,
        safety_radius=safety_radius,
        robots=robots,
        source=None,
        description=description,
        expect=expect,
        disturbances=disturbances,
        coordination=coordination,
    )


def _disturbances(r: _Reader, raw: Any, names: list[str], bounds: Bounds) -> Disturbances:
    """The ``disturbances:`` block: polygons in the file's units; every other value in the unit its
    key names (ticks, seconds, newtons, radians, metres) or a plain fraction."""
    if raw is None:
        return Disturbances()
    block = r.mapping(raw, "disturbances", DISTURBANCE_KEYS)

    def ticks(key: str) -> int:
        if key not in block:
            return 0
        value = block[key]
        where = f"disturbances.{key}"
        if isinstance(value, bool) or not isinstance(value, int):
            raise r.fail(where, f"must be a whole number of ticks, got {_show(value)}")
        if not 0 <= value <= MAX_DELAY_TICKS:
            raise r.fail(where, f"must be within 0..{MAX_DELAY_TICKS} ticks, got {_show(value)}")
        return int(value)

    def within(key: str, hi: float | None) -> float:
        if key not in block:
            return 0.0
        where = f"disturbances.{key}"
        value = r.number(block[key], where)
        if value < 0 or (hi is not None and value > hi):
            span = f"within 0..{hi:g}" if hi is not None else "non-negative"
            raise r.fail(where, f"must be {span}, got {_show(block[key])}")
        return value

    pushes_raw = block.get("pushes", [])
    if not isinstance(pushes_raw, list):
        raise r.fail("disturbances.pushes", f"must be a list of pushes, got {_show(pushes_raw)}")
    pushes = tuple(_push(r, item, f"disturbances.pushes[{i}]", names) for i, item in enumerate(pushes_raw))
    floor_raw = block.get("floor", [])
    if not isinstance(floor_raw, list):
        raise r.fail("disturbances.floor", f"must be a list of floor patches, got {_show(floor_raw)}")
    floor = tuple(_floor_patch(r, item, f"disturbances.floor[{i}]") for i, item in enumerate(floor_raw))
    return Disturbances(
        command_delay_ticks=ticks("command_delay_ticks"),
        command_delay_jitter_ticks=ticks("command_delay_jitter_ticks"),
        command_loss=within("command_loss", 1.0),
        odometry_loss=within("odometry_loss", 1.0),
        encoder_noise_rad=within("encoder_noise_rad", 1.0),
        wheel_slip=within("wheel_slip", 1.0),
        lidar_noise_m=within("lidar_noise_m", 10.0),
        pushes=pushes,
        floor=floor,
    )


def _push(r: _Reader, raw: Any, path: str, names: list[str]) -> Push:
    item = r.mapping(raw, path, PUSH_KEYS)
    for key in ("at_s", "force_n", "duration_s"):
        if key not in item:
            raise r.fail(f"{path}.{key}", "is required")
    if "robot" in item:
        robot = item["robot"]
        if robot not in names:
            hint = difflib.get_close_matches(str(robot), names, n=1)
            more = f", did you mean {hint[0]!r}?" if hint else f" (robots: {', '.join(names)})"
            raise r.fail(f"{path}.robot", f"names no robot of the scenario, got {_show(robot)}{more}")
        index = names.index(robot)
    elif len(names) == 1:
        index = 0
    else:
        raise r.fail(f"{path}.robot", f"is required with several robots ({', '.join(names)})")
    at_s = r.number(item["at_s"], f"{path}.at_s")
    if not 0 <= at_s <= 1.0e7:
        raise r.fail(f"{path}.at_s", f"must be within 0..1e7 s, got {_show(item['at_s'])}")
    fx, fy = r.numbers(item["force_n"], f"{path}.force_n", 2, "fx, fy in N, world frame", lengths=0)
    if math.hypot(fx, fy) > MAX_PUSH_FORCE_N:
        limit = f"must be at most {MAX_PUSH_FORCE_N:g} N"
        raise r.fail(f"{path}.force_n", f"{limit}, got {_show(item['force_n'])}")
    duration_s = r.number(item["duration_s"], f"{path}.duration_s")
    if not 0 < duration_s <= 1.0e7:
        raise r.fail(f"{path}.duration_s", f"must be within (0, 1e7] s, got {_show(item['duration_s'])}")
    return Push(robot=index, at_s=at_s, force_n=(fx, fy), duration_s=duration_s)


def _floor_patch(r: _Reader, raw: Any, path: str) -> FloorPatch:
    item = r.mapping(raw, path, FLOOR_KEYS)
    for key in FLOOR_KEYS:
        if key not in item:
            raise r.fail(f"{path}.{key}", "is required")
    polygon = _ring(r, item["polygon"], f"{path}.polygon")
    friction = r.number(item["friction"], f"{path}.friction")
    if not 0 < friction <= MAX_FRICTION:
        span = f"must be within (0, {MAX_FRICTION:g}]"
        raise r.fail(f"{path}.friction", f"{span}, got {_show(item['friction'])}")
    return FloorPatch(polygon=polygon, friction=friction)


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
    g1 = block.get("path_g1")
    if g1 is not None and not isinstance(g1, bool):
        raise r.fail("expect.path_g1", f"must be true or false, got {_show(g1)}")
    return Expect(
        outcome=outcome,
        goal_tolerance_m=DEFAULT_GOAL_TOLERANCE_M if tolerance is None else tolerance,
        max_time_s=max_time,
        min_clearance_m=positive("min_clearance", length=True),
        max_cross_track_m=positive("max_cross_track", length=True),
        path_g1=g1,
        max_path_curvature_per_m=positive("max_path_curvature_per_m", length=False),  # 1/m, any units
        min_robot_separation_m=positive("min_robot_separation_m", length=False),  # m, any units
    )


def _robot(
    r: _Reader,
    raw: Any,
    path: str,
    clearance: _Clearance,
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
        raw_name = robot.get("name")
        if not isinstance(raw_name, str) or not re.fullmatch(r"[A-Za-z0-9_\-]+", raw_name):
            raise r.fail(f"{path}.name", f"must be letters, digits, '_' or '-', got {_show(raw_name)}")
        if len(raw_name) > MAX_NAME_CHARS:
            raise r.fail(f"{path}.name", f"is longer than {MAX_NAME_CHARS} characters, got {len(raw_name)}")
        name = raw_name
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
    wheel_joints = None
    if "wheel_joints" in robot:
        raw_joints = robot["wheel_joints"]
        if (
            not isinstance(raw_joints, Sequence)
            or isinstance(raw_joints, (str, bytes))
            or len(raw_joints) != 2
            or not all(isinstance(j, str) and j for j in raw_joints)
            or raw_joints[0] == raw_joints[1]
        ):
            raise r.fail(
                f"{path}.wheel_joints",
                f"must be two different joint names [left, right], got {_show(raw_joints)}",
            )
        wheel_joints = (r.string(raw_joints[0], f"{path}.wheel_joints[0]", name=True),
                        r.string(raw_joints[1], f"{path}.wheel_joints[1]", name=True))  # fmt: skip
    max_wheel_speed = None
    if "max_wheel_speed" in robot:
        max_wheel_speed = r.number(robot["max_wheel_speed"], f"{path}.max_wheel_speed")
        if max_wheel_speed <= 0:
            raise r.fail(
                f"{path}.max_wheel_speed", f"must be > 0 rad/s, got {_show(robot['max_wheel_speed'])}"
            )
    try:
        model = load_robot_model(urdf, wheel_joints=wheel_joints, max_wheel_speed_rad_s=max_wheel_speed)
    except RobotModelError as exc:
        about_names = wheel_joints is not None and any(f"{n!r}" in str(exc) for n in wheel_joints)
        raise r.fail(f"{path}.wheel_joints" if about_names else f"{path}.urdf", str(exc)) from None
    if safety_radius <= model.footprint_radius_m:
        raise r.fail(
            "safety_radius",
            f"must exceed the robot's footprint radius {model.footprint_radius_m:g} m, "
            f"got {_show(raw_radius)} ({safety_radius:g} m)",
        )
    _check_clear(r, clearance, (sx, sy), safety_radius, f"{path}.start", robot["start"])
    goal_raw, goal_path = (robot.get("goal"), f"{path}.goal") if named else (top_goal, "goal")
    goal = None
    if goal_raw is not None:
        goal = r.numbers(goal_raw, goal_path, 2, "x, y", lengths=2)
        _check_clear(r, clearance, goal, safety_radius, goal_path, goal_raw)
    return RobotSpec(
        name=name,
        start=PlanarPose(sx, sy, syaw),
        goal=goal,
        urdf=urdf,
        wheel_joints=wheel_joints,
        max_wheel_speed_rad_s=max_wheel_speed,
    )


_NUMERIC = (int, float)
_POLYGON_ITEM_KEYS = frozenset({"polygon", "height", "name"})


def _obstacles(r: _Reader, items: list[Any], bounds: Bounds) -> tuple[tuple[Obstacle, ...], Any]:
    """Validate every obstacle; the same result and the same first error as :func:`_obstacle`
    applied to each in turn, in time linear in the points (a 50 MB file: docs/benchmarks.md).
    Also returns the shapely polygons of the polygon obstacles, in order, for the clearance checks.

    Plain polygon items (the bulk of a big world) are checked together: their points in one numpy
    array, their shapes in vectorised shapely calls. Anything else, and any item a bulk check
    flags, goes through :func:`_obstacle`, which words the error; bulk checks only decide *which*
    item fails first.
    """
    if len(items) > MAX_OBSTACLES:
        raise r.fail("obstacles", f"has more than {MAX_OBSTACLES} obstacles, got {len(items)}")
    out: list[Obstacle | None] = [None] * len(items)
    bulk: list[int] = []  # indices of plain polygons
    heights: list[float] = []
    counts: list[int] = []
    flat: list[Any] = []
    vertices = 0
    stop: tuple[int, ScenarioError] | None = None  # the first error outside the bulk checks
    for i, item in enumerate(items):
        raw: Any = item.get("polygon") if type(item) is dict else None
        if type(raw) is list:
            vertices += len(raw)
            if vertices > MAX_VERTICES:
                problem = f"brings the points of all polygons past {MAX_VERTICES}, got {vertices}"
                stop = (i, r.fail(f"obstacles[{i}].polygon", problem))
                break
        height = _plain_height(r, item, raw)
        if height is not None:
            for point in raw:
                if type(point) is not list or len(point) != 2:
                    height = None
                    break
                if type(point[0]) not in _NUMERIC or type(point[1]) not in _NUMERIC:
                    height = None
                    break
        if height is None:
            try:
                out[i] = _obstacle(r, item, f"obstacles[{i}]", bounds)
            except ScenarioError as exc:
                stop = (i, exc)
                break
            continue
        bulk.append(i)
        heights.append(height)
        counts.append(len(raw))
        for point in raw:
            flat += point
    limit = len(items) if stop is None else stop[0]
    bad, shapes = _bulk_polygons(r, flat, counts, heights, bulk, out)
    for k in bad:
        if bulk[k] < limit:
            _obstacle(r, items[bulk[k]], f"obstacles[{bulk[k]}]", bounds)  # raises with the exact wording
            raise AssertionError(f"obstacles[{bulk[k]}]: flagged by the bulk checks only")  # pragma: no cover
    if stop is not None:
        raise stop[1]
    geoms = np.empty(len(out), dtype=object)
    geoms[bulk] = shapes
    is_polygon = np.fromiter((isinstance(o, PolygonObstacle) for o in out), dtype=bool, count=len(out))
    others = [i for i in np.flatnonzero(is_polygon).tolist() if geoms[i] is None]
    if others:
        geoms[others] = list(_polygon_array([out[i].points for i in others]))
    # ignore: every out[i] is an Obstacle here (filled by the bulk or the single checks, or raised)
    return tuple(out), geoms[is_polygon]  # type: ignore[arg-type]


def _plain_height(r: _Reader, item: Any, raw: Any) -> float | None:
    """The height of a plain polygon item (a dict of polygon, height, name of the usual types), else None."""
    if type(raw) is not list or not 3 <= len(raw) <= MAX_POLYGON_VERTICES:
        return None
    if not item.keys() <= _POLYGON_ITEM_KEYS:
        return None
    name = item.get("name", "")
    if type(name) is not str or len(name) > MAX_STR or not name.isprintable():
        return None
    if "height" not in item:
        return DEFAULT_OBSTACLE_HEIGHT_M
    height = item["height"]
    if type(height) not in _NUMERIC:
        return None
    value = _float(height) * r.scale
    return value if math.isfinite(value) and 0 < value <= MAX_ABS_COORDINATE_M else None


def _float(value: float) -> float:
    """``float(value)``, or inf for an integer beyond the float range."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _bulk_polygons(
    r: _Reader, flat: list[Any], counts: list[int], heights: list[float], index: list[int], out: list[Any]
) -> tuple[list[int], npt.NDArray[np.object_]]:
    """Fill ``out[index[k]]`` for each plain polygon that passes; return the positions k that
    fail and the shapely polygons of all (None where one failed)."""
    shapes = np.full(len(counts), None, dtype=object)
    if not counts:
        return [], shapes
    n = np.asarray(counts, dtype=np.int64)
    try:
        xy = np.array(flat, dtype=float)
    except OverflowError:  # an integer beyond the float range somewhere: it becomes inf and fails
        xy = np.array([_float(v) for v in flat], dtype=float)
    xy = xy.reshape(-1, 2) * r.scale
    owner = np.repeat(np.arange(len(n)), n)
    bad = np.zeros(len(n), dtype=bool)
    with np.errstate(invalid="ignore"):
        out_of_range = ~(np.abs(xy) <= MAX_ABS_COORDINATE_M).all(axis=1)  # NaN and inf fail too
    bad[owner[out_of_range]] = True
    first = np.cumsum(n) - n
    last = first + n - 1
    closed = (xy[first] == xy[last]).all(axis=1)  # a closed ring written out in full: drop its last point
    keep = np.ones(len(xy), dtype=bool)
    keep[last[closed]] = False
    xy, owner = xy[keep], owner[keep]
    n = n - closed
    bad |= n < 3
    first = np.cumsum(n) - n
    nxt = np.arange(len(xy)) + 1
    nxt[first + n - 1] = first  # the point after a ring's last is its first
    repeated = (xy == xy[nxt]).all(axis=1)
    bad[owner[repeated]] = True
    good = np.flatnonzero(~bad)
    if len(good):
        take = np.repeat(~bad, n)
        polys = _polygons_of(xy[take], n[good])
        simple = shapely.is_simple(shapely.get_exterior_ring(polys))
        shape_bad = ~(shapely.is_valid(polys) & simple & (shapely.area(polys) > 0))
        bad[good[shape_bad]] = True
        shapes[good] = polys
        points = xy.tolist()
        for k in np.flatnonzero(~bad).tolist():
            s0 = int(first[k])
            out[index[k]] = PolygonObstacle(
                points=tuple(tuple(p) for p in points[s0 : s0 + int(n[k])]),
                height=heights[k],
            )
    return np.flatnonzero(bad).tolist(), shapes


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
    if "name" in obs:
        r.string(obs["name"], f"{path}.name")

    if kinds[0] == "circle":
        cx, cy, radius = r.numbers(obs["circle"], f"{path}.circle", 3, "cx, cy, radius", lengths=3)
        if radius <= 0:
            raise r.fail(f"{path}.circle[2]", f"radius must be positive, got {_show(obs['circle'][2])}")
        return CircleObstacle(center=(cx, cy), radius=radius, height=height)

    return PolygonObstacle(points=_ring(r, obs["polygon"], f"{path}.polygon"), height=height)


def _ring(r: _Reader, raw: Any, where: str) -> tuple[tuple[float, float], ...]:
    """A simple polygon of at least 3 points in the file's units, as an open ring in metres."""
    if not isinstance(raw, list):
        raise r.fail(where, f"must be a list of [x, y] points, got {_show(raw)}")
    points = [r.numbers(p, f"{where}[{i}]", 2, "x, y", lengths=2) for i, p in enumerate(raw)]
    if len(points) >= 2 and points[0] == points[-1]:
        points = points[:-1]  # a closed ring written out in full
    if len(points) < 3:
        raise r.fail(where, f"needs at least 3 points, got {len(points)}")
    if len(points) > MAX_POLYGON_VERTICES:
        raise r.fail(where, f"has more than {MAX_POLYGON_VERTICES} points, got {len(points)}")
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
    return tuple((float(x), float(y)) for x, y in points)


def world_clearance(world: World, x: float, y: float) -> float:
    """Distance from (x, y) to the nearest obstacle or wall [m]; negative outside the bounds.

    >>> w = World(Bounds(0, 0, 4, 4), (CircleObstacle((2.0, 2.0), 0.5),))
    >>> round(world_clearance(w, 1.0, 2.0), 3)
    0.5
    """
    return _Clearance(world).at(x, y)


class _Clearance:
    """Every obstacle of a world as arrays (one shapely polygon array, circle columns), so that a
    clearance query is a few vectorised calls instead of a Python loop over the obstacles."""

    def __init__(self, world: World, polygons: Any = None) -> None:
        """``polygons``: the shapely polygons of the world's polygon obstacles, if already built."""
        self.bounds = world.bounds
        if polygons is None:
            polygons = _polygon_array([o.points for o in world.obstacles if isinstance(o, PolygonObstacle)])
        circles = [o for o in world.obstacles if isinstance(o, CircleObstacle)]
        self.polygons = polygons
        columns = [(c.center[0], c.center[1], c.radius) for c in circles]
        self.circles = np.array(columns, dtype=float).reshape(-1, 3)

    def at(self, x: float, y: float) -> float:
        b = self.bounds
        best = min(x - b.xmin, b.xmax - x, y - b.ymin, b.ymax - y)
        if len(self.polygons):  # the distance to a polygon (its area) is 0 inside it
            best = min(best, float(shapely.distance(self.polygons, shapely.points(x, y)).min()))
        if len(self.circles):
            c = self.circles
            best = min(best, float((np.hypot(x - c[:, 0], y - c[:, 1]) - c[:, 2]).min()))
        return best


def _polygon_array(rings: Sequence[Sequence[tuple[float, float]]]) -> Any:
    """shapely polygons of ``rings`` (each open, at least 3 points), built in one call."""
    if not rings:
        return np.empty(0, dtype=object)
    counts = np.fromiter((len(ring) for ring in rings), dtype=np.int64, count=len(rings))
    coords = np.array([xy for ring in rings for xy in ring], dtype=float).reshape(-1, 2)
    return _polygons_of(coords, counts)


def _polygons_of(coords: Any, counts: Any) -> Any:
    """shapely polygons from stacked open rings: ``coords`` (sum(counts), 2), ``counts`` per ring."""
    first = np.cumsum(counts) - counts
    closed = np.insert(coords, np.cumsum(counts), coords[first], axis=0)  # repeat each first point
    closed_ring = np.repeat(np.arange(len(counts)), counts + 1)
    return shapely.polygons(shapely.linearrings(closed, indices=closed_ring))


def _check_clear(
    r: _Reader, clearance: _Clearance, xy: Sequence[float], radius: float, path: str, raw: Any
) -> None:
    x, y = xy[0], xy[1]
    if not clearance.bounds.contains(x, y):
        bounds = _show(_bounds_list(clearance.bounds))
        raise r.fail(path, f"lies outside the bounds {bounds}, got {_show(raw)}")
    distance = clearance.at(x, y)
    if distance < radius - CLEARANCE_TOL_M:  # the planner's tolerance: exactly R (up to rounding) is clear
        if distance <= 0:
            what = "lies inside an obstacle"
        else:
            what = f"is {distance:.4g} m from an obstacle or wall, closer than safety_radius {radius:g} m"
        raise r.fail(path, f"{what}, got {_show(raw)}")


def _bounds_list(b: Bounds) -> list[float]:
    return [b.xmin, b.ymin, b.xmax, b.ymax]


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario file; raise :class:`ScenarioError` naming file, field and value.

    ``path`` is a file, or the name of a bundled scenario (``"paper/fig9a"``; an existing file of
    that name wins; :func:`turnpath_hil.bundled.resolve_scenario`). A relative ``urdf:`` in the
    file is read relative to the file's folder.

    The result takes any world within the file limits of :mod:`turnpath_hil.limits`. Whether its
    world message also fits on the bus is the bus's question, asked by the processes that send it
    (:func:`turnpath_hil.bus.convert.check_world_message`: ``run``, ``sim``, ``simulate()``, the
    planner service); ``turnpath-hil plan`` plans on this host and does not ask it.
    """
    p = resolve_scenario(path)
    label = p.name
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)  # never more: a huge file or /dev/zero costs no more than this
    except FileNotFoundError:
        raise ScenarioError(f"{p}: no such file") from None
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"{label}: the file is larger than {MAX_FILE_BYTES} bytes (the limit)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    del raw
    try:
        data = _read_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(f"{label}: invalid YAML{where}: {problem}") from None
    del text
    scenario = parse_scenario(data, label=label, base_dir=p.resolve().parent)
    return dataclasses.replace(scenario, source=p.resolve())
