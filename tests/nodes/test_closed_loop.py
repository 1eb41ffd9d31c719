"""The main job end to end: `turnpath-hil run` with three real processes on real Zenoh (loopback).

Nothing here is faked: the launcher starts the PyBullet simulator, the planner service and the
controller as separate OS processes; the checks read the JSON summary computed from the
simulator's ground truth.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from tests.conftest import SCENARIOS, child_pids, free_port
from turnpath_hil.bus import BusConfig, Keys, open_session
from turnpath_hil.nodes.common import wait_for_liveliness

pytestmark = pytest.mark.slow

PAPER = sorted((SCENARIOS / "paper").glob("fig*.yaml"))
LOCAL_MINIMUM = sorted(
    p
    for p in (SCENARIOS / "families").glob("*.yaml")
    if any(tag in p.stem for tag in ("cup", "c_shape", "trap"))
)


def run_cli(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").exists() and " Z " not in Path(f"/proc/{pid}/stat").read_text()


def test_scenario_lists_are_not_empty() -> None:
    assert len(PAPER) >= 12, PAPER
    assert len(LOCAL_MINIMUM) >= 3, LOCAL_MINIMUM


DRIVEN = PAPER + LOCAL_MINIMUM


@pytest.fixture(scope="module")
def driven() -> dict[str, dict]:
    """Every scenario of DRIVEN driven once by `turnpath-hil sweep` (docs/sweeps.md): the closed
    loop's three processes on real Zenoh, started once and handed one scenario after another
    (warm workers: `load`, then the run's handshake; bit-identical to fresh runs, test_warm.py),
    so the 15 drives do not pay 15 start-ups. Fresh `run`s are the other tests of this module.
    The summaries (run --json's, one JSON line per scenario) by file stem; each test checks its own."""
    done = run_cli("sweep", *map(str, DRIVEN), "--json", timeout=1200.0)
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    assert [Path(r["file"]).stem for r in rows] == [p.stem for p in DRIVEN], done.stderr[-3000:]
    return {Path(r["file"]).stem: r for r in rows}


@pytest.mark.parametrize("scenario", DRIVEN, ids=[p.stem for p in DRIVEN])
def test_robot_reaches_the_goal_without_contact(scenario: Path, driven: dict[str, dict]) -> None:
    summary = driven[scenario.stem]
    assert "error" not in summary, summary
    assert summary["passed"] is True, summary  # the scenario's own expect: block
    R = summary["safety_radius_m"]
    assert summary["reached"] is True and summary["outcome"] == "reached"
    assert summary["contacts"] == 0
    assert summary["min_clearance_m"] >= R - 0.02
    assert summary["max_cross_track_m"] <= 0.03
    assert summary["goal_error_m"] <= 0.03
    assert summary["driven_length_m"] >= summary["planned_length_m"] * 0.98


def test_an_expected_no_path_passes_and_the_robot_never_moves() -> None:
    scenario = SCENARIOS / "families" / "enclosed_goal.yaml"  # expect: {outcome: no_path}
    done = run_cli("run", str(scenario), "--json", "--quiet")
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads(done.stdout)
    assert summary["outcome"] == "no_path" and summary["reason"] == "goal_enclosed"
    assert summary["driven_length_m"] == 0.0 and summary["ticks"] == 0
    assert summary["passed"] is True


def test_an_unexpected_no_path_exits_1_with_the_planners_reason(tmp_path: Path) -> None:
    text = (SCENARIOS / "families" / "enclosed_goal.yaml").read_text()
    scenario = tmp_path / "enclosed_goal.yaml"
    scenario.write_text(text.replace("expect: {outcome: no_path}\n", ""))
    done = run_cli("run", str(scenario), "--json", "--quiet")
    assert done.returncode == 1, done.stderr
    summary = json.loads(done.stdout)
    assert summary["outcome"] == "no_path" and summary["reason"] == "goal_enclosed"
    failed = [c for c in summary["checks"] if not c["passed"]]
    assert [c["check"] for c in failed] == ["outcome", "goal_error_m"]
    assert summary["driven_length_m"] == 0.0


def test_bad_scenario_exits_2_with_the_message() -> None:
    bad = Path(__file__).resolve().parent.parent / "fixtures" / "bad_scenarios" / "unknown_top_key.yaml"
    done = run_cli("run", str(bad))
    assert done.returncode == 2
    assert "unknown_top_key.yaml: safety_raduis: unknown key, did you mean 'safety_radius'?" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupting_a_run_leaves_nothing_running(sig: signal.Signals) -> None:
    port, prefix = free_port(), f"t{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "turnpath_hil.cli",
            "run",
            str(PAPER[0]),
            "--quiet",
            "--json",
            "--port",
            str(port),
            "--prefix",
            prefix,
            "--speed",
            "0.05",
            "--realtime",  # a drive of ~45 s: the signal surely comes mid-drive
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
    )
    try:
        keys = Keys(prefix)
        with open_session(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_s=60.0)) as session:
            assert wait_for_liveliness(session, keys.alive_controller, 60.0), "controller never came up"
        kids = child_pids(proc.pid)
        assert len(kids) == 3, kids
        proc.send_signal(sig)
        proc.wait(10)
        assert [k for k in kids if alive(k)] == []
        assert proc.returncode == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()  # type: ignore[union-attr]
        proc.stderr.close()  # type: ignore[union-attr]
