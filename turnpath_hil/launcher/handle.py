"""A ``turnpath-hil run`` in the background of this process: :func:`launch` and its handle,
:class:`Launch` (docs/api.md, "Launch the processes").

The run itself is :func:`turnpath_hil.launcher.drive.run_closed_loop` on a thread of its own; the
handle says where an outside part connects (``endpoint``, ``prefix``) once a plain client can,
and hands back the :class:`~turnpath_hil.verdict.RunSummary`. Its one way in is ``with``:
entering starts the run and waits until it is ready (or ended), leaving stops every child.
"""

from __future__ import annotations

import enum
import os
import threading
from typing import Any

from turnpath_hil.bus import Keys
from turnpath_hil.bus.convert import check_world_message
from turnpath_hil.bus.keys import DEFAULT_ROBOT
from turnpath_hil.errors import NodeError
from turnpath_hil.launcher.drive import run_closed_loop
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario, load_scenario
from turnpath_hil.verdict import RunSummary

__all__ = ["READY_MARGIN_S", "Launch", "RunState", "launch"]

#: Wall seconds past ``start_timeout_s`` that entering a :class:`Launch` waits for it to be ready.
READY_MARGIN_S = 30.0


class RunState(enum.Enum):
    """Where a :class:`Launch` is: not started, starting, ready (endpoint and prefix usable), ended."""

    NEW = "new"
    STARTING = "starting"
    READY = "ready"
    ENDED = "ended"


class Launch:
    """A ``turnpath-hil run`` in the background of this process; :func:`launch` returns it.

    ``with launch(...) as run:`` starts it and waits until :attr:`state` is READY (or ENDED: the
    run ended before a client could connect, then ``endpoint`` is ``""`` and :meth:`wait` says
    why); leaving the ``with`` stops every child. :meth:`start` and :meth:`close` are the same two
    steps for a caller that cannot use ``with`` (the pytest fixture). ``endpoint`` and ``prefix``
    are set once a plain client can connect; ``keys(robot)`` gives a robot's key names;
    :meth:`wait` returns the :class:`RunSummary`; :meth:`stop` ends the run early (outcome
    ``interrupted``).
    """

    def __init__(self, scenario: Scenario, config: RunConfig) -> None:
        self.scenario = scenario
        self.config = config
        self.endpoint = ""
        self.prefix = ""
        self._state = RunState.NEW
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._summary: RunSummary | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="turnpath-run", daemon=True)

    @property
    def state(self) -> RunState:
        return self._state

    def _enter(self, state: RunState) -> None:
        with self._changed:
            if self._state is not RunState.ENDED:
                self._state = state
            self._changed.notify_all()

    def _on_ready(self, endpoint: str, prefix: str) -> None:
        self.endpoint, self.prefix = endpoint, prefix
        self._enter(RunState.READY)

    def _run(self) -> None:
        try:
            self._summary, _ = run_closed_loop(self.scenario, self.config, self._stop, self._on_ready)
        except BaseException as exc:  # handed to wait()
            self._error = exc
        finally:
            self._enter(RunState.ENDED)

    def start(self) -> Launch:
        """Start the run's thread (once); returns at once."""
        with self._changed:
            if self._state is not RunState.NEW:
                return self
            self._state = RunState.STARTING
        self._thread.start()
        return self

    def ready(self, timeout: float | None = None) -> bool:
        """True once the endpoint and prefix are usable (False on a timeout, an early end, or a
        run not started)."""
        with self._changed:
            if self._state is RunState.NEW:
                return False
            self._changed.wait_for(lambda: self._state in (RunState.READY, RunState.ENDED), timeout)
        return bool(self.endpoint)

    def keys(self, robot: str = DEFAULT_ROBOT) -> Keys:
        if not self.ready(self.config.start_timeout_s):
            raise NodeError("the run never became ready")
        return Keys(self.prefix, robot)

    def wait(self, timeout: float | None = None) -> RunSummary:
        """The summary once the run ended; ``TimeoutError`` if it has not within ``timeout``,
        :class:`~turnpath_hil.errors.NodeError` for a run never started (enter its ``with``)."""
        with self._changed:
            if self._state is RunState.NEW:
                raise NodeError("the run was never started: use `with launch(...) as run:`")
            ended = self._changed.wait_for(lambda: self._state is RunState.ENDED, timeout)
        if not ended:
            raise TimeoutError(f"the run did not end within {timeout} s")
        self._thread.join()
        if self._error is not None:
            raise self._error
        assert self._summary is not None
        return self._summary

    def stop(self) -> RunSummary:
        """End the run now (every child stopped within 2 s) and return its summary."""
        self._stop.set()
        return self.wait(30.0)

    def close(self) -> None:
        """Stop the run if it is still going (idempotent)."""
        if self._state in (RunState.STARTING, RunState.READY):
            self.stop()

    def __enter__(self) -> Launch:
        self.start()
        self.ready(self.config.start_timeout_s + READY_MARGIN_S)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def launch(scenario: Scenario | str | os.PathLike[str], **options: Any) -> Launch:
    """The processes of ``turnpath-hil run`` in the background: ``with launch(sc, controller="external")
    as run: ...; run.wait()``. ``options`` are :class:`RunConfig` fields, validated here; the run
    starts as the ``with`` is entered, and every child is stopped on every way out of it."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    check_world_message(sc)  # the simulator serves it on the bus: refused here, in one line
    return Launch(sc, RunConfig(**options))
