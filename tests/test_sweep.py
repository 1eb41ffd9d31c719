"""The pure parts of ``sweep``: files, shards, runs, the table, JSON lines and the JUnit XML (exact),
and the flags that are refused before anything runs."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from turnpath_hil.cli import main
from turnpath_hil.sweep_tasks import (
    INTERRUPTED,
    PassRate,
    Result,
    Task,
    collect,
    exit_code,
    failed_checks,
    interrupted,
    json_line,
    junit_xml,
    parse_shard,
    pass_rates,
    progress_line,
    shard,
    table,
    tasks,
    wilson_interval,
)
from turnpath_hil.verdict import RunSummary


def check(name: str, limit: object, value: object, passed: bool, robot: str = "robot") -> dict:
    return {"check": name, "limit": limit, "value": value, "passed": passed, "robot": robot}


def summary(**changes: object) -> RunSummary:
    """A plausible summary of a reached run; ``changes`` replace fields."""
    base = RunSummary(
        scenario="paper-fig9a",
        passed=True,
        reached=True,
        outcome="reached",
        reason="",
        checks=[
            check("outcome", "reached", "reached", True),
            check("goal_error_m", 0.05, 0.004, True),
            check("sim_time_s", 62.5, 9.82, True),
            check("contacts", 0, 0, True),
        ],
        sim_time_s=9.82,
        wall_time_s=0.5,
        planned_length_m=3.2,
        driven_length_m=3.25,
        min_clearance_m=0.23,
        max_cross_track_m=0.01,
        goal_error_m=0.004,
        contacts=0,
        watchdog_events=0,
        missed_deadlines=0,
        safety_radius_m=0.22,
        ticks=491,
        drive_sim_s=9.82,
        drive_wall_s=0.4,
        controller_done=True,
        truth_sha256="b640702f8687df1a" + "0" * 48,
        endpoint="",
        prefix="",
        lost=[],
        robots=[],
    )
    return dataclasses.replace(base, **changes)


def collided() -> RunSummary:
    return summary(
        scenario="tight",
        passed=False,
        reached=False,
        outcome="collision",
        reason="obstacle:2",
        checks=[
            check("outcome", "reached", "collision", False),
            check("goal_error_m", 0.05, 1.23456, False),
            check("sim_time_s", 40.0, 3.1, True),
            check("contacts", 0, 1, False),
        ],
        sim_time_s=3.1,
        goal_error_m=1.23456,
        max_cross_track_m=math.nan,
        contacts=1,
    )


PASS = Result(
    Task("scenarios/paper/fig9a.yaml", "/r/scenarios/paper/fig9a.yaml"), summary(), wall_time_s=1.25
)
FAIL = Result(Task("suite/tight.yaml", "/r/suite/tight.yaml", seed=7), collided(), wall_time_s=2.5)
ERROR = Result(
    Task("suite/bad/broken.yaml", "/r/suite/bad/broken.yaml"),
    error="broken.yaml: safety_radius: is required",
    error_type="ScenarioError",
    wall_time_s=0.001,
)


# ---- which runs -------------------------------------------------------------------------------------


def test_collect_searches_directories_recursively_sorted_and_keeps_named_files(tmp_path: Path) -> None:
    for name in ("b.yaml", "a.yml", "notes.txt", "sub/z.yaml", "sub/deeper/c.yaml", "Sub2/x.YAML"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("")
    d = tmp_path.as_posix()
    found = collect([tmp_path, tmp_path / "missing.yaml", tmp_path / "b.yaml"])
    assert found == [
        f"{d}/a.yml",
        f"{d}/b.yaml",
        f"{d}/sub/deeper/c.yaml",
        f"{d}/sub/z.yaml",
        f"{d}/missing.yaml",  # named: kept, it becomes an error testcase
    ]  # b.yaml named again: run once; notes.txt and x.YAML are not scenario files


def test_collect_of_an_empty_directory_is_empty(tmp_path: Path) -> None:
    assert collect([tmp_path]) == []


@given(st.lists(st.text(min_size=1, max_size=5), unique=True, max_size=40), st.integers(1, 12))
def test_shards_cover_every_file_exactly_once_and_balance(files: list[str], count: int) -> None:
    parts = [shard(files, i, count) for i in range(1, count + 1)]
    flat = [f for p in parts for f in p]
    assert sorted(flat) == sorted(files)
    assert len(flat) == len(files)
    assert max(map(len, parts)) - min(map(len, parts)) <= 1
    assert parts == [shard(list(files), i, count) for i in range(1, count + 1)]  # deterministic


def test_shard_is_by_position_modulo_n() -> None:
    files = [f"f{k}" for k in range(7)]
    assert shard(files, 1, 3) == ["f0", "f3", "f6"]
    assert shard(files, 3, 3) == ["f2", "f5"]
    assert shard(files, 1, 1) == files
    with pytest.raises(ValueError, match=re.escape("shard 4/3: needs 1 <= I <= N")):
        shard(files, 4, 3)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0/2", "needs 1 <= I <= N, got '0/2'"),
        ("3/2", "needs 1 <= I <= N, got '3/2'"),
        ("1/0", "needs 1 <= I <= N, got '1/0'"),
        ("1", "expected I/N (e.g. 1/4), got '1'"),
        ("a/b", "expected I/N (e.g. 1/4), got 'a/b'"),
    ],
)
def test_parse_shard_refuses(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        parse_shard(text)


def test_tasks_file_then_seed_then_repeat() -> None:
    got = tasks(["a.yaml", "d/b.yaml"], seeds=(3, 1), repeat=2, mode="in-process")
    assert [(Path(t.file).name, t.seed, t.repeat) for t in got] == [
        ("a.yaml", 3, 1),
        ("a.yaml", 3, 2),
        ("a.yaml", 1, 1),
        ("a.yaml", 1, 2),
        ("b.yaml", 3, 1),
        ("b.yaml", 3, 2),
        ("b.yaml", 1, 1),
        ("b.yaml", 1, 2),
    ]
    assert all(Path(t.path).is_absolute() and t.mode == "in-process" for t in got)
    assert got[1].label == "a.yaml [seed 3, run 2/2]"
    assert tasks(["a.yaml"])[0].label == "a.yaml [seed 0]"
    with pytest.raises(ValueError, match="repeat must be at least 1, got 0"):
        tasks(["a.yaml"], repeat=0)


def test_exit_code_is_zero_only_when_every_run_passed() -> None:
    assert exit_code([PASS, PASS]) == 0
    assert exit_code([PASS, FAIL]) == 1
    assert exit_code([PASS, ERROR]) == 1
    assert exit_code([]) == 0  # an empty shard has nothing that failed


# ---- reports ----------------------------------------------------------------------------------------


def test_table() -> None:
    assert table([PASS, FAIL, ERROR], 4.0) == "\n".join(
        [
            "scenario                    seed  result  outcome    checks  sim s  wall s",
            "scenarios/paper/fig9a.yaml     0  pass    reached       4/4   9.82    1.25",
            "suite/tight.yaml               7  FAIL    collision     1/4   3.10    2.50",
            "suite/bad/broken.yaml          0  ERROR   error           -      -    0.00",
            "3 runs: 1 passed, 1 failed, 1 error in 4.00 s wall (45.0 runs/min)",
        ]
    )


def test_table_marks_repeats_and_escapes_control_characters() -> None:
    t = Task("a\x1b[2J.yaml", "/a.yaml", repeat=2, repeats=3)
    out = table([Result(t, summary())])
    assert "a\\x1b[2J.yaml #2" in out
    assert "\x1b" not in out


def test_failed_checks_name_limit_and_value() -> None:
    assert failed_checks(collided()) == [
        "robot: outcome = collision (limit reached)",
        "robot: goal_error_m = 1.235 (limit 0.05)",
        "robot: contacts = 1 (limit 0)",
    ]


def test_json_line_is_the_summary_plus_file_and_seed_in_strict_json() -> None:
    line = json_line(FAIL)
    text = json.dumps(line, allow_nan=False)  # NaN would raise: it is null
    back = json.loads(text)
    assert (back["file"], back["seed"], back["repeat"]) == ("suite/tight.yaml", 7, 1)
    assert back["max_cross_track_m"] is None
    assert back["outcome"] == "collision" and back["passed"] is False
    assert back["task_wall_time_s"] == 2.5
    assert set(dataclasses.asdict(collided())) <= set(back)
    assert json_line(ERROR) == {
        "file": "suite/bad/broken.yaml",
        "seed": 0,
        "repeat": 1,
        "passed": False,
        "error": "broken.yaml: safety_radius: is required",
        "error_type": "ScenarioError",
    }


EXPECTED_JUNIT = """\
<?xml version="1.0" encoding="utf-8"?>
<testsuites name="turnpath-hil sweep" tests="3" failures="1" errors="1" time="4.000">
  <testsuite name="turnpath-hil sweep" tests="3" failures="1" errors="1" skipped="0" time="4.000">
    <testcase classname="scenarios.paper" name="fig9a.yaml [seed 0]" file="scenarios/paper/fig9a.yaml" \
