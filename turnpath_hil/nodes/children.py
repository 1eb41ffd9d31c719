"""The child processes of a run: their command lines, their logs, the simulator's ready pipe,
and what ends a run when one dies. No zenoh here; :mod:`turnpath_hil.nodes.stack` uses it.

Every child gets ``TURNPATH_HIL_PARENT_PID`` (:data:`turnpath_hil.cli.PARENT_ENV`) in its
environment, so it asks the kernel to end it with the launcher (``PR_SET_PDEATHSIG``, see
:func:`turnpath_hil.cli.tie_to_parent`); :meth:`Children.stop` ends them all within 2 s.
"""

from __future__ import annotations

import json
import logging
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from contextlib import suppress
from pathlib import Path

from turnpath_hil.bus.keys import Keys
from turnpath_hil.cli import PARENT_ENV
from turnpath_hil.errors import NodeError
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario

__all__ = ["Children", "RunEnded", "check_alive", "child_argv", "read_ready", "wait_until"]

log = logging.getLogger(__name__)

STOP_GRACE_S = 1.5  # SIGTERM, then SIGKILL after this: all children are gone within 2 s
TAIL_LINES = 6  # a dead child's last log lines in the reason


class RunEnded(NodeError):
    """Ends a run early with an outcome of the whole run (failed, interrupted, timeout)."""

    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


class Children:
    """The child processes of one run; :meth:`stop` ends them all within 2 s, on every path.

    Each child's stdout and stderr go to ``<log_dir>/<name>.log``; :meth:`tail` reads its last lines
    for the reason of a run that a dying child ended.
    """

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str], pass_fds: tuple[int, ...] = ()) -> None:
        env = dict(os.environ)
        env[PARENT_ENV] = str(os.getpid())  # the child asks the kernel to end it with us
        with open(self.log_dir / f"{name}.log", "wb") as out:
            self.procs[name] = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out, env=env, pass_fds=pass_fds
            )

    def dead(self) -> list[str]:
        return [name for name, p in self.procs.items() if p.poll() is not None]

    def tail(self, name: str) -> str:
        try:
            lines = (self.log_dir / f"{name}.log").read_text("utf-8", "replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(line.strip() for line in lines[-TAIL_LINES:])

    def death_reason(self, name: str) -> str:
        code = self.procs[name].returncode
        tail = self.tail(name)
        return f"{name} exited with code {code}" + (f": {tail}" if tail else " (no output)")

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for p in self.procs.values():
            try:
                p.wait(max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                p.kill()
        for p in self.procs.values():  # reap the killed ones; a very loaded host may take a while
            with suppress(subprocess.TimeoutExpired):
                p.wait(5.0)


def child_argv(role: str, cfg: RunConfig, sc: Scenario, endpoint: str, keys: Keys) -> list[str]:
    """The command line of our ``sim``, ``planner`` or ``controller`` for this run."""
    base = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", cfg.child_log_level, role]
    bus = ["--connect", endpoint, "--prefix", keys.prefix, "--robot", keys.robot]
    if role == "sim":
        argv = [*base, str(sc.source), "--listen", endpoint, "--prefix", keys.prefix, "--robot", keys.robot]
        argv += ["--mode", "realtime" if cfg.realtime else "lockstep", "--start-paused"]
        argv += ["--tick-deadline", repr(cfg.tick_deadline_s), "--seed", str(cfg.seed)]
        return [*argv, "--gui"] if cfg.gui else argv
    if role == "controller":
        argv = [*base, *bus, "--speed", repr(cfg.speed_m_s)]
        if cfg.sim == "external":  # an outside simulator may serve no robot service: the file's robot
            spec = next((r for r in sc.robots if r.name == keys.robot), sc.robots[0])
            argv += ["--urdf", str(spec.urdf)]
            if spec.wheel_joints is not None:
                argv += ["--wheel-joints", *spec.wheel_joints]
            if spec.max_wheel_speed_rad_s is not None:
                argv += ["--max-wheel-speed", repr(spec.max_wheel_speed_rad_s)]
        return argv
    if cfg.sim == "external":  # no world service to ask: the planner reads the scenario itself
        return [*base, str(sc.source), *bus]
    return [*base, *bus]


def read_ready(fd: int, children: Children, deadline: float, stop: threading.Event) -> str:
    """The endpoint the simulator wrote to its ready pipe (it listens there by then)."""
    buf = b""
    try:
        while b"\n" not in buf:
            if stop.is_set():
                raise RunEnded("interrupted", "stopped by a signal")
            left = deadline - time.monotonic()
            if left <= 0:
                raise RunEnded("failed", "the simulator did not report its endpoint within the start timeout")
            ready, _, _ = select.select([fd], [], [], min(left, 0.1))
            if ready:
                chunk = os.read(fd, 65536)
                if not chunk:
                    break  # the simulator closed the pipe without a line: it is exiting
                buf += chunk
    finally:
        os.close(fd)
    if b"\n" not in buf:
        proc = children.procs["sim"]
        with suppress(subprocess.TimeoutExpired):
            proc.wait(1.0)
        raise RunEnded(
            "failed", children.death_reason("sim") if proc.poll() is not None else "sim closed its pipe"
        )
    endpoints = json.loads(buf.split(b"\n", 1)[0])["endpoints"]
    return str(next((e for e in endpoints if e.startswith("tcp/127.0.0.1:")), endpoints[0]))


def check_alive(children: Children, stop: threading.Event, allowed_dead: tuple[str, ...] = ()) -> None:
    """Raise :class:`RunEnded` on a signal or a dead child (but those named in ``allowed_dead``)."""
    if stop.is_set():
        raise RunEnded("interrupted", "stopped by a signal")
    for name in children.dead():
        if not name.startswith(allowed_dead):
            raise RunEnded("failed", children.death_reason(name))


def wait_until(
    what: str,
    ready: Callable[[], bool],
    children: Children,
    stop: threading.Event,
    deadline: float,
    changed: threading.Event,
    allowed_dead: tuple[str, ...] = (),
) -> bool:
    """Wait until ``ready()`` (True) or ``deadline`` (False); a dead child (but those named in
    ``allowed_dead``) or a signal ends the run."""
    while not ready():
        check_alive(children, stop, allowed_dead)
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        changed.wait(min(left, 0.1))
        changed.clear()
    log.debug("ready: %s", what)
    return True
