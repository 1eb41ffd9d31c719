"""A process's stop signals (``nodes.common.install_stop_signals``), in a real child process."""

from __future__ import annotations

import subprocess
import sys
import textwrap

CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    from turnpath_hil.nodes import common
    common.HANG_REPORT_S = float(sys.argv[1])
    stop = common.install_stop_signals()
    os.kill(os.getpid(), signal.SIGTERM)
    assert stop.wait(5.0)
    time.sleep(float(sys.argv[2]))  # a shutdown that takes this long
    print("exited", flush=True)
    """
)


def _run(report_s: float, shutdown_s: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", CHILD, str(report_s), str(shutdown_s)],
        capture_output=True, text=True, timeout=60, check=True,
    )


def test_a_shutdown_that_hangs_past_the_report_time_prints_every_threads_stack() -> None:
    done = _run(report_s=0.2, shutdown_s=1.5)
    assert "most recent call first" in done.stderr and "<module>" in done.stderr, done.stderr
    assert done.stdout == "exited\n"  # a report only: the process still winds down itself


def test_a_prompt_shutdown_prints_nothing() -> None:
    done = _run(report_s=3.0, shutdown_s=0.0)
    assert done.stderr == "" and done.stdout == "exited\n", done.stderr
