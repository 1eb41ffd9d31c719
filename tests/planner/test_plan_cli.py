"""``turnpath-hil plan``: exit codes, JSON schema, PNG output, clean errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import SCENARIOS
from turnpath_hil.commands import plan as plan_cmd

PAPER = SCENARIOS / "paper" / "fig9a.yaml"


def run(argv: list[str]) -> int:
    import argparse

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    plan_cmd.add_parser(sub)
    args = parser.parse_args(["plan", *argv])
    return plan_cmd.run_plan(args)


def test_json_for_a_found_path(capsys):
    assert run([str(PAPER), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "ok" and doc["reason"] is None
    assert set(doc) == {
        "status",
        "reason",
        "length",
        "turning_points",
        "segments",
        "min_clearance",
        "planning_ms",
    }
    assert doc["min_clearance"] >= 0.22 - 1e-6  # SI: the file is in cm
    assert doc["segments"][0]["start"] == [0.5, 0.5]
    assert {s["kind"] for s in doc["segments"]} <= {"line", "arc"}
    end = doc["segments"][-1]
    assert end["kind"] == "line" and end["end"] == pytest.approx([1.5, 2.5])


def test_no_path_exits_1_with_reason(capsys):
    assert run([str(SCENARIOS / "families" / "enclosed_goal.yaml"), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "no_path" and doc["reason"] == "goal_enclosed"
    assert run([str(SCENARIOS / "families" / "gap_narrow.yaml")]) == 1
    assert "gap_too_narrow" in capsys.readouterr().out


def test_start_and_goal_overrides_are_metres(capsys):
    assert run([str(PAPER), "--start", "0.5", "0.5", "--goal", "4.5", "0.5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["length"] == pytest.approx(4.0)  # along the bottom, nothing in the way
    assert run([str(PAPER), "--goal", "1.5", "1.5", "--json"]) == 1  # inside obstacle 1
    assert json.loads(capsys.readouterr().out)["reason"] == "goal_blocked"


TWO_ROBOTS = SCENARIOS / "families" / "two_robots.yaml"


def test_robot_names_the_robot_planned_and_is_needed_with_several(capsys):
    assert run([str(TWO_ROBOTS), "--robot", "r2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["segments"][0]["start"] == pytest.approx([0.5, 3.4])  # r2's own start
    assert doc["segments"][-1]["end"] == pytest.approx([5.5, 3.4])  # and goal
    assert run([str(TWO_ROBOTS)]) == 2
    assert capsys.readouterr().err == "error: two_robots.yaml: robots: 2 robots (r1, r2); name one\n"
    assert run([str(TWO_ROBOTS), "--robot", "r3"]) == 2
    assert capsys.readouterr().err == (
        "error: two_robots.yaml: robots: no robot named 'r3' (robots: r1, r2)\n"
    )
    assert run([str(PAPER), "--robot", "robot", "--json"]) == 0  # a robot: file's one robot is "robot"


def test_bad_input_exits_2_without_traceback(capsys, tmp_path):
    assert run([str(tmp_path / "missing.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no such file" in err and "Traceback" not in err
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\nbounds: [0, 0, 4, 4]\nrobot: {start: [1, 1, 0]}\n"
        "safety_radius: 0.2\ngoal: [3, 3]\nspeed: 3\n"
    )
    assert run([str(bad)]) == 2
    assert "bad.yaml" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # refused by the flag's type (turnpath_hil/argtypes.py)
        run([str(PAPER), "--goal", "nan", "1"])
    assert exc.value.code == 2
    assert "--goal: must be a finite number, got 'nan'" in capsys.readouterr().err


def test_png_is_written(tmp_path, capsys):
    out = tmp_path / "fig9a.png"
    assert run([str(SCENARIOS / "paper" / "fig9c.yaml"), "--png", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "path:" in capsys.readouterr().out


def test_console_entry_point_exit_code():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "turnpath_hil.cli",
            "plan",
            str(SCENARIOS / "families" / "gap_narrow.yaml"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1, proc.stderr
    assert json.loads(proc.stdout)["reason"] == "gap_too_narrow"
