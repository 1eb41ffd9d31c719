"""``turnpath-hil sweep SCENARIO_OR_DIR...``: every scenario, judged by its ``expect:``; a table,
JSON lines or JUnit XML; exit 0 exactly when every run met its expectations (docs/sweeps.md).

Where the runs go:

* default: ``--jobs N`` warm workers on threads of this process
  (:class:`~turnpath_hil.launcher.warm.WarmStack`): each starts simulator, planner and controller
  once and moves them from scenario to scenario with the simulator's ``load`` (the same ground
  truth as a fresh run of each);
* ``--fresh``: each run is a fresh ``turnpath-hil run`` (:func:`~turnpath_hil.launcher.drive.run_closed_loop`:
  its own processes, port and key prefix), ``--jobs N`` of them at a time;
* ``--in-process``: :func:`~turnpath_hil.inprocess.simulate` (no network, the same ground truth as a
  lockstep run); ``--jobs N > 1`` in N worker processes that import everything once and then take
  run after run;
* ``--dask ADDRESS``: the same runs as tasks on a Dask cluster (the optional ``dask`` extra).

SIGINT and SIGTERM (:func:`~turnpath_hil.nodes.common.install_stop_signals`, as for ``run``) end
the sweep: runs under way end as ``interrupted`` (process runs through their stop event, the
worker processes of ``--in-process`` are terminated, a serial ``simulate()`` is broken off), runs
not started or not reported back are listed as ``interrupted`` error testcases, and the table,
JSON lines and JUnit file are written as usual. The main thread never blocks on a run: it waits
on futures with short timeouts, Dask's included (:func:`_watch`).

Exit codes: 0 every run passed, 1 one did not (or a file could not be run), 2 bad flags, 130 a signal.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import ctypes
import json
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from turnpath_hil.argtypes import non_negative_int, output_problem, port_number, positive_float, positive_int
from turnpath_hil.errors import TurnpathError
from turnpath_hil.nodes.common import install_stop_signals
from turnpath_hil.run_config import RunConfig
from turnpath_hil.sweep_tasks import (
    Mode,
    Result,
    Task,
    collect,
    exit_code,
    interrupted,
    json_line,
    junit_xml,
    pass_rates,
    progress_line,
    shard,
    table,
    tasks,
)
from turnpath_hil.text import printable

__all__ = ["RESULT_MARGIN_S", "WarmWorkers", "add_parser", "default_result_timeout", "run_sweep", "run_task"]

PROG = "turnpath-hil sweep"

#: [s] added to a run's own limits (start timeout + wall timeout) for a Dask run's result deadline.
RESULT_MARGIN_S = 30.0
#: [s] between two questions to the Dask scheduler about where the runs are.
PROBE_S = 1.0


def default_result_timeout() -> float:
    """[s] a Dask run's result may take from the moment the scheduler hands it to a worker: the
    longest a run can take by its own limits (:class:`RunConfig`'s start timeout and wall
    timeout, 330 s), plus :data:`RESULT_MARGIN_S`."""
    d = RunConfig()
    return d.start_timeout_s + d.wall_timeout_s + RESULT_MARGIN_S


# ---- one run (module level: a worker process or a Dask worker imports and calls it) ----------------


def run_task(
    task: Task,
    stop: threading.Event | None = None,
    on_ready: Callable[[str, str], None] | None = None,
) -> Result:
    """Load ``task``'s scenario and run it; a file that cannot be loaded (or run) is a
    :class:`Result` with ``error``, never an exception, so the sweep goes on."""
    from turnpath_hil.bus.convert import check_world_message
    from turnpath_hil.scenario import load_scenario

    t0 = time.monotonic()
    try:
        sc = load_scenario(task.path)
        check_world_message(sc)
        if task.mode == "in-process":
            from turnpath_hil.inprocess import simulate

            _import_pybullet_quietly()

            summary = simulate(sc, seed=task.seed)
        else:
            from turnpath_hil.launcher.drive import run_closed_loop

            cfg = RunConfig(controller=task.controller, seed=task.seed)
            summary, _ = run_closed_loop(sc, cfg, stop, on_ready)
    except (TurnpathError, ValueError, OSError) as exc:
        wall = time.monotonic() - t0
        return Result(task, error=printable(str(exc)), error_type=type(exc).__name__, wall_time_s=wall)
    return Result(task, summary=summary, wall_time_s=time.monotonic() - t0)


class WarmWorkers:
    """Process runs on kept stacks: each thread that calls it holds one
    :class:`~turnpath_hil.launcher.warm.WarmStack` (simulator, planner, controller) and runs task after
    task on it. A stack that cannot take the next scenario (other robots) is replaced by a new one,
    and so is one whose run ended badly (a part died, a wall timeout, a signal): the next run
    starts afresh. :meth:`close` stops every stack's processes."""

    def __init__(self, stop: threading.Event, controller: str = "internal") -> None:
        self.stop = stop
        self.controller = controller
        self._local = threading.local()
        self._lock = threading.Lock()
        self._stacks: list[Any] = []

    def __call__(self, task: Task, on_ready: Callable[[str, str], None] | None = None) -> Result:
        from turnpath_hil.bus.convert import check_world_message
        from turnpath_hil.launcher.warm import WarmStack
        from turnpath_hil.scenario import load_scenario

        t0 = time.monotonic()
        try:
            sc = load_scenario(task.path)
            check_world_message(sc)
            stack = getattr(self._local, "stack", None)
            if stack is not None and not stack.fits(sc):
                self._drop(stack)
                stack = None
            if stack is None:
                stack = WarmStack(RunConfig(controller=task.controller, seed=task.seed), self.stop)
                self._local.stack = stack
                with self._lock:
                    self._stacks.append(stack)
            summary = stack.run(sc, task.seed, on_ready)
            if not stack.healthy:
                self._drop(stack)
        except (TurnpathError, ValueError, OSError) as exc:
            wall = time.monotonic() - t0
            return Result(task, error=printable(str(exc)), error_type=type(exc).__name__, wall_time_s=wall)
        return Result(task, summary=summary, wall_time_s=time.monotonic() - t0)

    def _drop(self, stack: Any) -> None:
        stack.close()
        self._local.stack = None
        with self._lock:
            if stack in self._stacks:
                self._stacks.remove(stack)

    def close(self) -> None:
        """Stop every stack's processes, the stacks side by side (each within 2 s, so all are)."""
        with self._lock:
            stacks, self._stacks = self._stacks, []
        if len(stacks) <= 1:
            for stack in stacks:
                stack.close()
            return
        with cf.ThreadPoolExecutor(max_workers=len(stacks), thread_name_prefix="sweep-close") as pool:
            list(pool.map(lambda stack: stack.close(), stacks))


