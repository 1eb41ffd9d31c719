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
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )


def test_a_shutdown_that_hangs_past_the_report_time_prints_every_threads_stack() -> None:
    done = _run(report_s=0.2, shutdown_s=1.5)
    assert "most recent call first" in done.stderr and "<module>" in done.stderr, done.stderr
    assert done.stdout == "exited\n"  # a report only: the process still winds down itself


def test_a_prompt_shutdown_prints_nothing() -> None:
    done = _run(report_s=3.0, shutdown_s=0.0)
    assert done.stderr == "" and done.stdout == "exited\n", done.stderr


# The signal goes to another thread (as the kernel often does, to one of Zenoh's), while the main
# thread is blocked in a long wait with a timeout, as the paused simulator waits on its inbox.
OTHER_THREAD = textwrap.dedent(
    """
    import queue, signal, sys, threading, time
    from turnpath_hil.nodes import common
    inbox = queue.SimpleQueue()
    with common.install_stop_signals(wake=lambda: inbox.put("WAKE")) as stop:
        def other():
            time.sleep(0.2)
            signal.pthread_kill(threading.get_ident(), signal.SIGTERM)  # to this thread only
            time.sleep(30)
        threading.Thread(target=other, daemon=True).start()
        try:
            got = inbox.get(timeout=float(sys.argv[1]))
        except queue.Empty:
            got = "timed out"
        print(got, stop.is_set(), flush=True)
    print(signal.getsignal(signal.SIGTERM) is signal.SIG_DFL, signal.set_wakeup_fd(-1), flush=True)
    """
)


def test_a_signal_taken_by_another_thread_wakes_a_blocked_main_thread_at_once() -> None:
    done = subprocess.run(
        [sys.executable, "-c", OTHER_THREAD, "20"], capture_output=True, text=True, timeout=60, check=True
    )
    # Before the wakeup pipe the handler ran only once the main thread's 20 s wait had run out.
    # After the with: the default handler and no wakeup descriptor again (restored).
    assert done.stdout.split("\n")[:2] == ["WAKE True", "True -1"], (done.stdout, done.stderr)


SCOPES = textwrap.dedent(
    """
    import os, signal, threading, time
    from turnpath_hil.nodes import common

    def readers():
        return sum(t.name == "stop-signals" for t in threading.enumerate())

    # Nested, closed in order (what with-blocks do): each scope's SIGTERM sets its event.
    with common.install_stop_signals() as outer:
        with common.install_stop_signals() as inner:
            os.kill(os.getpid(), signal.SIGTERM)
            assert inner.wait(5.0) and outer.wait(5.0)  # the inner passes the byte on to the outer
    # One after the other: a fresh scope works after a closed one.
    for _ in range(3):
        with common.install_stop_signals() as again:
            os.kill(os.getpid(), signal.SIGTERM)
            assert again.wait(5.0)
    deadline = time.monotonic() + 5.0
    while readers() and time.monotonic() < deadline:  # each closed scope's reader ends
        time.sleep(0.01)
    print(readers(), signal.set_wakeup_fd(-1), signal.getsignal(signal.SIGTERM) is signal.SIG_DFL)
    # Closed out of order: no error (the wakeup descriptor stays with the scope still open).
    a = common.install_stop_signals()
    b = common.install_stop_signals()
    a.restore()
    b.restore()
    print("out of order: ok")
    """
)


def test_stop_scopes_nest_and_give_everything_back() -> None:
    done = subprocess.run([sys.executable, "-c", SCOPES], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    # No reader left, no wakeup descriptor set, the default SIGTERM handler back.
    assert done.stdout.splitlines() == ["0 -1 True", "out of order: ok"], (done.stdout, done.stderr)
