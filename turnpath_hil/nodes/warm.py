"""A warm worker: the processes of ``turnpath-hil run`` started once and driven through scenario
after scenario (``turnpath-hil sweep``'s default for process runs, docs/sweeps.md).

:class:`WarmStack` starts simulator, planner and controller exactly as ``run`` does for its first
scenario (the same children, handshake and checks: :mod:`turnpath_hil.nodes.launcher`) and keeps
them. For every next scenario, with the simulator paused, it calls the simulator's ``load`` with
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
import secrets
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

import zenoh

from turnpath_hil.bus import Keys, decode, encode
from turnpath_hil.bus.messages import LoadRequest, RunEnd, ServiceReply, SimStatus
from turnpath_hil.errors import Interrupted, MessageError, NodeError, TurnpathError
from turnpath_hil.nodes import launcher as _launch
from turnpath_hil.nodes.common import ServiceError, call_service, declare_publisher
from turnpath_hil.nodes.launcher import RunConfig
from turnpath_hil.scenario import Scenario
from turnpath_hil.verdict import RunSummary

__all__ = ["WarmStack"]

log = logging.getLogger(__name__)

LOAD_TIMEOUT_S = 30.0  # [wall s] for the simulator to build the next scenario


def _robots_of(sc: Scenario, cfg: RunConfig, base: Keys) -> list[_launch._Robot]:
    """The robots of a run as ``run_closed_loop`` makes them: keys, goal, whose controller is outside."""
    specs = sc.robots if len(sc.robots) > 1 else ()
    keys = [base.for_robot(r.name) for r in specs] or [base]
    goals = [r.goal for r in specs] or [cfg.goal if cfg.goal is not None else sc.goal]
    robots = []
    for k, goal in zip(keys, goals, strict=True):
        if goal is None:
            raise TurnpathError(f"{sc.source}: goal: no goal for robot {k.robot!r}")
        external = cfg.controller == "external" or k.robot in cfg.external_controllers
        robots.append(_launch._Robot(k, (float(goal[0]), float(goal[1])), external))
    return robots


def _robots_key(sc: Scenario) -> tuple[object, ...]:
    """What a stack must share with a scenario to run it: the robots' names (several) and models."""
    if len(sc.robots) > 1:
        return tuple((r.name, r.model) for r in sc.robots)
    return (None, sc.robots[0].model if sc.robots else sc.robot)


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
        self.runs = 0  # runs started on this stack; the k-th sends goal seq k
        self.endpoint = ""
        self.prefix = config.prefix or f"turnpath-{secrets.token_hex(4)}"
        self._base = Keys(self.prefix, config.robot)
        self._key: tuple[object, ...] | None = None
        self._exit = ExitStack()
        self._children: _launch.Children | None = None
        self._session: zenoh.Session | None = None

    # -- what it can run ---------------------------------------------------------------------
    def fits(self, sc: Scenario) -> bool:
        """True when this stack can run ``sc``: anything before it started, then a scenario with the
        same robots (names when there are several, and models)."""
        return self._key is None or self._key == _robots_key(sc)

    def pids(self) -> dict[str, int | None]:
        """The child processes by role (empty before the start and after :meth:`close`)."""
        if self._children is None:
            return {}
        return {name: p.pid if p.poll() is None else None for name, p in self._children.procs.items()}

    # -- one run -----------------------------------------------------------------------------
    def run(
        self, sc: Scenario, seed: int = 0, on_ready: Callable[[str, str], None] | None = None
    ) -> RunSummary:
        """Run ``sc`` with encoder seed ``seed`` on the kept processes (starting them for the first
        run) and return its summary. Like ``run_closed_loop`` it never raises for what happens to
        the run: a part that dies, a timeout or a signal end as the summary's outcome (and leave the
        stack unhealthy). ``ValueError`` for a scenario that does not :meth:`fits`."""
        if not self.healthy:
            raise NodeError("this warm stack is broken: close it and start another")
        if not self.fits(sc):
            raise ValueError(f"{sc.source}: other robots than this warm stack runs")
        if sc.source is None:
            raise ValueError(f"scenario {sc.name!r}: a warm stack loads scenario files, this one has none")
        cfg = replace(self.config, seed=seed)
        t_wall = time.monotonic()
        robots = _robots_of(sc, cfg, self._base)
        state = _launch._State(on_ready=on_ready)
        changed = threading.Event()
        self.runs += 1
        try:
            with ExitStack() as run_stack:
                if self._session is None:
                    self._start(sc, cfg, robots, state, t_wall)
                else:
                    state.endpoint = self.endpoint
                    self._load(sc, seed)
                    self._announce(robots, state)
                baseline = self._missed_deadlines()
                assert self._children is not None and self._session is not None
                _launch._drive(
                    self._session,
                    sc,
                    cfg,
                    self._base,
                    robots,
                    self._children,
                    self.stop,
                    state,
                    changed,
                    run_stack,
                    t_wall,
                    goal_seq=self.runs,
                )
            # The simulator's counters run on across loads: this run's misses are the difference.
            state.missed_deadlines = max(state.missed_deadlines - baseline, 0)
        except _launch._End as end:
            state.outcome, state.reason = end.outcome, end.reason
        except Interrupted:
            state.outcome, state.reason = "interrupted", "stopped by a signal"
        except NodeError as exc:
            state.outcome, state.reason = "failed", str(exc)
        if not state.ended_wall:
            state.ended_wall = time.monotonic()
        if state.outcome:  # the run as a whole ended early: the parts may be anywhere
            self.healthy = False
        self._end(state)
        return _launch._summarise(sc, cfg, robots, state, self.prefix, t_wall)

    def _start(
        self, sc: Scenario, cfg: RunConfig, robots: list[_launch._Robot], state: _launch._State, t_wall: float
    ) -> None:
        """The first run: the children and steps 1-2 of run's handshake, as ``run`` does them."""
        if cfg.log_dir is not None:
            cfg.log_dir.mkdir(parents=True, exist_ok=True)
            log_dir = cfg.log_dir
        else:
            log_dir = Path(self._exit.enter_context(tempfile.TemporaryDirectory(prefix="turnpath-warm-")))
        self._children = _launch.Children(log_dir)
        self._exit.callback(self._children.stop)
        self._key = _robots_key(sc)
        self._session = _launch._start(
            sc, cfg, self._base, robots, self._children, self._exit, self.stop, state, t_wall
        )
        self.endpoint = state.endpoint

    def _load(self, sc: Scenario, seed: int) -> None:
        """The next scenario into the paused simulator (the last run paused it)."""
        assert self._session is not None and sc.source is not None
        request = LoadRequest(os.path.abspath(sc.source), seed)
        try:
            raw = call_service(self._session, self._base.sim_service("load"), encode(request), LOAD_TIMEOUT_S)
            reply = decode(ServiceReply, raw) if raw is not None else None
        except (ServiceError, MessageError) as exc:
            raise _launch._End("failed", f"the simulator's load failed: {exc}") from None
        if reply is None:
            raise _launch._End("failed", "the simulator did not answer the load service")
        if not reply.ok:
            raise _launch._End("failed", f"the simulator refused to load {sc.source}: {reply.error}")

    def _missed_deadlines(self) -> int:
        """The simulator's missed-deadline counter now (it counts across loads)."""
        assert self._session is not None
        try:
            raw = call_service(self._session, self._base.sim_service("status"), timeout_s=5.0)
            if raw is None:
                raise _launch._End("failed", "the simulator did not answer the status service")
            return int(decode(SimStatus, raw).counters.get("missed_deadlines", 0))
        except (ServiceError, MessageError) as exc:
            raise _launch._End("failed", f"the simulator's status failed: {exc}") from None

    def _announce(self, robots: list[_launch._Robot], state: _launch._State) -> None:
        """Every run's "waiting for external ..." line (the same endpoint and prefix each time)."""
        outside = [f"controller of {r.keys.robot!r}" for r in robots if r.external]
        if outside:
            print(
                f"waiting for external {', '.join(outside)}: connect to {self.endpoint},"
                f" prefix {self.prefix!r} (keys in docs/protocol.md)",
                file=sys.stderr,
                flush=True,
            )
        if state.on_ready is not None:
            state.on_ready(self.endpoint, self.prefix)

    def _end(self, state: _launch._State) -> None:
        """Close the run as ``run`` does (RunEnd), with the simulator paused for the next one."""
        if self._session is None:
            return
        try:
            call_service(self._session, self._base.sim_service("pause"), timeout_s=2.0)
        except ServiceError as exc:
            log.warning("pause at the end of the run: %s", exc)
            self.healthy = False
        ending = RunEnd(state.outcome, state.reason, tuple(state.lost), state.missed_deadlines)
        try:
            declare_publisher(self._session, self._base.run_end)(encode(ending))
        except Exception as exc:  # the session is going down with a signal
            log.debug("run/end: %s", exc)
            self.healthy = False

    # -- the end -----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop every child (SIGTERM, then SIGKILL) and close the session (idempotent)."""
        try:
            self._exit.close()
        except (TurnpathError, OSError) as exc:
            log.warning("closing a warm stack: %s", exc)
        self._children = None
        self._session = None
        self.healthy = False

    def __enter__(self) -> WarmStack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
