"""One set of limits: loader and bus senders refuse exactly what the bus would refuse, docs agree.

Each limit gets a scenario at it (it loads, and its world message decodes on the bus) and one just
past it (the exact one-line error). Limits too large to build in a unit test (a million obstacles)
are lowered with monkeypatch: the logic is the one the real value runs through.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.conftest import REPO
from turnpath_hil import limits
from turnpath_hil import scenario as scenario_module
from turnpath_hil.bus import codec
from turnpath_hil.bus.convert import check_world_message, world_message, world_payload
from turnpath_hil.bus.messages import LaserScan, PathMessage, WorldMessage
from turnpath_hil.errors import MessageError, ScenarioError
from turnpath_hil.planner import NoPath, plan_path
from turnpath_hil.scenario import load_scenario

BASE: dict[str, Any] = {
    "bounds": [0, 0, 4, 4],
    "safety_radius": 0.2,
    "robot": {"start": [0.5, 0.5, 0.0]},
    "goal": [3.5, 3.5],
}


def write(tmp_path: Path, data: dict[str, Any], name: str = "lim.yaml") -> Path:
    f = tmp_path / name
    f.write_text(yaml.safe_dump(data, allow_unicode=False))
    return f


def square(x: float, y: float, s: float = 0.05) -> list[list[float]]:
    return [[x, y], [x + s, y], [x + s, y + s], [x, y + s]]


def refused(f: Path, message: str, **kw: Any) -> None:
    with pytest.raises(ScenarioError, match=f"^{re.escape(message)}$"):
        load_scenario(f, **kw)


def refused_on_the_bus(f: Path, message: str) -> None:
    """The scenario loads (any world within the file limits), and the processes that send its
    world on the bus refuse it, in one line."""
    sc = load_scenario(f)
    with pytest.raises(ScenarioError, match=f"^{re.escape(message)}$"):
        check_world_message(sc)


def on_the_bus(f: Path) -> None:
    """The scenario loads and the bus accepts its world message."""
    sc = load_scenario(f)
    check_world_message(sc)
    assert codec.decode(WorldMessage, world_payload(sc)) == world_message(sc)


# ---- the doc and the module ---------------------------------------------------------------------

DOC = (REPO / "docs" / "scenarios.md").read_text()
DOC_ROWS = dict(re.findall(r"^\| `([A-Z_]+)` \| ([0-9.e+-]+) \|", DOC, flags=re.M))


def test_every_limit_is_in_the_doc_table_with_its_value() -> None:
    assert sorted(DOC_ROWS) == sorted(limits.__all__)
    for name, text in DOC_ROWS.items():
        assert float(text) == getattr(limits, name), name


def test_the_bus_reads_its_limits_from_the_one_module() -> None:
    assert (codec.MAX_STR, codec.MAX_ABS_FLOAT, codec.MAX_ITEMS, codec.MAX_INT) == (
        limits.MAX_STR,
        limits.MAX_ABS_FLOAT,
        limits.MAX_ITEMS,
        limits.MAX_INT,
    )
    assert codec.DEFAULT_MAX_BYTES == limits.DEFAULT_MESSAGE_BYTES
    assert WorldMessage.MAX_BYTES == limits.WORLD_MESSAGE_BYTES
    assert PathMessage.MAX_BYTES == limits.PATH_MESSAGE_BYTES
    assert LaserScan.MAX_BYTES == limits.SCAN_MESSAGE_BYTES


# ---- at and just past each limit ----------------------------------------------------------------


def test_name_at_and_past_max_str(tmp_path: Path) -> None:
    on_the_bus(write(tmp_path, {**BASE, "name": "n" * limits.MAX_STR}))
    f = write(tmp_path, {**BASE, "name": "n" * (limits.MAX_STR + 1)})
    refused(f, f"lim.yaml: name: is longer than {limits.MAX_STR} characters, got {limits.MAX_STR + 1}")
    # what the loader refuses, the bus would have refused too
    sc = load_scenario(write(tmp_path, BASE))
    msg = world_message(sc)
    raw = codec.encode(msg).replace(b'"name":"lim"', b'"name":"' + b"n" * (limits.MAX_STR + 1) + b'"')
    with pytest.raises(MessageError, match="too_large"):
        codec.decode(WorldMessage, raw)


def test_description_at_and_past_max_str(tmp_path: Path) -> None:
    load_scenario(write(tmp_path, {**BASE, "description": "d" * limits.MAX_STR}))
    f = write(tmp_path, {**BASE, "description": "d" * (limits.MAX_STR + 1)})
    refused(f, f"lim.yaml: description: is longer than {limits.MAX_STR} characters, got {limits.MAX_STR + 1}")


@pytest.mark.parametrize("past", [1.0000001e9, 1e300, -1e10], ids=["just-past", "1e300", "negative"])
def test_start_yaw_at_and_past_max_abs_float(tmp_path: Path, past: float) -> None:
    on_the_bus(write(tmp_path, {**BASE, "robot": {"start": [0.5, 0.5, limits.MAX_ABS_FLOAT]}}))
    f = write(tmp_path, {**BASE, "robot": {"start": [0.5, 0.5, past]}})
    refused(f, f"lim.yaml: robot.start[2]: is beyond ±1e+09, got {past!r}")


def test_lengths_at_and_past_max_abs_coordinate(tmp_path: Path) -> None:
    at = limits.MAX_ABS_COORDINATE_M
    on_the_bus(write(tmp_path, {**BASE, "bounds": [0, 0, at, 4]}))
    refused(
        write(tmp_path, {**BASE, "bounds": [0, 0, at * (1 + 1e-9), 4]}),
        f"lim.yaml: bounds[2]: is beyond ±100000 m, got {at * (1 + 1e-9)!r}",
    )


def test_polygon_points_at_and_past_the_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenario_module, "MAX_POLYGON_VERTICES", 5)
    pentagon = [[2, 1], [3, 1.5], [3, 2.5], [2, 3], [1.5, 2]]
    load_scenario(write(tmp_path, {**BASE, "obstacles": [{"polygon": pentagon}]}))
    closed = [*pentagon, pentagon[0]]  # a closing point does not count
    load_scenario(write(tmp_path, {**BASE, "obstacles": [{"polygon": closed}]}))
    hexagon = [[2, 1], [3, 1.5], [3, 2.5], [2, 3], [1.5, 2.5], [1.5, 1.5]]
    f = write(tmp_path, {**BASE, "obstacles": [{"polygon": hexagon}]})
    refused(f, "lim.yaml: obstacles[0].polygon: has more than 5 points, got 6")


def test_the_real_polygon_limit_is_one_list_on_the_wire() -> None:
    assert limits.MAX_POLYGON_VERTICES <= limits.MAX_ITEMS


def test_obstacle_count_at_and_past_the_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenario_module, "MAX_OBSTACLES", 3)
    three = [{"polygon": square(1 + i * 0.5, 2)} for i in range(3)]
    load_scenario(write(tmp_path, {**BASE, "obstacles": three}))
    f = write(tmp_path, {**BASE, "obstacles": [*three, {"circle": [3, 1, 0.1]}]})
    refused(f, "lim.yaml: obstacles: has more than 3 obstacles, got 4")


def test_vertex_total_at_and_past_the_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenario_module, "MAX_VERTICES", 8)
    two = [{"polygon": square(1, 2)}, {"polygon": square(2, 2)}]
    load_scenario(write(tmp_path, {**BASE, "obstacles": two}))
    f = write(tmp_path, {**BASE, "obstacles": [*two, {"polygon": square(3, 2)}]})
    refused(f, "lim.yaml: obstacles[2].polygon: brings the points of all polygons past 8, got 12")


def test_file_size_at_and_past_the_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    f = write(tmp_path, BASE)
    size = f.stat().st_size
    monkeypatch.setattr(scenario_module, "MAX_FILE_BYTES", size)
    load_scenario(f)
    f.write_text(f.read_text() + " ")
    refused(f, f"lim.yaml: the file is larger than {size} bytes (the limit)")


def test_a_device_file_is_read_no_further_than_the_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scenario_module, "MAX_FILE_BYTES", 1024)
    refused(Path("/dev/zero"), "zero: the file is larger than 1024 bytes (the limit)")


def test_world_message_bytes_at_and_past_the_bus_limit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    obstacles = [{"polygon": square(1 + 0.1 * i, 2, 0.05)} for i in range(20)]
    f = write(tmp_path, {**BASE, "obstacles": obstacles})
    size = len(world_payload(load_scenario(f)))
    monkeypatch.setattr(WorldMessage, "MAX_BYTES", size)
    on_the_bus(f)
    monkeypatch.setattr(WorldMessage, "MAX_BYTES", size - 1)
    with pytest.raises(MessageError, match="too_large"):  # the bus: refused
        codec.decode(WorldMessage, codec.encode(world_message(load_scenario(f))))
    refused_on_the_bus(  # the sender: refused first, in one line
        f,
        f"lim.yaml: obstacles: the world message would be {size} bytes, over the bus's limit of "
        f"{size - 1} (turnpath-hil plan takes up to the file limits)",
    )
    assert len(load_scenario(f).world.obstacles) == 20  # plan takes it


def test_obstacles_past_max_items_are_refused_for_the_bus_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from turnpath_hil.bus import convert

    monkeypatch.setattr(convert, "MAX_ITEMS", 2)
    two = [{"polygon": square(1, 2)}, {"polygon": square(2, 2)}]
    on_the_bus(write(tmp_path, {**BASE, "obstacles": two}))
    f = write(tmp_path, {**BASE, "obstacles": [*two, {"circle": [3, 1, 0.1]}]})
    refused_on_the_bus(
        f,
        "lim.yaml: obstacles: the bus's world message holds at most 2 obstacles, got 3 "
        "(turnpath-hil plan takes up to the file limits)",
    )
    assert len(load_scenario(f).world.obstacles) == 3


# ---- names that would break a terminal ----------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "shown"),
    [("red\x1b[31m", "'red\\x1b[31m'"), ("two\nlines", "'two\\nlines'"), ("lone\ud800", "'lone\\ud800'")],
    ids=["ansi-escape", "newline", "lone-surrogate"],
)
def test_a_name_that_is_not_printable_is_refused(tmp_path: Path, text: str, shown: str) -> None:
    f = tmp_path / "lim.yaml"
    f.write_text(yaml.safe_dump({**BASE, "name": text}, allow_unicode=False))  # YAML escapes them
    refused(f, f"lim.yaml: name: must not hold control characters or lone surrogates, got {shown}")


def test_a_lone_surrogate_in_a_description_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "lim.yaml"
    f.write_text(yaml.safe_dump({**BASE, "description": "ok\nthen \ud800"}, allow_unicode=False))
    refused(f, "lim.yaml: description: must not hold lone surrogates, got 'ok\\nthen \\ud800'")


def test_unicode_names_are_kept(tmp_path: Path) -> None:
    f = tmp_path / "lim.yaml"
    f.write_text(yaml.safe_dump({**BASE, "name": "café ⛵"}, allow_unicode=True), encoding="utf-8")
    assert load_scenario(f).name == "café ⛵"


# ---- one tolerance --------------------------------------------------------------------------------


def test_a_goal_exactly_r_from_an_obstacle_is_clear_for_loader_and_planner(tmp_path: Path) -> None:
    # 178 cm to an edge at 200 cm with R = 22 cm computes as 0.21999999999999997 m.
    f = write(
        tmp_path,
        {
            "units": "cm",
            "bounds": [0, 0, 500, 500],
            "obstacles": [{"polygon": [[200, 100], [400, 100], [400, 400], [200, 400]]}],
            "robot": {"start": [50, 250, 0]},
            "safety_radius": 22,
            "goal": [178, 250],
        },
    )
    sc = load_scenario(f)
    (robot,) = sc.robots
    assert robot.goal is not None
    assert scenario_module.world_clearance(sc.world, *robot.goal) < sc.safety_radius  # rounding is real
    result = plan_path(sc.world, (robot.start.x, robot.start.y), robot.goal, sc.safety_radius)
    assert not isinstance(result, NoPath), result
    past = write(tmp_path, {**yaml.safe_load(f.read_text()), "goal": [178.01, 250]}, name="past.yaml")
    refused(
        past,
        "past.yaml: goal: is 0.2199 m from an obstacle or wall, closer than safety_radius 0.22 m, "
        "got [178.01, 250]",
    )


# ---- the command line ---------------------------------------------------------------------------


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_plan_with_a_non_numeric_urdf_attribute_is_one_line_exit_2(tmp_path: Path) -> None:
    from turnpath_hil.robot_model import DEFAULT_URDF

    urdf = tmp_path / "big.urdf"
    urdf.write_text(DEFAULT_URDF.read_text().replace('<sphere radius="0.033"/>', '<sphere radius="big"/>', 1))
    f = write(tmp_path, {**BASE, "robot": {"start": [0.5, 0.5, 0.0], "urdf": "big.urdf"}})
    proc = run_cli("plan", str(f))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == (
        f"error: lim.yaml: robot.urdf: {urdf.resolve()}: left_wheel/collision/sphere@radius: "
        "must be a number, got 'big'\n"
    )


def test_ctrl_c_before_the_command_runs_exits_130_quietly(monkeypatch: pytest.MonkeyPatch) -> None:
    from turnpath_hil import cli

    def interrupted(name: str) -> Any:
        raise KeyboardInterrupt  # as if Ctrl-C landed while the command module was being imported

    monkeypatch.setattr(cli.importlib, "import_module", interrupted)
    assert cli.main(["plan", "x.yaml"]) == 130


def test_ctrl_c_in_a_child_python_m_exits_130_without_a_traceback(tmp_path: Path) -> None:
    # A real SIGINT into `python -m turnpath_hil.cli`, delivered by the process itself at start-up
    # (the module hook runs while the command modules are imported): no timing, no sleep.
    hook = tmp_path / "sitecustomize.py"
    hook.write_text(
        "import os, signal, sys\n"
        # a shell starts background jobs with SIGINT ignored, and Python keeps that: undo it, as
        # a terminal's Ctrl-C would find a foreground process
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "class _Interrupt:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'turnpath_hil.commands.plan':\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "        return None\n"
        "sys.meta_path.insert(0, _Interrupt())\n"
    )
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    proc = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "plan", "x.yaml"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=REPO,
    )
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr and "KeyboardInterrupt" not in proc.stderr
