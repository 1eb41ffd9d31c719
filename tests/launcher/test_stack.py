"""The run as two steps (turnpath_hil.launcher.stack, .drive): start a stack, drive one scenario over it.

Real processes on loopback Zenoh: the stack's children outlive a drive (what a sweep that keeps
its processes needs) and stop when the stack closes; the drive's summary is the one ``run`` gives.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS
from turnpath_hil.bus import BusConfig, Keys, encode, open_session
from turnpath_hil.bus.messages import PathMessage
from turnpath_hil.errors import TurnpathError
from turnpath_hil.launcher.drive import drive_scenario, run_closed_loop
from turnpath_hil.launcher.monitor import Monitor
from turnpath_hil.launcher.stack import Stack, start_stack
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import load_scenario

pytestmark = pytest.mark.slow


def test_a_drive_over_a_started_stack_leaves_its_children_running_and_matches_run() -> None:
    sc = load_scenario(SCENARIOS / "paper" / "fig9a.yaml")
    with start_stack(sc, RunConfig()) as stack:
        assert stack.endpoint.startswith("tcp/127.0.0.1:") and stack.prefix.startswith("turnpath-")
        summary = drive_scenario(stack, sc)
        assert stack.children is not None
        assert stack.children.dead() == [], "a drive must not stop the stack's children"
        procs = list(stack.children.procs.values())
    assert all(p.poll() is not None for p in procs), "closing the stack stops every child"
    assert summary.outcome == "reached" and summary.passed, summary.reason
    assert summary.prefix == stack.prefix and summary.endpoint == stack.endpoint
    whole, _ = run_closed_loop(sc, RunConfig())
    assert whole.truth_sha256 == summary.truth_sha256  # lockstep: the same drive, bit for bit


def test_a_scenario_with_other_robots_than_the_stack_is_refused_before_any_goal() -> None:
    one = load_scenario(SCENARIOS / "paper" / "fig9a.yaml")
    two = load_scenario(SCENARIOS / "families" / "two_robots.yaml")
    for started_with, driven in ((two, one), (one, two)):
        stack = Stack(started_with, RunConfig())  # not started: the check needs no process
        with pytest.raises(TurnpathError, match="not the stack's"):
            drive_scenario(stack, driven)


# ---- what docs/protocol.md promises an outside part ("Under run", steps 2 and 4) -----------------

PROTOCOL = (REPO / "docs" / "protocol.md").read_text()


@pytest.mark.parametrize(
    ("scenario", "options", "roles"),
    [
        ("paper/fig9a.yaml", {"controller": "external"}, "controller of 'robot'"),
        ("paper/fig9a.yaml", {"planner": "external"}, "planner"),
        (
            "paper/fig9a.yaml",
            {"planner": "external", "controller": "external"},
            "planner, controller of 'robot'",
        ),
        ("paper/fig9a.yaml", {"sim": "external"}, "sim"),
        ("families/two_robots.yaml", {"external_controllers": ("r2",)}, "controller of 'r2'"),
        ("paper/fig9a.yaml", {}, None),
    ],
)
def test_the_announcement_is_the_documented_line_and_the_documented_regex_parses_it(
    scenario: str, options: dict[str, object], roles: str | None, capsys: pytest.CaptureFixture[str]
) -> None:
    """An outside client parses the line with the regular expression docs/protocol.md gives, for
    every role: the role list is the documented form, the endpoint and prefix come back intact."""
    pattern = re.search(r"Parse it with the\s+regular expression `([^`]+)`", PROTOCOL)
    assert pattern is not None, "docs/protocol.md no longer gives the regular expression"
    stack = Stack(load_scenario(SCENARIOS / scenario), RunConfig(prefix="turnpath-3f9a0c1d", **options))  # type: ignore[arg-type]
    stack.endpoint = "tcp/127.0.0.1:41235"  # not started: announce needs no process
    got: list[tuple[str, str]] = []
    stack.announce(lambda endpoint, prefix: got.append((endpoint, prefix)))
    err = capsys.readouterr().err
    assert got == [("tcp/127.0.0.1:41235", "turnpath-3f9a0c1d")]  # launch()'s on_ready, every time
    if roles is None:
        assert err == "", "no outside part: no line"
        return
    assert err == (
        f"waiting for external {roles}: connect to tcp/127.0.0.1:41235, prefix 'turnpath-3f9a0c1d'"
        " (keys in docs/protocol.md)\n"
    )
    match = re.search(pattern.group(1), err)
    assert match is not None and match.groups() == ("tcp/127.0.0.1:41235", "turnpath-3f9a0c1d")


def test_the_launcher_takes_only_the_path_that_answers_its_goal_seq() -> None:
    """Step 4: a path with another goal_seq is ignored (an outside planner that leaves goal_seq 0
    is never heard), and of the paths answering the goal the one with the highest seq counts."""
    keys = Keys(f"t{uuid.uuid4().hex[:8]}")
    changed = threading.Event()

    def path(seq: int, goal_seq: int) -> bytes:
        return encode(
            PathMessage(seq, goal_seq, "ok", "", (0.5, 0.5), (1.5, 2.5), 0.22, 2.2, 0.3, 0.1, (), ())
        )

    with open_session(BusConfig(listen=("tcp/127.0.0.1:0",))) as session:
        monitor = Monitor(session, keys, changed)
        put = session.declare_publisher(keys.path)
        try:
            monitor.begin(1)

            def held_seq(expected: int) -> int | None:
                """The seq of the path the monitor holds, once it is ``expected`` (or after 10 s)."""
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    with monitor.lock:
                        held = monitor.path.seq if monitor.path is not None else None
                    if held == expected:
                        return held
                    changed.wait(0.1)
                    changed.clear()
                return held

            # One publisher, one subscriber: samples arrive in order, so once the later one is
            # held the earlier one was seen (and, with another goal_seq, passed over).
            put.put(path(seq=7, goal_seq=0))
            put.put(path(seq=3, goal_seq=1))
            assert held_seq(3) == 3, "a path for goal 0 must not answer goal 1"
            put.put(path(seq=2, goal_seq=1))  # older than the one held
            put.put(path(seq=9, goal_seq=0))  # another goal
            put.put(path(seq=4, goal_seq=1))
            assert held_seq(4) == 4
            # what a timeout's reason says of them
            expected = "2 path(s) for another goal ignored (2 with goal_seq 0; the goal's seq is 1)"
            assert monitor.ignored_paths() == expected
            monitor.begin(2)  # the next run of a warm stack starts from nothing
            assert monitor.ignored_paths() == ""
        finally:
            put.undeclare()
            monitor.close()


def test_a_refused_file_stops_the_simulator_started_ahead_and_leaves_nothing(tmp_path) -> None:
    """``run`` starts our simulator before it has read the scenario (docs/protocol.md, step 1);
    when the file is refused the command still exits 2 naming it, and the simulator, its log
    directory and its socket directory are gone."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nsafety_radius: -1\n")
    private, logs = tmp_path / "tmp", tmp_path / "logs"
    private.mkdir()
    done = subprocess.run(
        [sys.executable, "-m", "turnpath_hil.cli", "run", str(bad), "--log-dir", str(logs)],
        cwd=REPO,
        env={**os.environ, "TMPDIR": str(private)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("turnpath-hil run: bad.yaml: ") and len(done.stderr.splitlines()) == 1
    assert (logs / "sim.log").exists()  # it was started before the file was read
    assert os.listdir(private) == []  # its socket directory is gone
    running = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if str(bad).encode() in (entry / "cmdline").read_bytes():
                    running.append(entry.name)
            except OSError:
                continue
    assert running == []
