"""A warm worker: the processes of ``turnpath-hil run`` started once and driven through scenario
after scenario (``turnpath-hil sweep``'s default for process runs, docs/sweeps.md).

:class:`WarmStack` starts simulator, planner and controller exactly as ``run`` does for its first
scenario (:class:`~turnpath_hil.launcher.stack.Stack`: the same children, handshake and checks) and
keeps them. For every next scenario, with the simulator paused, it calls the simulator's ``load`` with
the file and the run's seed (a new PyBullet client built as a fresh simulator builds it, the noise
generator reseeded, tick 0) and goes through steps 3-5 of the handshake again on the same
endpoint and prefix, with a goal ``seq`` one higher than the last run's. The planner and the
controller forget the last run on its ``RunEnd`` (docs/protocol.md, "Under sweep"). So every
run gives the summary and ``truth_sha256`` of a fresh ``run`` of the same file and seed, but
pays the start-up once.

A stack serves scenarios with the robots it was started with (:meth:`WarmStack.fits`); a run that
ended badly (a part died, no verdict in the wall timeout, a signal) leaves it not
:attr:`~WarmStack.healthy`, to be closed and replaced.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import replace

from turnpath_hil.bus import decode, encode
from turnpath_hil.bus.messages import LoadRequest, ServiceReply, SimStatus
from turnpath_hil.errors import MessageError, NodeError, RunEnded
from turnpath_hil.launcher.drive import ScenarioRun
from turnpath_hil.launcher.stack import Stack
from turnpath_hil.nodes.common import ServiceError, call_service
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario
from turnpath_hil.verdict import RunSummary

__all__ = ["WarmStack"]

log = logging.getLogger(__name__)

LOAD_TIMEOUT_S = 30.0  # [wall s] for the simulator to build the next scenario


def _robots_key(sc: Scenario) -> tuple[object, ...]:
    """What a stack must share with a scenario to run it: the robots' names and models."""
    return tuple((r.name, r.model) for r in sc.robots)