time="1.250">
      <system-out>paper-fig9a: reached, 4/4 checks, 9.82 s sim, truth b640702f8687df1a</system-out>
    </testcase>
    <testcase classname="suite" name="tight.yaml [seed 7]" file="suite/tight.yaml" time="2.500">
      <failure message="collision (expected reached): obstacle:2; 3 of 4 checks failed" type="expect">\
robot: outcome = collision (limit reached)
robot: goal_error_m = 1.235 (limit 0.05)
robot: contacts = 1 (limit 0)</failure>
      <system-out>tight: collision, 1/4 checks, 3.10 s sim, truth b640702f8687df1a</system-out>
    </testcase>
    <testcase classname="suite.bad" name="broken.yaml [seed 0]" file="suite/bad/broken.yaml" time="0.001">
      <error message="broken.yaml: safety_radius: is required" type="ScenarioError">\
broken.yaml: safety_radius: is required</error>
    </testcase>
  </testsuite>
</testsuites>
"""


def test_junit_xml_exact() -> None:
    assert junit_xml([PASS, FAIL, ERROR], 4.0) == EXPECTED_JUNIT


def test_junit_xml_escapes_and_parses() -> None:
    nasty = Result(
        Task('d&<x>/"q\x01".yaml', "/q.yaml"),
        error='bad "name" <here> & \x1b there \ud800',
        error_type="ScenarioError",
    )
    text = junit_xml([nasty, FAIL])
    text.encode("utf-8")  # no lone surrogate left
    root = ET.fromstring(text.encode("utf-8"))
    case = root.find("testsuite/testcase")
    assert case is not None
    assert case.get("classname") == "d&<x>"
    assert case.get("name") == '"q\ufffd".yaml [seed 0]'
    err = case.find("error")
    assert err is not None and err.get("message") == 'bad "name" <here> & \ufffd there \ufffd'
    assert [c.tag for c in root.iter() if c.tag in ("failure", "error")] == ["error", "failure"]


def test_junit_classname_of_a_top_level_file() -> None:
    root = ET.fromstring(junit_xml([Result(Task("x.yaml", "/x.yaml"), summary())]))
    assert root.find("testsuite/testcase").get("classname") == "sweep"  # type: ignore[union-attr]


def test_progress_line() -> None:
    assert progress_line(0, 4, 0, 0.0, width=8) == "sweep [        ] 0/4  0 not passed  0.0 s"
    assert progress_line(4, 4, 2, 12.34, width=8) == "sweep [########] 4/4  2 not passed  12.3 s"


# ---- flags refused before anything runs -------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--jobs", "0"], "argument --jobs: must be a positive integer, got '0'"),
        (["--repeat", "-1"], "argument --repeat: must be a positive integer, got '-1'"),
        (["--seeds", "1,,2"], "argument --seeds: expected comma-separated integers (e.g. 0,1,2), got '1,,2'"),
        (["--seeds", "1,-2"], "argument --seeds: must be zero or a positive integer, got '-2'"),
        (["--seeds", "1,2,1"], "argument --seeds: seed 1 is named twice in '1,2,1' (use --repeat)"),
        (["--seeds", "5-3"], "argument --seeds: range '5-3' ends before it begins (use A-B with A <= B)"),
        (["--seeds", "0-3,2"], "argument --seeds: seed 2 is named twice in '0-3,2' (use --repeat)"),
        (["--seeds", "0-x"], "argument --seeds: expected an integer, got 'x'"),
        (["--seeds", "0-100000"], "argument --seeds: more than 100000 seeds in '0-100000'"),
        (["--shard", "3/2"], "argument --shard: needs I <= N, got '3/2'"),
        (["--shard", "0/2"], "argument --shard: must be a positive integer, got '0'"),
        (["--shard", "1-2"], "argument --shard: expected I/N (e.g. 1/4), got '1-2'"),
        (
            ["--dask", "nonsense"],
            "argument --dask: expected a scheduler address like tcp://HOST:8786, got 'nonsense'",
        ),
        (["--dask", "tcp://h:0"], "argument --dask: must be a TCP port in 1..65535, got '0'"),
        (["--result-timeout", "0"], "argument --result-timeout: must be a positive finite number, got '0'"),
    ],
)
def test_bad_flags_are_one_line_and_exit_2(argv: list[str], message: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "x.yaml", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err == f"turnpath-hil sweep: error: {message} (see turnpath-hil sweep --help)\n"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--controller", "external", "--jobs", "2"],
            "--controller external: one run at a time, got --jobs 2",
        ),
        (
            ["--controller", "external", "--in-process"],
            "--controller external: needs process runs, not --in-process",
        ),
        (
            ["--junit", "/nonexistent-dir/j.xml"],
            "--junit /nonexistent-dir/j.xml: its folder /nonexistent-dir does not exist",
        ),
        (["--result-timeout", "5"], "--result-timeout: for --dask runs only"),
    ],
)
def test_bad_combinations_exit_2_before_running(argv: list[str], message: str, capsys) -> None:
    assert main(["sweep", "x.yaml", *argv]) == 2
    assert capsys.readouterr().err == f"turnpath-hil sweep: {message}\n"


def test_no_scenario_files_exit_2(tmp_path: Path, capsys) -> None:
    assert main(["sweep", str(tmp_path), "--in-process"]) == 2
    assert capsys.readouterr().err == f"turnpath-hil sweep: no scenario files (*.yaml, *.yml) in {tmp_path}\n"


def test_process_runs_pass_the_seed_to_the_simulator() -> None:
    from turnpath_hil.bus import Keys
    from turnpath_hil.launcher.children import sim_argv
    from turnpath_hil.run_config import RunConfig

    fig9a = Path(__file__).resolve().parent.parent / "scenarios" / "paper" / "fig9a.yaml"
    argv = sim_argv(RunConfig(seed=3), fig9a, ["tcp/127.0.0.1:0"], Keys("p"))
    assert argv[argv.index("--seed") + 1] == "3"


def test_a_run_a_signal_kept_from_reporting_is_an_interrupted_error_testcase() -> None:
    cut = interrupted(Task("suite/a.yaml", "/r/suite/a.yaml", seed=3))
    assert (cut.status, cut.outcome, cut.passed, exit_code([cut])) == ("ERROR", "interrupted", False, 1)
    assert table([cut]).splitlines()[1].split() == [
        "suite/a.yaml",
        "3",
        "ERROR",
        "interrupted",
        "-",
        "-",
        "0.00",
    ]
    error = ET.fromstring(junit_xml([cut])).find("testsuite/testcase/error")
    assert error is not None and error.get("type") == INTERRUPTED == "Interrupted"
    assert error.get("message") == "stopped by a signal before its result came back"
    assert json_line(cut)["error_type"] == "Interrupted"


# ---- pass rates over seeds ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("passed", "runs", "low", "high"),
    [
        (0, 10, 0.0, 0.2775),  # the "rule of three" region: never 0 wide at 0 passes
        (5, 10, 0.2366, 0.7634),
        (9, 10, 0.5958, 0.9821),
        (10, 10, 0.7225, 1.0),
        (1, 1, 0.2065, 1.0),
        (95, 100, 0.8882, 0.9785),
    ],
)
def test_wilson_interval_known_values(passed: int, runs: int, low: float, high: float) -> None:
    lo, hi = wilson_interval(passed, runs)
    assert (lo, hi) == (pytest.approx(low, abs=5e-5), pytest.approx(high, abs=5e-5))


@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_interval_holds_the_rate_within_zero_and_one(case: tuple[int, int]) -> None:
    passed, runs = case
    lo, hi = wilson_interval(passed, runs)
    assert 0.0 <= lo <= passed / runs <= hi <= 1.0


def test_wilson_interval_refuses_impossible_counts() -> None:
    with pytest.raises(ValueError, match=re.escape("need 0 <= passed <= runs and runs >= 1, got 3 of 2")):
        wilson_interval(3, 2)


def seeded(file: str, seed: int, passed: bool) -> Result:
    return Result(Task(file, "/" + file, seed), summary(passed=passed))


def test_several_seeds_give_a_pass_rate_per_scenario_in_table_json_and_junit() -> None:
    results = [seeded("a.yaml", k, k != 3) for k in range(10)] + [
        seeded("b.yaml", k, True) for k in range(10)
    ]
    assert pass_rates(results) == [PassRate("a.yaml", 10, 9), PassRate("b.yaml", 10, 10)]
    text = table(results, 2.0)
    assert text.endswith(
        "\n\nscenario  runs  passed  pass rate  95 % interval (Wilson)\n"
        "a.yaml      10       9     90.0 %  59.6 % .. 98.2 %\n"
        "b.yaml      10      10    100.0 %  72.2 % .. 100.0 %"
    )
    line = json_line(results[0], pass_rates(results)[0])
    assert line["pass_rate"] == {
        "runs": 10,
        "passed": 9,
        "rate": 0.9,
        "wilson95": list(wilson_interval(9, 10)),
    }
    props = {p.get("name"): p.get("value") for p in ET.fromstring(junit_xml(results)).iter("property")}
    assert props["a.yaml:pass_rate"] == "0.9000" and props["a.yaml:runs"] == "10"
    assert props["a.yaml:pass_rate_wilson95_low"] == "0.5958"
    assert props["b.yaml:pass_rate_wilson95_high"] == "1.0000"


def test_one_run_per_scenario_reports_no_pass_rate() -> None:
    results = [seeded("a.yaml", 0, True), seeded("b.yaml", 0, False)]
    assert "pass rate" not in table(results)
    assert "<properties" not in junit_xml(results)


def test_a_seed_range_sweep_in_process_prints_the_pass_rate(tmp_path: Path, capsys) -> None:
    scenario = tmp_path / "noisy.yaml"
    scenario.write_text(
        "bounds: [0, 0, 2, 2]\nsafety_radius: 0.2\nrobot:\n  start: [0.5, 1.0, 0.0]\ngoal: [1.3, 1.0]\n"
        "disturbances:\n  command_loss: 0.1\n  odometry_loss: 0.05\n"
    )
    code = main(["sweep", str(scenario), "--in-process", "--seeds", "0-2", "--json"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert code == 0
    assert [r["seed"] for r in rows] == [0, 1, 2]
    assert len({r["truth_sha256"] for r in rows}) == 3  # each seed its own run
    assert all(
        r["pass_rate"]
        == {"runs": 3, "passed": 3, "rate": 1.0, "wilson95": [rows[0]["pass_rate"]["wilson95"][0], 1.0]}
        for r in rows
    )


def test_a_failed_testcase_lists_each_robots_failed_checks() -> None:
    """Two robots meeting head-on (tests/fixtures/scenarios/head_on.yaml, in one process): the
    JUnit failure text names every robot's failed checks, each robot with the other it hit."""
    from turnpath_hil.inprocess import simulate

    head_on = Path(__file__).resolve().parent / "fixtures" / "scenarios" / "head_on.yaml"
    result = Result(Task("head_on.yaml", str(head_on)), summary=simulate(head_on), wall_time_s=0.5)
    failure = ET.fromstring(junit_xml([result], 1.0)).find(".//failure")
    assert failure is not None and failure.text is not None
    lines = failure.text.splitlines()
    assert "r1: outcome = collision (limit reached)" in lines
    assert "r2: outcome = collision (limit reached)" in lines
    assert "r1: robot_contact = r2 (limit none)" in lines and "r2: robot_contact = r1 (limit none)" in lines
    assert failure.get("message", "").startswith("collision (expected reached): robot:r2;")
