"""Every long-running command stops on SIGINT/SIGTERM (docs/reliability.md: within 2 s) and
writes what it has: ``sweep`` (``--jobs 2`` in worker processes, on warm workers, and on a real
Dask cluster with a worker whose results cannot be fetched), ``view``, ``record``, ``replay``
and ``ros2``, each a real process that the test signals by PID.

The 2 s is a spec bound, not asserted on a stopwatch: each command must end before a hang
guard far longer (``STOP_GUARD_S``); the time it took is printed (``-s``). A sweep is signalled
once its progress bar (drawn when stderr is a terminal: a pseudo-terminal here) shows a
finished run, so the report has finished runs and interrupted ones. Every process that the
command started (its descendants, read from /proc while it ran) must be gone when it has exited.
"""

from __future__ import annotations

import os
import pty
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO, SCENARIOS, alive, descendants, free_port
from tests.nodes.test_sweep import dask_cluster
from turnpath_hil.bus import BusConfig, Keys, open_session
from turnpath_hil.nodes.common import wait_for_liveliness

pytestmark = pytest.mark.slow

#: [s] the hang guard: a command still running this long after its signal fails the test.
STOP_GUARD_S = 20.0
PAPER = sorted((SCENARIOS / "paper").glob("*.yaml"))
CLI = [sys.executable, "-m", "turnpath_hil.cli"]