class WarmStack:
    """Simulator, planner and controller processes kept from run to run (see the module).

    ``config`` is the :class:`RunConfig` of every run (its ``seed`` is replaced by each run's);
    only our own simulator and planner are supported (``sim`` and ``planner`` internal), with our
    controller or an outside one (``controller="external"``). ``stop`` ends the current run as
    ``interrupted`` and leaves the stack unhealthy. Use :meth:`close` (or ``with``) to stop the
    processes."""

    def __init__(self, config: RunConfig, stop: threading.Event | None = None) -> None:
        if config.sim != "internal" or config.planner != "internal":
            raise ValueError("a warm stack runs our own simulator and planner")
        if config.record is not None or config.view_port is not None:
            raise ValueError("a warm stack does not record or serve a viewer")
        self.config = config
        self.stop = stop if stop is not None else threading.Event()
        self.healthy = True
        self.runs = 0  # runs driven on this stack; the k-th sends goal seq k
        self._stack: Stack | None = None
        self._key: tuple[object, ...] | None = None

    @property
    def endpoint(self) -> str:
        return self._stack.endpoint if self._stack is not None else ""

    @property
    def prefix(self) -> str:
        return self._stack.prefix if self._stack is not None else ""

    # -- what it can run ---------------------------------------------------------------------
    def fits(self, sc: Scenario) -> bool:
        """True when this stack can run ``sc``: anything before it started, then a scenario with the
        same robots (names and models)."""
        return self._key is None or self._key == _robots_key(sc)

    def pids(self) -> dict[str, int | None]:
        """The child processes by role, None for one that exited (empty when none is running)."""
        children = self._stack.children if self._stack is not None else None
        if children is None:
            return {}
        return {name: p.pid if p.poll() is None else None for name, p in children.procs.items()}

    # -- one run -----------------------------------------------------------------------------
    def run(
        self, sc: Scenario, seed: int = 0, on_ready: Callable[[str, str], None] | None = None
    ) -> RunSummary:
        """Run ``sc`` with encoder seed ``seed`` on the kept processes (starting them for the first
        run) and return its summary. Like ``run_closed_loop`` it never raises for what happens to
        the run: a part that dies, a timeout or a signal end as the summary's outcome (and leave the
        stack unhealthy). ``ValueError`` for a scenario that does not :meth:`fits` or has no file,
        :class:`~turnpath_hil.errors.TurnpathError` for one without a goal."""
        if not self.healthy:
            raise NodeError("this warm stack is broken: close it and start another")
        if not self.fits(sc):
            raise ValueError(f"{sc.source}: other robots than this warm stack runs")
        if sc.source is None:
            raise ValueError(f"scenario {sc.name!r}: a warm stack loads scenario files, this one has none")
        t0 = time.monotonic()
        baseline = 0  # the simulator's missed-deadline counter before this run (it runs on across loads)
        stack = self._stack
        if stack is None:
            stack = Stack(sc, replace(self.config, seed=seed), self.stop, on_ready, t_start=t0)
            run = ScenarioRun(stack, sc, self.runs + 1)  # a missing goal raises here, before any start
            self._stack, self._key = stack, _robots_key(sc)
            begin: Callable[[], object] = stack.start
        else:
            run = ScenarioRun(stack, sc, self.runs + 1)

            def begin() -> None:
                nonlocal baseline
                self._load(stack, sc, seed)
                baseline = self._missed_deadlines(stack)
                stack.announce(on_ready)

        self.runs += 1
        try:
            begin()
        except NodeError as exc:  # Interrupted, a part that failed
            run.end_early(exc)
        else:
            run.run(t0)
            run.missed_deadlines = max(run.missed_deadlines - baseline, 0)
        if (
            run.ended is not None or stack.lost
        ):  # ended early, or went on without a part: start afresh next time
            self.healthy = False
        self._pause(stack)
        run.publish_end()
        return run.summary(time.monotonic() - t0)

    def _call(self, stack: Stack, name: str, payload: bytes | None, timeout_s: float) -> bytes:
        if stack.session is None:
            raise RunEnded("failed", "the stack is not started")
        try:
            raw = call_service(stack.session, stack.base.sim_service(name), payload, timeout_s=timeout_s)
        except ServiceError as exc:
            raise RunEnded("failed", f"the simulator's {name} service failed: {exc}") from None
        if raw is None:
            raise RunEnded("failed", f"the simulator did not answer the {name} service")
        return raw

    def _load(self, stack: Stack, sc: Scenario, seed: int) -> None:
        """The next scenario into the paused simulator (the last run paused it)."""
        assert sc.source is not None
        request = encode(LoadRequest(os.path.abspath(sc.source), seed))
        try:
            reply = decode(ServiceReply, self._call(stack, "load", request, LOAD_TIMEOUT_S))
        except MessageError as exc:
            raise RunEnded("failed", f"the simulator's load reply: {exc}") from None
        if not reply.ok:
            raise RunEnded("failed", f"the simulator refused to load {sc.source}: {reply.error}")

    def _missed_deadlines(self, stack: Stack) -> int:
        try:
            status = decode(SimStatus, self._call(stack, "status", None, 5.0))
        except MessageError as exc:
            raise RunEnded("failed", f"the simulator's status reply: {exc}") from None
        return int(status.counters.get("missed_deadlines", 0))

    def _pause(self, stack: Stack) -> None:
        """The clock stopped for the next run (the drive pauses it too when it got its verdicts)."""
        if stack.session is None or not self.healthy:
            return
        try:
            self._call(stack, "pause", None, 2.0)
        except RunEnded as exc:
            log.warning("%s", exc.reason)
            self.healthy = False

    # -- the end -----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop every child (SIGTERM, then SIGKILL) and close the session (idempotent)."""
        stack, self._stack = self._stack, None
        self.healthy = False
        if stack is not None:
            stack.close()

    def __enter__(self) -> WarmStack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
