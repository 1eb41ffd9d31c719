"""The child processes of a run: their command lines, their logs, the simulator's ready pipe,
and what ends a run when one dies. No zenoh here; :mod:`turnpath_hil.launcher.stack` uses it.

Every child gets ``TURNPATH_HIL_PARENT_PID`` (:data:`turnpath_hil.launcher.PARENT_ENV`) in its
environment, so it asks the kernel to end it with the launcher (``PR_SET_PDEATHSIG``, see
:func:`turnpath_hil.cli.tie_to_parent`); :meth:`Children.stop` ends them all within 2 s.

Before the first child starts, :func:`precompile` makes sure our own modules have bytecode, so
the children do not each compile them from source (see there).
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import py_compile
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack, suppress
from pathlib import Path
from typing import TYPE_CHECKING

from turnpath_hil.errors import NodeError, RunEnded
from turnpath_hil.launcher import PARENT_ENV

if TYPE_CHECKING:  # this module stays light: the CLI starts the simulator before its heavy imports
    from turnpath_hil.bus.keys import Keys
    from turnpath_hil.run_config import RunConfig
    from turnpath_hil.scenario import Scenario

__all__ = [
    "PRECOMPILE_ENV",
    "Children",
    "SimStart",
    "check_alive",
    "child_argv",
    "log_dir",
    "precompile",
    "read_ready",
    "sim_argv",
    "wait_exit",
    "wait_until",
]

log = logging.getLogger(__name__)

STOP_GRACE_S = 1.5  # SIGTERM, then SIGKILL after this: all children are gone within 2 s
TAIL_LINES = 6  # a dead child's last log lines in the reason
#: ``0`` here turns :func:`precompile` off (Python's own PYTHONDONTWRITEBYTECODE is then obeyed).
PRECOMPILE_ENV = "TURNPATH_HIL_PRECOMPILE"
_precompiled = False


def _fresh(source: Path, cached: str) -> bool:
    """Whether ``cached`` is the bytecode Python would accept for ``source`` (timestamp pyc)."""
    try:
        with open(cached, "rb") as f:
            head = f.read(16)
        st = source.stat()
    except OSError:
        return False
    if len(head) != 16 or head[:4] != importlib.util.MAGIC_NUMBER:
        return False
    if head[4:8] != b"\0\0\0\0":  # hash-based bytecode (SOURCE_DATE_EPOCH builds): Python's to judge
        return True
    return (  # timestamp bytecode: valid while the source's mtime and size are the recorded ones
        int.from_bytes(head[8:12], "little") == int(st.st_mtime) & 0xFFFFFFFF
        and int.from_bytes(head[12:16], "little") == st.st_size & 0xFFFFFFFF
    )


def precompile(package: Path | None = None) -> int:
    """Write the missing or stale bytecode of our own package (``turnpath_hil``); returns how
    many modules it compiled.

    Only when ``sys.dont_write_bytecode`` is set (``PYTHONDONTWRITEBYTECODE``, as in many CI
    containers): Python then compiles every imported module from source in every process and keeps
    nothing, and a run starts four Python processes at once, so an editable install would pay about
    360 ms of CPU per run compiling our sources (docs/benchmarks.md, "`run` start-up").
    The files go where Python itself puts them (``__pycache__`` next to each source, ignored by
    git), as pip does for installed packages whatever the variable says: this overrides the
    variable for our own package. Third-party packages are not touched, nor is a tree that belongs
    to another user or cannot be written; ``TURNPATH_HIL_PRECOMPILE=0`` turns this off. Once per
    process, a few milliseconds when everything is fresh."""
    global _precompiled
    if _precompiled or not sys.dont_write_bytecode or os.environ.get(PRECOMPILE_ENV) == "0":
        return 0
    _precompiled = True
    root = package or Path(__file__).resolve().parent.parent
    try:
        if root.stat().st_uid != os.geteuid():  # another user's tree (a bind mount, say): not ours
            return 0
    except OSError:
        return 0
    done = 0
    for source in sorted(root.rglob("*.py")):
        cached = importlib.util.cache_from_source(str(source))
        if _fresh(source, cached):
            continue
        try:
            py_compile.compile(
                str(source),
                cfile=cached,
                doraise=True,
                invalidation_mode=py_compile.PycInvalidationMode.TIMESTAMP,
            )
        except py_compile.PyCompileError as exc:  # a module being edited: Python reports it on import
            log.debug("no bytecode for %s: %s", source, exc)
            continue
        except OSError as exc:  # read-only tree: leave it as it is
            log.debug("no bytecode for %s: %s", source, exc)
            break
        done += 1
    return done


class Children:
    """The child processes of one run; :meth:`stop` ends them all within 2 s, on every path.

    Each child's stdout and stderr go to ``<log_dir>/<name>.log``; :meth:`tail` reads its last lines
    for the reason of a run that a dying child ended.
    """

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str], pass_fds: tuple[int, ...] = ()) -> None:
        precompile()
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
        """SIGTERM, then SIGKILL after :data:`STOP_GRACE_S`, to every child still running."""
        procs = list(self.procs.values())
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        deadline = t0 + STOP_GRACE_S
        for p in procs:
            try:
                wait_exit(p, max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                p.kill()
            log.debug("child %d gone after %.3f s", p.pid, time.monotonic() - t0)
        for p in procs:  # reap the killed ones; a very loaded host may take a while
            with suppress(subprocess.TimeoutExpired):
                p.wait(5.0)
        if procs:
            log.debug("children stopped: %s", ", ".join(f"{n} {p.returncode}" for n, p in self.procs.items()))


def wait_exit(proc: subprocess.Popen[bytes], timeout_s: float) -> int:
    """``proc.wait(timeout_s)``, but told by the kernel when the process ends (a pidfd) instead of
    polling: ``Popen.wait`` with a timeout sleeps up to 50 ms between looks, which was most of the
    35-70 ms a run's children took to stop."""
    pidfd_open = getattr(os, "pidfd_open", None)
    if proc.returncode is not None or pidfd_open is None:
        return proc.wait(timeout_s)
    try:
        fd = pidfd_open(proc.pid)
    except OSError:  # a kernel without pidfds: Popen's own wait
        return proc.wait(timeout_s)
    try:
        code = proc.poll()
        if code is not None:  # reaped meanwhile: the pid may be another process's by now
            return code
        watch = select.poll()  # (not select.select: descriptors >= 1024 in a busy process)
        watch.register(fd, select.POLLIN)
        if not watch.poll(max(timeout_s, 0.0) * 1000.0):  # readable once it has exited
            raise subprocess.TimeoutExpired(proc.args, timeout_s)
    finally:
        os.close(fd)
    return proc.wait()