def _import_pybullet_quietly() -> None:
    """Import pybullet with file descriptor 1 pointed at stderr: its C code prints "pybullet build
    time ..." to stdout on import, which would break the JSON lines of ``--json``."""
    if "pybullet" in sys.modules:
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        import pybullet  # noqa: F401

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).fflush(None)  # C stdio may hold the line in its buffer
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _worker_init() -> None:
    """A pool worker: Ctrl-C is the parent's to handle (it cancels what has not started and
    terminates the workers), and the imports are paid here, once per worker, not per run."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _import_pybullet_quietly()


class _Stopped(BaseException):
    """A stop signal broke off work in the main thread (:func:`_stop_breaks_off`)."""


@contextlib.contextmanager
def _stop_breaks_off(stop: threading.Event) -> Iterator[None]:
    """For work in the main thread that never looks at the stop event (a serial ``--in-process``
    run: ``simulate()`` is a pure loop): a stop signal raises :class:`_Stopped` there, at its next
    Python instruction. The stop event is set as ever (by its reader thread); this adds only the
    break-off, for the length of the block."""

    def handler(_signum: int, _frame: Any) -> None:
        raise _Stopped

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if stop.is_set():  # came before the handlers
            raise _Stopped
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


# ---- where the runs go ------------------------------------------------------------------------------

Done = Callable[[Result], None]


def _serial(
    todo: Sequence[Task], stop: threading.Event, done: Done, announce: bool, warm: WarmWorkers | None
) -> None:
    for k, task in enumerate(todo, 1):
        if stop.is_set():
            return
        if announce:
            # Before run's own "waiting for external controller ...: connect to E, prefix 'P'" line.
            line = f"sweep: run {k}/{len(todo)}: {printable(task.file)} [seed {task.seed}]"
            print(line, file=sys.stderr, flush=True)
        if warm is not None:
            done(warm(task))
        elif task.mode == "in-process":
            try:
                with _stop_breaks_off(stop):
                    result = run_task(task)
            except _Stopped:
                stop.wait(2.0)  # set by the signal reader's thread, which may run after the break-off
                return  # listed as interrupted
            done(result)
        else:
            done(run_task(task, stop))


def _warm_threads(
    todo: Sequence[Task], jobs: int, warm: WarmWorkers, stop: threading.Event, done: Done
) -> None:
    """Process runs on ``jobs`` warm workers: a thread each, each keeping its stack between tasks."""
    with cf.ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="sweep-warm") as pool:
        _drain({pool.submit(warm, t): t for t in todo}, stop, done)


def _threads(todo: Sequence[Task], jobs: int, stop: threading.Event, done: Done) -> None:
    """Fresh process runs, ``jobs`` at a time: each has its own processes, port and prefix."""
    with cf.ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="sweep") as pool:
        _drain({pool.submit(run_task, t, stop): t for t in todo}, stop, done)


def _processes(todo: Sequence[Task], jobs: int, stop: threading.Event, done: Done) -> None:
    """simulate() in ``jobs`` worker processes (forked from a server that imported the planner once;
    pybullet imported once per worker), each taking run after run."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["turnpath_hil.inprocess", "turnpath_hil.commands.sweep"])
    try:
        with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init) as pool:
            _drain({pool.submit(run_task, t): t for t in todo}, stop, done, lambda: _terminate_workers(pool))
    finally:
        _stop_forkserver()


