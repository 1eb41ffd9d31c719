"""`run` as a test instrument for outside code: the verdict from ground truth, runs that repeat bit
for bit, a handshake an outsider can follow, children that die with the launcher.

Real processes on real loopback Zenoh throughout. The outside controller is
``examples/external_controller.py`` (zenoh + the standard library only, written from
docs/protocol.md), with its misbehaviour flags: ``--stop-after/--claim-done`` (lies),
``--no-status`` (silent), ``--no-token`` (never declares itself), ``--connect-delay``.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS, alive, descendants, free_port
from turnpath_hil.bus import decode
from turnpath_hil.bus.messages import RobotDescription
from turnpath_hil.robot_model import load_robot_model

pytestmark = pytest.mark.slow

FIG9A = SCENARIOS / "paper" / "fig9a.yaml"
EXAMPLE = REPO / "examples" / "external_controller.py"
LINE = re.compile(r"connect to (\S+), prefix '([^']+)'")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "turnpath_hil.cli", *args]


@dataclass
class Launch:
    proc: subprocess.Popen[str]
    stderr: list[str] = field(default_factory=list)
    endpoint: str = ""
    prefix: str = ""
    announced: threading.Event = field(default_factory=threading.Event)

    def summary(self, timeout: float = 120.0) -> tuple[int, dict]:
        out, _ = self.proc.communicate(timeout=timeout)
        assert out.strip(), "".join(self.stderr)
        return self.proc.returncode, json.loads(out)


@contextmanager
def launch(*args: str) -> Iterator[Launch]:
    """``turnpath-hil run ... --json`` in the background; the announced endpoint and prefix parsed."""
    proc = subprocess.Popen(
        cli("run", *args, "--json", "--quiet"),
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    run = Launch(proc)

    def read() -> None:
        for line in proc.stderr:  # type: ignore[union-attr]
            run.stderr.append(line)
            m = LINE.search(line)
            if m and not run.announced.is_set():
                run.endpoint, run.prefix = m.group(1), m.group(2)
                run.announced.set()
        run.announced.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        yield run
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        reader.join(5)
        for pipe in (proc.stdout, proc.stderr):  # summary() closed them, unless the test failed first
            if pipe is not None:
                pipe.close()


@contextmanager
def outside_controller(run: Launch, *flags: str) -> Iterator[subprocess.Popen[bytes]]:
    assert run.announced.wait(60), "".join(run.stderr)
    assert run.endpoint, "".join(run.stderr)
    proc = subprocess.Popen(
        [sys.executable, str(EXAMPLE), "--connect", run.endpoint, "--prefix", run.prefix, *flags],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def external_run(*flags: str, scenario: Path = FIG9A, run_flags: tuple[str, ...] = ()) -> tuple[int, dict]:
    with (
        launch(str(scenario), "--controller", "external", *run_flags) as run,
        outside_controller(run, *flags),
    ):
        return run.summary()


def check(summary: dict, name: str) -> dict:
    return next(c for c in summary["checks"] if c["check"] == name)


# ---- the verdict comes from ground truth ----------------------------------------------------------


def test_a_controller_that_claims_done_far_from_the_goal_stops_short() -> None:
    code, s = external_run("--stop-after", "200", "--claim-done")
    assert code == 1, s
    assert s["outcome"] == "stopped_short"
    assert s["controller_done"] is True  # reported, decides nothing
    assert s["goal_error_m"] > 0.5
    assert check(s, "outcome")["passed"] is False
    assert check(s, "goal_error_m")["passed"] is False


@pytest.fixture(scope="module")
def silent_run() -> tuple[int, dict]:
    """One run with an outside controller that publishes no ControllerStatus (two tests read it)."""
    return external_run("--no-status")


def test_a_silent_controller_that_parks_on_the_goal_has_reached_it(silent_run: tuple[int, dict]) -> None:
    code, s = silent_run
    assert code == 0, s
    assert s["outcome"] == "reached"
    assert s["controller_done"] is False
    assert s["goal_error_m"] <= 0.05
    assert all(c["passed"] for c in s["checks"])


# ---- the handshake --------------------------------------------------------------------------------


def test_a_part_that_never_declares_its_token_fails_after_the_start_timeout_with_json() -> None:
    code, s = external_run("--no-token", run_flags=("--start-timeout", "4"))
    assert code == 1
    assert s["outcome"] == "failed"
    assert f"no liveliness token on {s['prefix']}/robot/alive/controller" in s["reason"]
    assert "within the start timeout of 4 s" in s["reason"], s["reason"]  # --start-timeout, not 30 s


def test_the_endpoint_is_printed_only_once_a_plain_client_open_succeeds() -> None:
    import zenoh

    # nobody will declare the controller's token: the run waits for it until the test has asked
    # its question, then the test ends it (a generous start timeout, never waited for)
    with launch(str(FIG9A), "--controller", "external", "--start-timeout", "120") as run:
        assert run.announced.wait(60) and run.endpoint, "".join(run.stderr)
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([run.endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("connect/timeout_ms", "0")  # one try, no retries
        conf.insert_json5("connect/exit_on_failure", "true")
        session = zenoh.open(conf)
        try:
            raw = None
            for reply in session.get(f"{run.prefix}/robot/srv/robot", timeout=5.0):
                if reply.ok is not None:
                    raw = reply.ok.payload.to_bytes()
            assert raw is not None, "the robot service did not answer a client that just connected"
        finally:
            session.close()
        run.proc.terminate()
        code, s = run.summary()
    assert (code, s["outcome"]) == (130, "interrupted"), s  # still waiting for the controller's token
    robot = decode(RobotDescription, raw)
    model = load_robot_model(REPO / "urdf" / "diffbot.urdf")
    assert robot.wheel_radius_m == model.wheel_radius_m
    assert robot.wheel_separation_m == model.wheel_separation_m
    assert robot.max_wheel_speed_rad_s == model.max_wheel_speed_rad_s
    assert robot.control_hz == 50


# ---- runs repeat bit for bit ----------------------------------------------------------------------


@pytest.mark.soak  # 5 runs next to a looping closed loop: a stress test (fresh runs repeat: test_faults)
def test_fresh_runs_repeat_bit_for_bit_also_under_load() -> None:
    stop = threading.Event()

    def load() -> None:  # another closed loop on the same 2 cores, over and over
        while not stop.is_set():
            subprocess.run(
                cli("run", str(SCENARIOS / "paper" / "fig10b.yaml"), "--json", "--quiet"),
                capture_output=True,
                timeout=240,
                stdin=subprocess.DEVNULL,
            )

    loader = threading.Thread(target=load)
    loader.start()
    try:
        summaries = []
        for _ in range(5):
            done = subprocess.run(
                cli("run", str(FIG9A), "--json", "--quiet"),
                capture_output=True,
                text=True,
                timeout=240,
                stdin=subprocess.DEVNULL,
            )
            assert done.returncode == 0, done.stdout + done.stderr
            summaries.append(json.loads(done.stdout))
    finally:
        stop.set()
        loader.join(300)
    assert {s["truth_sha256"] for s in summaries} == {summaries[0]["truth_sha256"]}
    assert all(s["missed_deadlines"] == 0 for s in summaries)
    volatile = {"wall_time_s", "drive_wall_s", "endpoint", "prefix"}
    strip = [{k: v for k, v in s.items() if k not in volatile} for s in summaries]
    assert all(s == strip[0] for s in strip)


def test_runs_with_an_outside_controller_repeat_bit_for_bit(silent_run: tuple[int, dict]) -> None:
    """A fresh run with a controller that reports its status drives what the silent one drove."""
    code, s = external_run()
    assert code == 0, s
    assert silent_run[0] == 0, silent_run[1]
    assert s["truth_sha256"] == silent_run[1]["truth_sha256"]


# ---- hygiene ---------------------------------------------------------------------------------------


def test_children_die_with_a_launcher_killed_by_sigkill() -> None:
    from turnpath_hil.bus import BusConfig, Keys, open_session
    from turnpath_hil.nodes.common import wait_for_liveliness

    port, prefix = free_port(), f"orphans{os.getpid()}"
    proc = subprocess.Popen(
        cli("run", str(FIG9A), "--realtime", "--json", "--quiet", "--port", str(port), "--prefix", prefix),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the children are re-parented to init, not to this test
    )
    try:
        # the controller's token is up once all three children are (the launcher starts them first)
        with open_session(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_s=60.0)) as session:
            assert wait_for_liveliness(session, Keys(prefix).alive_controller, 60.0), "no controller"
        kids = descendants(proc.pid)
        assert len(kids) >= 3, kids  # sim, planner, controller
        # a pidfd becomes readable when its process ends (it need not be our child)
        pidfds = {k: os.pidfd_open(k) for k in kids}
    finally:
        proc.kill()
        proc.wait()
    try:
        pending = set(pidfds.values())
        deadline = time.monotonic() + 10  # a hang guard: PR_SET_PDEATHSIG makes it immediate
        while pending and time.monotonic() < deadline:
            ready, _, _ = select.select(list(pending), [], [], max(0.0, deadline - time.monotonic()))
            pending -= set(ready)
    finally:
        for fd in pidfds.values():
            os.close(fd)
    left = [k for k in kids if alive(k)]
    for k in left:
        os.kill(k, signal.SIGKILL)
    assert not left, f"children outlived their launcher: {left}"


@pytest.mark.parametrize("role", ["controller", "planner"])
def test_sigterm_ends_a_part_whose_first_connection_is_pending(role: str) -> None:
    # A TCP listener that never speaks Zenoh: the part's first connection is accepted by the kernel
    # and then waits for a handshake that never comes. accept() tells us the part got that far.
    with socket.create_server(("127.0.0.1", 0)) as listener:
        listener.settimeout(60.0)
        port = listener.getsockname()[1]
        proc = subprocess.Popen(
            cli(role, "--connect", f"tcp/127.0.0.1:{port}", "--prefix", f"pending{os.getpid()}"),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            conn, _ = listener.accept()  # imports done, the first connect under way
            with conn:
                assert proc.poll() is None
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(10)  # a hang guard: retried for ever, a pending connect would never end
                except subprocess.TimeoutExpired:
                    pytest.fail(f"{role} still running 10 s after SIGTERM with its first connect pending")
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    _, err = proc.communicate()
    assert "Traceback" not in err


def test_a_planner_killed_at_start_up_ends_the_run_at_once_with_its_reason() -> None:
    with launch(str(FIG9A), "--start-timeout", "60") as run:
        deadline = time.monotonic() + 60
        planner = None
        while planner is None and time.monotonic() < deadline:
            for pid in descendants(run.proc.pid):
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                except OSError:
                    continue
                if b"planner" in cmd:
                    planner = pid
            time.sleep(0.02)
        assert planner is not None
        os.kill(planner, signal.SIGKILL)
        t0 = time.monotonic()
        code, s = run.summary()
        took = time.monotonic() - t0
    assert code == 1
    assert s["outcome"] == "failed"
    assert "planner exited" in s["reason"]
    # noticed within 1 s, then every child stopped within 2 s (docs/reliability.md); a launcher that
    # only noticed at its 60 s start timeout fails both the reason above and this generous bound
    assert took < 20.0


@pytest.mark.soak
def test_sixteen_concurrent_runs_next_to_a_standalone_simulator_each_report_their_own_scenario() -> None:
    sim = subprocess.Popen(
        cli("sim", str(SCENARIOS / "paper" / "fig12c.yaml")),  # the default port, default prefix
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    scenarios = [
        *sorted((SCENARIOS / "paper").glob("fig*.yaml"))[:12],
        SCENARIOS / "families" / "enclosed_goal.yaml",  # no path: must drive 0 m
        SCENARIOS / "families" / "gap_narrow.yaml",
        SCENARIOS / "families" / "cup.yaml",
        SCENARIOS / "families" / "enclosed_by_gaps.yaml",
    ]
    try:
        procs = [
            (
                sc,
                subprocess.Popen(
                    cli(
                        "run", str(sc), "--json", "--quiet", "--wall-timeout", "600", "--start-timeout", "120"
                    ),
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                ),
            )
            for sc in scenarios
        ]
        results = []
        for sc, p in procs:
            out, err = p.communicate(timeout=900)
            assert out.strip(), err
            results.append((sc, json.loads(out)))
    finally:
        sim.terminate()
        sim.wait(10)
    from turnpath_hil.scenario import load_scenario

    prefixes = set()
    for sc, s in results:
        assert s["scenario"] == load_scenario(sc).name
        prefixes.add(s["prefix"])
        if s["outcome"] == "no_path":
            assert s["driven_length_m"] == 0.0, (sc.name, s)
        else:
            assert s["driven_length_m"] == pytest.approx(s["planned_length_m"], rel=0.05), (sc.name, s)
    assert len(prefixes) == len(results)


def test_a_planner_lost_after_the_path_is_out_does_not_abort_the_drive() -> None:
    import zenoh

    from turnpath_hil.bus import BusConfig, Keys, open_session
    from turnpath_hil.nodes.common import call_service

    port, prefix = free_port(), f"lost{os.getpid()}"
    with launch(str(FIG9A), "--realtime", "--port", str(port), "--prefix", prefix) as run:
        cfg = BusConfig(connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_s=60.0)
        with open_session(cfg) as session:
            # the planner answers queries on the path key with its latest path: asked until it has one
            deadline = time.monotonic() + 60
            while call_service(session, Keys(prefix).path, timeout_s=1.0) is None:
                assert time.monotonic() < deadline, "".join(run.stderr)
                time.sleep(0.05)
        assert isinstance(session, zenoh.Session)
        planner = next(
            pid
            for pid in descendants(run.proc.pid)
            if b"planner" in Path(f"/proc/{pid}/cmdline").read_bytes()
        )
        os.kill(planner, signal.SIGKILL)
        code, s = run.summary()
    assert code == 0, (s["outcome"], s["reason"])
    assert s["outcome"] == "reached"
    assert s["lost"] == ["planner"]
    assert "planner exited during the drive" in s["reason"]


@pytest.mark.parametrize(
    ("flag", "make"),
    [
        ("--png", lambda tmp: tmp / "no-such-folder" / "run.png"),
        ("--log-dir", lambda tmp: tmp / "a-file"),
    ],
    ids=["png", "log-dir"],
)
def test_an_unwritable_output_is_refused_before_the_run(flag: str, make, tmp_path: Path) -> None:
    target = make(tmp_path)
    if flag == "--log-dir":
        target.write_text("a file, not a folder")
    done = subprocess.run(
        cli("run", str(FIG9A), flag, str(target), "--json"),
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode == 2, done.stderr
    assert flag in done.stderr and "Traceback" not in done.stderr
    assert done.stdout == ""  # refused before anything ran (a run would print its JSON summary)