def sim_argv(cfg: RunConfig, scenario: Path, listen: list[str], keys: Keys) -> list[str]:
    """The command line of our simulator for this run, listening on ``listen``."""
    argv = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", cfg.child_log_level]
    argv += ["sim", str(scenario)]
    for endpoint in listen:
        argv += ["--listen", endpoint]
    argv += ["--prefix", keys.prefix, "--robot", keys.robot]
    argv += ["--mode", "realtime" if cfg.realtime else "lockstep", "--start-paused"]
    argv += ["--tick-deadline", repr(cfg.tick_deadline_s), "--seed", str(cfg.seed), "--on-miss", cfg.on_miss]
    return [*argv, "--gui"] if cfg.gui else argv


def child_argv(role: str, cfg: RunConfig, sc: Scenario | None, endpoint: str, keys: Keys) -> list[str]:
    """The command line of our ``planner`` or ``controller`` for this run (:func:`sim_argv` for the
    simulator). ``sc`` is needed with an outside simulator only (then they read the file)."""
    base = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", cfg.child_log_level, role]
    bus = ["--connect", endpoint, "--prefix", keys.prefix, "--robot", keys.robot]
    if cfg.sim == "external" and sc is None:
        raise ValueError("with an outside simulator, the planner and controller need the scenario")
    if role == "controller":
        argv = [*base, *bus, "--speed", repr(cfg.speed_m_s)]
        if cfg.sim == "external" and sc is not None:  # it may serve no robot service: the file's robot
            spec = next((r for r in sc.robots if cfg.bus_name(r.name) == keys.robot), None)
            if spec is None:
                raise ValueError(f"{sc.source}: no robot {keys.robot!r} in the scenario")
            argv += ["--urdf", str(spec.urdf)]
            if spec.wheel_joints is not None:
                argv += ["--wheel-joints", *spec.wheel_joints]
            if spec.max_wheel_speed_rad_s is not None:
                argv += ["--max-wheel-speed", repr(spec.max_wheel_speed_rad_s)]
        return argv
    if cfg.sim == "external" and sc is not None:  # no world service to ask: it reads the file itself
        return [*base, str(sc.source), *bus]
    return [*base, *bus]


def log_dir(cfg: RunConfig, cleanup: ExitStack) -> Path:
    """Where a run's children log: ``cfg.log_dir`` (made if missing), else a temporary directory
    that ``cleanup`` removes."""
    if cfg.log_dir is not None:
        cfg.log_dir.mkdir(parents=True, exist_ok=True)
        return cfg.log_dir
    return Path(cleanup.enter_context(tempfile.TemporaryDirectory(prefix="turnpath-run-")))