def _stop_forkserver() -> None:
    """End the forkserver and the resource tracker processes and wait for them. Left alone each
    ends only once it sees this process gone, so for a moment the sweep would leave processes
    behind; multiprocessing has no public call for this, and their private ``_stop`` (3.8 and
    later) closes each one's pipe and reaps it."""
    from multiprocessing import forkserver, resource_tracker

    helpers = (getattr(forkserver, "_forkserver", None), getattr(resource_tracker, "_resource_tracker", None))
    for helper in helpers:
        with contextlib.suppress(AttributeError, OSError, ChildProcessError):
            helper._stop()  # type: ignore[union-attr]


def _terminate_workers(pool: cf.ProcessPoolExecutor) -> None:
    """SIGTERM to every worker process of ``pool``: a ``simulate()`` under way cannot be asked to
    stop, and the pool would wait for it. ``terminate_workers`` from Python 3.14 on; before it,
    the pool's own table of its processes."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    procs = getattr(pool, "_processes", None) or {}
    for proc in list(procs.values()):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            proc.terminate()


def _lost(task: Task, exc: BaseException) -> Result:
    """A run whose worker died (a crashed pool process, a lost Dask worker): an error testcase."""
    return Result(
        task, error=printable(f"the worker running it failed: {exc!r}"), error_type=type(exc).__name__
    )


def _drain(
    futures: dict[cf.Future[Result], Task],
    stop: threading.Event,
    done: Done,
    on_stop: Callable[[], None] | None = None,
) -> None:
    """Hand each finished future's result to ``done`` until none is left. After a stop signal:
    cancel what has not started (threads of process runs end as ``interrupted`` by themselves),
    or, given ``on_stop``, call it instead (a process pool whose workers it terminates fails
    every future left: a future cancelled meanwhile made Python 3.11's pool hang); and report no
    worker failure then (the stop made it)."""
    pending = set(futures)
    stopped = False
    while pending:
        finished, pending = cf.wait(pending, timeout=0.1, return_when=cf.FIRST_COMPLETED)
        for fut in finished:
            if fut.cancelled():
                continue
            try:
                done(fut.result())
            except Exception as exc:  # the worker, not the run: the run's own errors are Results
                if not stopped:
                    done(_lost(futures[fut], exc))
        if stop.is_set() and not stopped:
            stopped = True
            if on_stop is not None:
                on_stop()
            else:
                for fut in pending:
                    fut.cancel()  # what has not started never will; what runs ends as interrupted


def _dask(
    todo: Sequence[Task], address: str, stop: threading.Event, done: Done, result_timeout_s: float
) -> None:
    """Each task a Dask task on the cluster at ``address``; results as they come (:func:`_watch`)."""
    client = _connect(address, stop)
    if client is None:  # a signal while connecting
        return
    with client:
        futures = client.map(run_task, list(todo), pure=False)
        _watch(client, dict(zip(futures, todo, strict=True)), stop, done, result_timeout_s)


def _connect(address: str, stop: threading.Event) -> Any:
    """``distributed.Client(address)``, made on a helper thread so that a signal during the
    connection (up to its 10 s timeout) ends the wait at once: None then, and the thread closes
    the client it may still get. The connection's own error is raised here."""
    from distributed import Client

    got: dict[str, Any] = {}
    lock = threading.Lock()
    ready = threading.Event()

    def connect() -> None:
        try:
            client = Client(address, timeout="10s", set_as_default=False)
        except Exception as exc:  # OSError, TimeoutError, a refused handshake: the caller's to say
            with lock:
                got["error"] = exc
                ready.set()
            return
        with lock:
            abandoned = got.get("abandoned", False)
            got["client"] = client
            ready.set()
        if abandoned:
            client.close()

    threading.Thread(target=connect, name="sweep-dask-connect", daemon=True).start()
    while not ready.wait(0.1):
        with lock:
            if stop.is_set() and not ready.is_set():
                got["abandoned"] = True
                return None
    if "error" in got:
        raise got["error"]
    return got["client"]


def _watch(client: Any, pending: dict[Any, Task], stop: threading.Event, done: Done, limit_s: float) -> None:
    """Report each Dask run as its result arrives, never blocking the main thread on one.

    ``Future.result()`` waits in the main thread for as long as the result takes, and sees no
    signal meanwhile; and a worker that advertises an address nobody can reach (a container or NAT
    mistake) computes its runs, but their results can never be fetched: the scheduler reports them
    finished and every fetch is retried for ever. So each finished run's fetch (:func:`_fetch`)
    is a coroutine on the client's event loop (``asyncio.run_coroutine_threadsafe``) that the main
    thread only looks at, every 0.1 s, between looks at the stop event. A run whose result has
    not come ``limit_s`` (``--result-timeout``) after it was first seen assigned to a worker (the
    scheduler is asked every :data:`PROBE_S`) or finished is given up: an error testcase naming
    the worker that runs it or holds its result. The sweep goes on with the others.
    """
    import asyncio

    loop = client.loop.asyncio_loop
    fetches: dict[Any, cf.Future[Any]] = {}  # a finished run's result on its way
    started: dict[str, float] = {}  # key -> when first seen on a worker (or finished)
    where: dict[str, str] = {}  # key -> the worker the scheduler names for it
    probe: cf.Future[dict[str, str]] | None = None
    next_probe = 0.0
    while pending and not stop.is_set():
        now = time.monotonic()
        if probe is None and now >= next_probe:
            probe = asyncio.run_coroutine_threadsafe(_whereabouts(client, [f.key for f in pending]), loop)
        if probe is not None and probe.done():
            with contextlib.suppress(Exception):  # a scheduler that does not answer: asked again later
                where.update(probe.result())
            for key in where:
                started.setdefault(key, now)
            probe, next_probe = None, now + PROBE_S
        for fut, task in list(pending.items()):
            if fut.done() and fut.status != "finished":  # it raised, or the cluster lost it
                del pending[fut]
                done(_lost(task, _failure(fut)))
                continue
            if fut.done():
                started.setdefault(fut.key, now)
                if fut not in fetches:
                    fetches[fut] = asyncio.run_coroutine_threadsafe(_fetch(client, fut.key), loop)
            fetch = fetches.get(fut)
            if fetch is not None and fetch.done():
                try:
                    result = fetch.result()
                except _NotFetched:
                    del fetches[fut]  # asked again on the next look, until its deadline
                except Exception as exc:
                    del pending[fut]
                    done(_lost(task, exc))
                else:
                    del pending[fut]
                    done(result)
            elif fut.key in started and now - started[fut.key] > limit_s:
                del pending[fut]
                if fetch is not None:
                    fetch.cancel()
                done(_overdue(task, limit_s, fut.done(), where.get(fut.key)))
        stop.wait(0.1)
    if probe is not None:
        probe.cancel()
    for fetch in fetches.values():
        fetch.cancel()


class _NotFetched(Exception):
    """The scheduler could not get a finished run's result from the worker holding it."""


async def _fetch(client: Any, key: str) -> Any:
    """A finished run's result, through the scheduler's ``gather`` for this key alone.

    Not ``Client.gather``: it batches the keys asked for at about the same time (and those
    queued behind its five concurrent requests) into one request, so one result that cannot be
    fetched held back the others with it, and it retries a failed one for ever."""
    response = await client.scheduler.gather(keys=[key])
    if response.get("status") != "OK" or key not in response.get("data", {}):
        raise _NotFetched(key)
    return response["data"][key]


def _failure(fut: Any) -> BaseException:
    """Why a Dask future that did not finish ended (its exception; KilledWorker for a lost run)."""
    try:
        return fut.exception(timeout=1.0) or RuntimeError(f"dask task {fut.status}")
    except BaseException as exc:  # cancelled, or no answer in time
        return exc


async def _whereabouts(client: Any, keys: list[str]) -> dict[str, str]:
    """For each of ``keys`` that the scheduler knows a worker for: the worker holding its result,
    else the one it is assigned to."""
    wanted = set(keys)
    out: dict[str, str] = {}
    for worker, assigned in (await client.scheduler.processing(workers=None)).items():
        for key in assigned:
            if key in wanted:
                out[key] = str(worker)
    for key, holders in (await client.scheduler.who_has(keys=keys)).items():
        if holders:
            out[key] = ", ".join(map(str, holders))
    return out


def _overdue(task: Task, limit_s: float, finished: bool, worker: str | None) -> Result:
    """A Dask run given up at its result deadline: an error testcase naming the worker."""
    if finished:
        what = f"finished on worker {worker or '(none named)'}, but its result could not be fetched"
    elif worker is not None:
        what = f"not finished on worker {worker}"
    else:
        what = "not finished, and the scheduler names no worker for it"
    return Result(
        task,
        error=printable(f"{what} within the result timeout of {limit_s:g} s (--result-timeout)"),
        error_type="ResultTimeout",
        wall_time_s=limit_s,
    )


# ---- the command ------------------------------------------------------------------------------------


#: Most seeds one ``--seeds`` may name (a range expands to one run per seed and scenario).
MAX_SEEDS = 100_000


def seed_list(text: str) -> list[int]:
    """``--seeds 0,1,2``, ``--seeds 0-99`` or both (``0-9,20``): seeds as the simulator's
    ``--seed`` takes them (integers >= 0); a range ``A-B`` holds A to B, both included.

    >>> seed_list("0-3,7")
    [0, 1, 2, 3, 7]
    """
    parts = [p.strip() for p in text.split(",")]
    if not parts or any(not p for p in parts):
        raise argparse.ArgumentTypeError(f"expected comma-separated integers (e.g. 0,1,2), got {text!r}")
    seeds: list[int] = []
    for part in parts:
        low, dash, high = part.partition("-")
        if not dash or not low.strip():  # a plain seed ("-2" is a negative one: refused as such)
            seeds.append(non_negative_int(part))
            continue
        a, b = non_negative_int(low.strip()), non_negative_int(high.strip())
        if b < a:
            raise argparse.ArgumentTypeError(f"range {part!r} ends before it begins (use A-B with A <= B)")
        if len(seeds) + (b - a + 1) > MAX_SEEDS:
            raise argparse.ArgumentTypeError(f"more than {MAX_SEEDS} seeds in {text!r}")
        seeds.extend(range(a, b + 1))
    if len(seeds) > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"more than {MAX_SEEDS} seeds in {text!r}")
    twice = next((x for k, x in enumerate(seeds) if x in seeds[:k]), None)
    if twice is not None:
        raise argparse.ArgumentTypeError(f"seed {twice} is named twice in {text!r} (use --repeat)")
    return seeds