class Command:
    """A CLI command whose stderr is a pseudo-terminal (so ``sweep`` draws its progress bar),
    read by a thread; stdout goes to a file. :meth:`signal` sends a signal by PID and waits,
    under :data:`STOP_GUARD_S`, for the exit; the descendants seen meanwhile are kept."""

    def __init__(self, *args: str, stdout: Path) -> None:
        master, slave = pty.openpty()
        with open(stdout, "wb") as out:
            self.proc = subprocess.Popen(
                [*CLI, *args], cwd=REPO, stdin=subprocess.DEVNULL, stdout=out, stderr=slave
            )
        os.close(slave)
        self.stdout = stdout
        self.err = ""
        self.seen: set[int] = set()
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, args=(master,), daemon=True)
        self._reader.start()

    def _read(self, fd: int) -> None:
        try:
            while True:
                try:
                    chunk = os.read(fd, 4096)
                except OSError:  # EIO: the other end is closed (the process has exited)
                    return
                if not chunk:
                    return
                with self._cond:
                    self.err += chunk.decode("utf-8", "replace")
                    self._cond.notify_all()
        finally:
            os.close(fd)

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """The first match of ``pattern`` in stderr; the descendants are sampled meanwhile."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                self.seen |= descendants(self.proc.pid)
                m = re.search(pattern, self.err)
                if m:
                    return m
                left = deadline - time.monotonic()
                assert left > 0 and self.proc.poll() is None, f"no {pattern!r} on stderr: {self.err[-2000:]}"
                self._cond.wait(min(left, 0.1))

    def signal(self, signum: int) -> tuple[int, float]:
        """Send ``signum``; (exit code, seconds until the exit)."""
        self.seen |= descendants(self.proc.pid)
        t0 = time.monotonic()
        self.proc.send_signal(signum)
        try:
            code = self.proc.wait(STOP_GUARD_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(
                f"still running {STOP_GUARD_S} s after {signum!r}: {self.err[-2000:]}"
            ) from None
        took = time.monotonic() - t0
        self._reader.join(5)
        return code, took

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for pid in self.seen:  # the test's own clean-up: what the command left (it must not)
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.fixture
def command() -> Iterator[list[Command]]:
    started: list[Command] = []
    yield started
    for c in started:
        c.close()


def cases(junit: Path) -> dict[str, ET.Element]:
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None
    return {c.get("name", ""): c for c in suite.iter("testcase")}


def interrupted(case: ET.Element) -> bool:
    """A run the signal cut: it ended as ``interrupted`` or never reported back."""
    error, failure = case.find("error"), case.find("failure")
    if error is not None:
        return error.get("type") == "Interrupted"
    return failure is not None and failure.get("message", "").startswith("interrupted ")


def passed(case: ET.Element) -> bool:
    return case.find("error") is None and case.find("failure") is None


def check_interrupted_sweep(
    c: Command, code: int, took: float, junit: Path, names: list[str], processes: bool = True
) -> None:
    """Exit 130; one testcase per run, every one passed (finished before the signal) or
    interrupted, some of each; the table on stdout; nothing the sweep started still alive."""
    print(f"sweep stopped {took:.2f} s after the signal")
    assert code == 130, c.err[-2000:]
    got = cases(junit)
    assert sorted(got) == sorted(f"{n} [seed 0]" for n in names)
    done = [n for n, case in got.items() if passed(case)]
    cut = [n for n, case in got.items() if interrupted(case)]
    assert sorted(done + cut) == sorted(got), {n: ET.tostring(case) for n, case in got.items()}
    assert done and cut, (done, cut)
    table = c.stdout.read_text()
    assert f"{len(names)} runs: {len(done)} passed, " in table, table
    assert " interrupted " in table, table
    assert bool(c.seen) == processes, c.seen  # a serial --in-process sweep starts none
    left = [pid for pid in c.seen if alive(pid)]
    assert not left, f"processes the sweep started are still running: {left}"


# ---- sweep -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mode", "signum"),
    [
        pytest.param(["--in-process", "--jobs", "2"], signal.SIGINT, id="in-process-jobs2-sigint"),
        pytest.param(["--in-process"], signal.SIGTERM, id="in-process-serial-sigterm"),
        pytest.param(["--jobs", "2"], signal.SIGTERM, id="warm-jobs2-sigterm"),
    ],
)
def test_sweep_stops_on_a_signal_and_reports_every_run(
    mode: list[str], signum: int, tmp_path: Path, command: list[Command]
) -> None:
    """``--in-process --jobs 2``: worker processes that run ``simulate()`` (terminated);
    ``--in-process`` alone: ``simulate()`` in the sweep's main thread (broken off); ``--jobs 2``:
    two warm stacks (their runs end as ``interrupted``, their processes are stopped)."""
    junit = tmp_path / "sweep.xml"
    files = PAPER if "--in-process" in mode else PAPER[:6]
    c = Command("sweep", *map(str, files), *mode, "--junit", str(junit), stdout=tmp_path / "out")
    command.append(c)
    c.wait_for(r"\] [1-9]\d*/\d+ ", 240)
    code, took = c.signal(signum)
    check_interrupted_sweep(c, code, took, junit, [f.name for f in files], processes="--jobs" in mode)


@pytest.mark.soak  # about 20 s (a Dask cluster, a result deadline): in the soak command, which CI runs too
def test_a_dask_sweep_gives_up_an_unreachable_worker_and_stops_on_sigint(
    tmp_path: Path, command: list[Command]
) -> None:
    """One worker of two advertises an address nobody listens on: its runs finish there, but
    their results can never be fetched. With ``--result-timeout 3`` each of its runs is an error
    testcase naming that address and the sweep finishes; with the default (330 s + 30 s) the
    sweep waits for them, and SIGINT ends it with the finished runs as they were."""
    files = PAPER[:4]
    with dask_cluster(1, unreachable=1) as (address, bad):
        given_up = tmp_path / "given_up.xml"
        c = Command("sweep", *map(str, files), "--repeat", "2", "--in-process", "--dask", address,
                    "--result-timeout", "3", "--junit", str(given_up), stdout=tmp_path / "out1")  # fmt: skip
        command.append(c)
        assert c.proc.wait(240) == 1, c.err[-2000:]
        got = cases(given_up)
        assert len(got) == 2 * len(files)
        errors = {n: case.find("error") for n, case in got.items() if not passed(case)}
        assert errors, "no run went to the unreachable worker"
        for name, error in errors.items():
            assert error is not None and error.get("type") == "ResultTimeout", (name, ET.tostring(got[name]))
            assert error.get("message") == (
                f"finished on worker {bad}, but its result could not be fetched within the result"
                " timeout of 3 s (--result-timeout)"
            ), name
        assert len(errors) < len(got), "no run came back from the reachable worker"

        junit = tmp_path / "sweep.xml"
        c = Command("sweep", *map(str, files), "--in-process", "--dask", address, "--junit", str(junit),
                    stdout=tmp_path / "out2")  # fmt: skip
        command.append(c)
        c.wait_for(r"\] [1-9]\d*/\d+ ", 240)
        code, took = c.signal(signal.SIGINT)
    print(f"dask sweep stopped {took:.2f} s after SIGINT")
    assert code == 130, c.err[-2000:]
    got = cases(junit)
    assert sorted(got) == sorted(f"{f.name} [seed 0]" for f in files)
    assert all(passed(case) or interrupted(case) for case in got.values())
    assert any(passed(case) for case in got.values()) and any(interrupted(case) for case in got.values())


# ---- view, record, replay, ros2 ----------------------------------------------------------------------


def start(*args: str, log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen([*CLI, *args], stdin=subprocess.DEVNULL, stdout=out, stderr=out)


def stop(proc: subprocess.Popen[bytes], signum: int) -> tuple[int, float]:
    t0 = time.monotonic()
    proc.send_signal(signum)
    try:
        code = proc.wait(STOP_GUARD_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise AssertionError(f"{proc.args!r} still running {STOP_GUARD_S} s after {signum!r}") from None
    return code, time.monotonic() - t0


def test_view_record_ros2_and_replay_stop_on_a_signal(tmp_path: Path) -> None:
    """A recording of fig9a (``simulate``) replayed at half speed is the bus; ``record``,
    ``view`` and ``ros2`` join it. Once each is up (the recorder's and the bridge's liveliness
    tokens, the viewer's "serving" line, the replayed clock on the bus), each gets its signal
    in turn, the replay last (still publishing): exit 0, and a complete recording."""
    pytest.importorskip("websockets")  # the view's server
    from turnpath_hil import simulate
    from turnpath_hil.record.mcapfile import read_recording

    recording = tmp_path / "fig9a.mcap"
    simulate(SCENARIOS / "paper" / "fig9a.yaml", record=recording)
    prefix = f"t{uuid.uuid4().hex[:8]}"
    keys = Keys(prefix)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = ("--connect", endpoint, "--prefix", prefix)
    replay = ["replay", str(recording), "--listen", endpoint, "--prefix", prefix, "--rate", "0.5"]
    procs = {
        "replay": start(*replay, "--wait-for", "alive/recorder", log=tmp_path / "replay.log"),
        "record": start("record", str(tmp_path / "again.mcap"), *bus, log=tmp_path / "record.log"),
        "view": start("view", "--port", str(free_port()), *bus, log=tmp_path / "view.log"),
        "ros2": start("ros2", *bus, "--ros-connect", endpoint, log=tmp_path / "ros2.log"),
    }
    signals = {
        "record": signal.SIGINT,
        "view": signal.SIGTERM,
        "ros2": signal.SIGINT,
        "replay": signal.SIGTERM,
    }
    codes: dict[str, tuple[int, float]] = {}
    try:
        with open_session(BusConfig(connect=(endpoint,), connect_timeout_s=60.0)) as session:
            assert wait_for_liveliness(session, keys.alive_recorder, 60.0)
            assert wait_for_liveliness(session, keys.alive_controller, 60.0)  # the bridge's
            clock = threading.Event()
            sub = session.declare_subscriber(keys.clock, lambda _sample: clock.set())
            assert clock.wait(60.0), "the replay publishes no clock"
            sub.undeclare()
        deadline = time.monotonic() + 60.0
        view_log = tmp_path / "view.log"
        while "serving prefix" not in view_log.read_text():
            assert time.monotonic() < deadline and procs["view"].poll() is None, view_log.read_text()
            time.sleep(0.05)  # a log line to wait on, under a deadline
        for name, signum in signals.items():
            assert procs[name].poll() is None, (name, (tmp_path / f"{name}.log").read_text())
            codes[name] = stop(procs[name], signum)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    print("exit after the signal:", ", ".join(f"{n} {t:.2f} s" for n, (_, t) in codes.items()))
    assert {n: code for n, (code, _) in codes.items()} == dict.fromkeys(signals, 0), {
        n: (tmp_path / f"{n}.log").read_text()[-1500:] for n in signals
    }
    rec = read_recording(tmp_path / "again.mcap")  # finished: summary, index, metadata
    assert rec.metadata["turnpath_hil"]["ended_by"] == "interrupted"
    assert any(m.key == keys.clock for m in rec.raw)