#: Retry schedule of the children's connection to the simulator's unix socket (Zenoh endpoint
#: metadata): they start before it listens, and Zenoh's default first retry comes after 1 s.
LOCAL_RETRY = "retry_period_init_ms=10;retry_period_max_ms=20;retry_period_increase_factor=1.5"
_SUN_PATH_MAX = 107  # a unix socket's path, in bytes, on Linux (sun_path is 108 with its NUL)


class SimStart:
    """Our simulator, started ahead of the rest of its stack: the first step of
    :meth:`~turnpath_hil.launcher.stack.Stack.start`, which the command line takes before its own
    heavy imports (``turnpath-hil run``), so the simulator imports while the launcher does.

    It listens on ``tcp/127.0.0.1:<port or 0>`` (for outside parts; the endpoint comes back on the
    ready pipe, :meth:`endpoint`) and, where the platform has them, on a unix socket in a private
    directory (``local``), whose path is known at once: our other children start with it right
    away and connect as soon as the simulator listens. :meth:`close` stops every child and removes
    the directories (idempotent); a :class:`Stack` that takes it over closes it with itself.
    """

    def __init__(self, cfg: RunConfig, scenario: Path, keys: Keys) -> None:
        self.t_start = time.monotonic()
        self.keys = keys
        self._exit = ExitStack()
        try:
            self.local = self._local_endpoint()
            self.children = Children(log_dir(cfg, self._exit))
            self._exit.callback(self.children.stop)
            listen = [f"tcp/127.0.0.1:{cfg.port or 0}", *([self.local] if self.local else [])]
            ready_r, ready_w = os.pipe()
            self._ready_r: int | None = ready_r
            self._exit.callback(self._close_ready)
            try:
                argv = [*sim_argv(cfg, scenario, listen, keys), "--ready-fd", str(ready_w)]
                self.children.start("sim", argv, pass_fds=(ready_w,))
            finally:
                os.close(ready_w)
        except BaseException:
            self._exit.close()
            raise

    def _local_endpoint(self) -> str | None:
        if not hasattr(socket, "AF_UNIX"):
            return None
        where = tempfile.mkdtemp(prefix="tp-")  # mode 0700: only this user can connect
        self._exit.callback(shutil.rmtree, where, ignore_errors=True)
        path = os.path.join(where, "bus.sock")
        return f"unixsock-stream/{path}" if len(os.fsencode(path)) <= _SUN_PATH_MAX else None

    @property
    def client_endpoint(self) -> str | None:
        """What our children connect to before the simulator listens (``local`` with a quick retry)."""
        return f"{self.local}#{LOCAL_RETRY}" if self.local else None

    def endpoint(self, deadline: float, stop: threading.Event) -> str:
        """The TCP endpoint from the ready pipe (it listens there by then); see :func:`read_ready`."""
        fd, self._ready_r = self._ready_r, None
        if fd is None:
            raise NodeError("the simulator's ready pipe was read already")
        return read_ready(fd, self.children, deadline, stop)

    def _close_ready(self) -> None:
        fd, self._ready_r = self._ready_r, None
        if fd is not None:
            os.close(fd)

    def close(self) -> None:
        self._exit.close()


def read_ready(fd: int, children: Children, deadline: float, stop: threading.Event) -> str:
    """The endpoint the simulator wrote to its ready pipe (it listens there by then)."""
    buf = b""
    watch = select.poll()  # (not select.select: descriptors >= 1024 in a process running many runs)
    watch.register(fd, select.POLLIN)
    try:
        while b"\n" not in buf:
            if stop.is_set():
                raise RunEnded("interrupted", "stopped by a signal")
            left = deadline - time.monotonic()
            if left <= 0:
                raise RunEnded("failed", "the simulator did not report its endpoint within the start timeout")
            if watch.poll(min(left, 0.1) * 1000.0):  # readable, or the write end closed (POLLHUP)
                chunk = os.read(fd, 65536)
                if not chunk:
                    break  # the simulator closed the pipe without a line: it is exiting
                buf += chunk
    finally:
        os.close(fd)
    if b"\n" not in buf:
        proc = children.procs["sim"]
        with suppress(subprocess.TimeoutExpired):
            wait_exit(proc, 1.0)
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
    while True:
        changed.clear()  # before the test: a change that comes after it ends the wait below at once
        if ready():
            break
        check_alive(children, stop, allowed_dead)
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        changed.wait(min(left, 0.1))
    log.debug("ready: %s", what)
    return True