def shard_spec(text: str) -> tuple[int, int]:
    """``--shard I/N``: this is shard I (1-based) of N; each part an argtypes positive integer."""
    parts = text.split("/")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected I/N (e.g. 1/4), got {text!r}")
    index, count = (positive_int(p.strip()) for p in parts)
    if index > count:
        raise argparse.ArgumentTypeError(f"needs I <= N, got {text!r}")
    return index, count


_DASK_ADDRESS = re.compile(r"(?:(tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([^:/]+)")


def dask_address(text: str) -> str:
    """``--dask tcp://HOST:PORT`` (or ``HOST:PORT``, or ``tls://``...): the scheduler's address."""
    m = _DASK_ADDRESS.fullmatch(text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected a scheduler address like tcp://HOST:8786, got {text!r}")
    port_number(m.group(3))  # a one-line error for a port that is not one
    return text if m.group(1) else f"tcp://{text}"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sweep`` on the ``turnpath-hil`` sub-command parser."""
    p = subparsers.add_parser(
        "sweep",
        help="run every scenario of files and directories; table, JSON lines, JUnit XML",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    p.add_argument(
        "paths",
        nargs="+",
        metavar="SCENARIO_OR_DIR",
        help="scenario files and directories, or bundled names (paper/fig9a, paper)",
    )
    p.add_argument("--jobs", type=positive_int, default=1, help="runs at a time (default 1)")
    p.add_argument("--json", action="store_true", help="one JSON line per run on stdout instead of the table")
    p.add_argument("--junit", type=Path, metavar="FILE", help="write JUnit XML (one testcase per run)")
    p.add_argument(
        "--shard",
        type=shard_spec,
        metavar="I/N",
        help="run only shard I (1..N) of N: file k goes to k mod N + 1",
    )
    p.add_argument(
        "--repeat", type=positive_int, default=1, metavar="K", help="run each scenario and seed K times"
    )
    p.add_argument(
        "--seeds",
        type=seed_list,
        default=[0],
        metavar="S1,S2,...",
        help="seeds of the scenarios' random disturbances: a list, a range A-B or both (0-9,20; default 0);"
        " with several runs of a scenario its pass rate and 95 %% Wilson interval are reported",
    )
    p.add_argument(
        "--in-process", action="store_true", help="simulate() in this machine's processes, no network"
    )
    p.add_argument(
        "--fresh",
        action="store_true",
        help="each process run a fresh `turnpath-hil run` (start-up per run) instead of warm workers",
    )
    p.add_argument(
        "--controller",
        choices=("internal", "external"),
        default="internal",
        help="external: leave every robot's controller of each run to outside code, as run --controller"
        " external (announced on stderr; one run at a time)",
    )
    p.add_argument(
        "--dask", type=dask_address, metavar="ADDRESS", help="send the runs to the Dask scheduler at ADDRESS"
    )
    p.add_argument(
        "--result-timeout",
        type=positive_float,
        default=None,
        metavar="S",
        help="with --dask: give a run up as an error when its result has not come S seconds after a worker"
        f" took it (default {default_result_timeout():g}: a run's start and wall timeouts plus"
        f" {RESULT_MARGIN_S:g})",
    )
    p.set_defaults(handler=run_sweep)
    return p


def _fail(message: str) -> int:
    print(f"{PROG}: {printable(message)}", file=sys.stderr)
    return 2


def _check_flags(args: argparse.Namespace) -> str | None:
    if args.controller == "external":
        if args.in_process:
            return "--controller external: needs process runs, not --in-process"
        if args.dask:
            return "--controller external: runs here, not with --dask"
        if args.jobs != 1:
            return f"--controller external: one run at a time, got --jobs {args.jobs}"
    if args.fresh and args.in_process:
        return "--fresh: for process runs, not --in-process"
    if args.result_timeout is not None and not args.dask:
        return "--result-timeout: for --dask runs only"
    problem = output_problem(args.junit) if args.junit is not None else None
    if problem:
        return f"--junit {args.junit}: {problem}"
    return None


def run_sweep(args: argparse.Namespace) -> int:
    """``turnpath-hil sweep``: 0 when every run passed, 1 when one did not, 2 bad flags, 130 a signal."""
    problem = _check_flags(args)
    if problem:
        return _fail(problem)
    files = collect(args.paths)
    if not files:
        return _fail(f"no scenario files (*.yaml, *.yml) in {' '.join(map(str, args.paths))}")
    if args.shard is not None:
        files = shard(files, *args.shard)
    mode: Mode = "in-process" if args.in_process else "process"
    todo = tasks(files, args.seeds, args.repeat, mode, args.controller)
    if args.dask:
        try:
            import distributed  # noqa: F401
        except ImportError:
            return _fail("--dask: needs the dask extra (pip install 'turnpath-hil[dask]')")
    results: dict[Task, Result] = {}
    show = sys.stderr.isatty() and args.controller == "internal"
    t0 = time.monotonic()

    def done(result: Result) -> None:
        results[result.task] = result
        if show:
            bad = sum(not r.passed for r in results.values())
            sys.stderr.write("\r" + progress_line(len(results), len(todo), bad, time.monotonic() - t0))
            sys.stderr.flush()

    with install_stop_signals() as stop:  # SIGINT/SIGTERM: the report of what there is, exit 130
        # Process runs here go to warm workers unless --fresh (Dask runs are fresh on their workers).
        local = not (args.in_process or args.fresh or args.dask)
        warm = WarmWorkers(stop, args.controller) if local else None
        try:
            if args.dask:
                limit = args.result_timeout if args.result_timeout is not None else default_result_timeout()
                _dask(todo, args.dask, stop, done, limit)
            elif args.jobs == 1 or len(todo) == 1:
                _serial(todo, stop, done, args.controller == "external", warm)
            elif args.in_process:
                _processes(todo, args.jobs, stop, done)
            elif warm is not None:
                _warm_threads(todo, args.jobs, warm, stop, done)
            else:
                _threads(todo, args.jobs, stop, done)
        except Exception as exc:
            if not args.dask:
                raise
            # the scheduler cannot be reached, refuses the client, or the cluster went away
            return _fail(f"--dask {args.dask}: {type(exc).__name__}: {exc}")
        finally:
            if warm is not None:
                warm.close()
        stopped = stop.is_set()

    wall = time.monotonic() - t0
    if show:
        sys.stderr.write("\r" + " " * 78 + "\r")
    # After a signal, the runs that never reported back are listed as interrupted.
    ordered = [results[t] if t in results else interrupted(t) for t in todo if t in results or stopped]
    if args.json:
        rates = {rate.file: rate for rate in pass_rates(ordered)}
        several = any(rate.runs > 1 for rate in rates.values())
        for r in ordered:
            print(json.dumps(json_line(r, rates[r.task.file] if several else None), allow_nan=False))
    else:
        if args.shard is not None and not todo:
            print(f"shard {args.shard[0]}/{args.shard[1]} is empty", file=sys.stderr)
        print(table(ordered, wall))
    if args.junit is not None:
        try:
            args.junit.write_text(junit_xml(ordered, wall), encoding="utf-8")
        except OSError as exc:
            print(f"{PROG}: --junit {printable(str(args.junit))}: {exc}", file=sys.stderr)
            return 1
    if stopped or any(r.outcome == "interrupted" for r in ordered):
        return 130
    return exit_code(ordered)
