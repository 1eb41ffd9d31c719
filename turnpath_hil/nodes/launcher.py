"""The main job: ``turnpath-hil run SCENARIO`` starts simulator, planner and controller as OS
processes on a private loopback Zenoh network, sends the goal, and judges the run from the
simulator's ground truth (:mod:`turnpath_hil.verdict`). Lockstep by default.

The handshake, in order (docs/protocol.md, "Under run"):

1. The simulator listens on ``tcp/127.0.0.1:0`` (the OS picks a free port, so no other process
   can take it between choosing and binding), starts paused, and writes the endpoint it got to a
   pipe the launcher reads. A run uses a key prefix of its own (``turnpath-<8 hex>``). It also
   listens on a unix socket whose path the launcher chose (:class:`~turnpath_hil.nodes.children.SimStart`),
   so the planner(s) and controller(s) start right away and connect there once it listens.
2. The launcher opens a plain Zenoh client session to the simulator; only then does it print the
   TCP endpoint for outside parts.
3. It waits for every liveliness token (sim, planner, each robot's controller) within
   ``--start-timeout``; a child that exits meanwhile ends the run at once with its last log lines.
4. It sends each robot's goal while the simulator is still paused, waits for the path, and for
   each controller to say (ControllerStatus ``path_seq``) that it holds it (an outside controller
   that publishes no status gets ``path_grace_s`` of wall time); then it resumes the simulator.
   So no tick passes while a goal, a plan or its delivery is in flight: runs repeat bit for bit.
5. It judges every robot from ground truth until each has a verdict, pauses the simulator, and
   stops every child (SIGTERM, then SIGKILL; the children also die with the launcher).

Where each part lives: :mod:`turnpath_hil.run_config` (the options, pure),
:mod:`turnpath_hil.nodes.children` (processes), :mod:`turnpath_hil.nodes.monitor` (what the
launcher watches), :mod:`turnpath_hil.nodes.stack` (steps 1-3 as :class:`Stack`, steps 4-5 as
:func:`drive_scenario`), this module (the two in a row, and the :func:`launch` handle), and
:mod:`turnpath_hil.commands.run` (the command line).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from turnpath_hil.bus import Keys
from turnpath_hil.bus.convert import check_world_message
from turnpath_hil.bus.keys import DEFAULT_ROBOT
from turnpath_hil.errors import NodeError
from turnpath_hil.nodes.children import SimStart
from turnpath_hil.nodes.monitor import Monitor
from turnpath_hil.nodes.stack import ScenarioRun, Stack, drive_scenario, start_stack
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.verdict import RobotSummary, RunSummary

__all__ = [
    "Launch",
    "RobotSummary",
    "RunConfig",
    "RunSummary",
    "Stack",
    "drive_scenario",
    "launch",
    "run_closed_loop",
    "start_stack",
]

_COMMAND = {"add_parser", "config_from_args", "run_run"}  # turnpath_hil.commands.run, imported when used


def __getattr__(name: str) -> Any:
    if name in _COMMAND:
        from turnpath_hil.commands import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def run_closed_loop(
    sc: Scenario,
    cfg: RunConfig,
    stop: threading.Event | None = None,
    on_ready: Callable[[str, str], None] | None = None,
    sim_start: SimStart | None = None,
) -> tuple[RunSummary, list[Monitor]]:
    """Start the parts, drive every robot to its goal, judge it, stop every child.

    Never raises for what happens to the run (a part that does not come up, dies, or a signal):
    those end as outcome ``failed``/``interrupted`` in the summary. Returns the summary and the
    per-robot records. ``sim_start``: our simulator, started ahead for ``sc.source`` (the command
    line does, before its heavy imports); the run takes it over, and its wall time counts from it.
    """
    t_wall = sim_start.t_start if sim_start is not None else time.monotonic()
    stack = Stack(sc, cfg, stop, on_ready, t_start=t_wall, sim_start=sim_start)
    try:
        run = ScenarioRun(stack, sc)  # a missing goal raises here, before any other process starts
    except BaseException:
        stack.close()
        raise
    with stack:
        try:
            stack.start()
        except NodeError as exc:  # RunEnded, Interrupted, a part that failed
            run.end_early(exc)
        else:
            run.run(t_wall)
        if not run.ended_wall:
            run.ended_wall = time.monotonic()
        stack.end(run.outcome, run.reason, run.missed_deadlines)
        # The children stop here (leaving the with), before the summary is computed.
    return run.summary(time.monotonic() - t_wall), stack.monitors


# ---- the library handle -----------------------------------------------------------------------------


class Launch:
    """A ``turnpath-hil run`` in the background of this process: :func:`launch` returns it.

    ``endpoint`` and ``prefix`` are set (and :meth:`ready` returns) once a plain client can
    connect; ``keys(robot)`` gives a robot's key names; :meth:`wait` returns the
    :class:`RunSummary`; :meth:`stop` ends the run early (outcome ``interrupted``).
    """

    def __init__(self, scenario: Scenario, config: RunConfig) -> None:
        self.scenario = scenario
        self.config = config
        self.endpoint = ""
        self.prefix = ""
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._summary: RunSummary | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="turnpath-run", daemon=True)

    def _on_ready(self, endpoint: str, prefix: str) -> None:
        self.endpoint, self.prefix = endpoint, prefix
        self._ready.set()

    def _run(self) -> None:
        try:
            self._summary, _ = run_closed_loop(self.scenario, self.config, self._stop, self._on_ready)
        except BaseException as exc:  # handed to wait()
            self._error = exc
        finally:
            self._ready.set()

    def start(self) -> Launch:
        self._thread.start()
        return self

    def ready(self, timeout: float | None = None) -> bool:
        """True once the endpoint and prefix are usable (False on a timeout or an early end)."""
        return self._ready.wait(timeout) and bool(self.endpoint)

    def keys(self, robot: str = DEFAULT_ROBOT) -> Keys:
        if not self.ready(self.config.start_timeout_s):
            raise NodeError("the run never became ready")
        return Keys(self.prefix, robot)

    def wait(self, timeout: float | None = None) -> RunSummary:
        """The summary once the run ended; ``TimeoutError`` if it has not within ``timeout``."""
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError(f"the run did not end within {timeout} s")
        if self._error is not None:
            raise self._error
        assert self._summary is not None
        return self._summary

    def stop(self) -> RunSummary:
        """End the run now (every child stopped within 2 s) and return its summary."""
        self._stop.set()
        return self.wait(30.0)

    def __enter__(self) -> Launch:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._thread.is_alive():
            self.stop()


@contextmanager
def launch(scenario: Scenario | str | os.PathLike[str], **options: Any) -> Iterator[Launch]:
    """The processes of ``turnpath-hil run`` in the background: ``with launch(sc, controller="external")
    as run: ...; run.wait()``. ``options`` are :class:`RunConfig` fields; every child is stopped on
    every way out of the ``with``."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    check_world_message(sc)  # the simulator serves it on the bus: refused here, in one line
    handle = Launch(sc, RunConfig(**options)).start()
    try:
        handle.ready(RunConfig(**options).start_timeout_s + 30.0)
        yield handle
    finally:
        if handle._thread.is_alive():
            handle.stop()
