"""The processes of a run and the launcher's session to them: handshake steps 1-3 of
docs/protocol.md, "Under run".

:class:`Stack` / :func:`start_stack`: spawn the simulator, planner(s), controller(s) (and the
recorder or viewer), read the simulator's endpoint from its ready pipe, open the launcher's client
session, watch every robot (:class:`~turnpath_hil.launcher.monitor.Monitor`) and wait for every
liveliness token. :meth:`Stack.end` publishes ``run/end``; :meth:`Stack.close` stops every child
(also as a context manager). One scenario is driven over a started stack by
:mod:`turnpath_hil.launcher.drive`.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass

import zenoh

from turnpath_hil.bus import BusConfig, Keys, encode, open_session
from turnpath_hil.bus.convert import world_payload
from turnpath_hil.bus.messages import RunEnd
from turnpath_hil.bus.session import listening_endpoints
from turnpath_hil.errors import NodeError, RunEnded, TurnpathError
from turnpath_hil.launcher.children import (
    Children,
    SimStart,
    child_argv,
    log_dir,
    wait_exit,
    wait_until,
)
from turnpath_hil.launcher.monitor import Monitor, Tokens
from turnpath_hil.nodes.common import declare_publisher
from turnpath_hil.run_config import RunConfig
from turnpath_hil.scenario import Scenario

__all__ = ["Stack", "StackRobot", "start_stack"]

log = logging.getLogger(__name__)

RECORDER_FINISH_S = 60.0  # wall seconds the recorder may take to catch up and close its file


@dataclass
class StackRobot:
    """One robot of a stack: its keys, whether its controller is outside code, its monitor."""

    keys: Keys
    external: bool
    tag: str  # suffix of its children's names: "" for the run's own robot (cfg.robot), else "-<name>"
    monitor: Monitor | None = None


class Stack:
    """The processes of a run and the launcher's session to them, for ``sc``'s robots.

    Nothing starts in the constructor; :meth:`start` takes handshake steps 1-3 and raises
    :class:`~turnpath_hil.launcher.children.RunEnded` (outcome ``failed``/``interrupted``),
    :class:`~turnpath_hil.errors.Interrupted` or :class:`~turnpath_hil.errors.NodeError` when a
    part does not come up. :meth:`close` (or leaving the ``with``) stops every child within 2 s.
    """

    def __init__(
        self,
        sc: Scenario,
        cfg: RunConfig,
        stop: threading.Event | None = None,
        on_ready: Callable[[str, str], None] | None = None,
        t_start: float | None = None,
        sim_start: SimStart | None = None,
    ) -> None:
        self.scenario = sc  # the simulator's (and an outside simulator's planner's) file
        self.cfg = cfg
        self.stop = stop or threading.Event()
        self.on_ready = on_ready  # (endpoint, prefix) once a plain client can connect
        # Our simulator, when it was started ahead (for sc.source, with this stack's keys); the
        # stack takes it over: start() goes on from it, close() stops it.
        self.sim_start = sim_start
        if t_start is None:
            t_start = sim_start.t_start if sim_start is not None else time.monotonic()
        self.t_start = t_start
        self.base = sim_start.keys if sim_start is not None else cfg.run_keys()
        keys = [self.base.for_robot(cfg.bus_name(r.name)) for r in sc.robots]
        self.robots = [
            StackRobot(
                k,
                cfg.controller == "external" or k.robot in cfg.external_controllers,
                "" if k.robot == cfg.robot else f"-{k.robot}",
            )
            for k in keys
        ]
        self.endpoint = ""
        self.changed = threading.Event()  # set by every callback: something arrived
        self.lost: list[str] = []  # children the drive went on without (a planner, once the path was out)
        self.children: Children | None = None
        self.session: zenoh.Session | None = None
        self.tokens: Tokens | None = None
        self._exit = ExitStack()

    @property
    def prefix(self) -> str:
        return self.base.prefix

    @property
    def monitors(self) -> list[Monitor]:
        return [r.monitor for r in self.robots if r.monitor is not None]

    def start(self) -> Stack:
        """Steps 1-3 of the handshake: the hub, the launcher's session, the other children, and
        every liveliness token within ``start_timeout_s`` of ``t_start``."""
        cfg, sc, base, stack = self.cfg, self.scenario, self.base, self._exit
        deadline = self.t_start + cfg.start_timeout_s
        if cfg.sim == "internal":
            sim, self.sim_start = self.sim_start, None
            if sim is None:
                if sc.source is None:
                    raise NodeError("the scenario has no file (Scenario.source): our simulator reads one")
                sim = SimStart(cfg, sc.source, base)
            stack.callback(sim.close)
            self.children = sim.children
            if sim.client_endpoint is not None:  # they import while the simulator starts
                self._start_clients(sim.client_endpoint)
            self.endpoint = sim.endpoint(deadline, self.stop)
            ours = sim.local or self.endpoint
            bus = BusConfig(connect=(ours,), connect_timeout_s=max(deadline - time.monotonic(), 0.1))
            session = stack.enter_context(open_session(bus, stop=self.stop))
            log.debug("session open on %s", ours)
            if sim.client_endpoint is None:
                self._start_clients(self.endpoint)
        else:
            self.children = Children(log_dir(cfg, stack))
            stack.callback(self.children.stop)
            listen = f"tcp/127.0.0.1:{cfg.port or 0}"
            session = stack.enter_context(open_session(BusConfig(listen=(listen,)), stop=self.stop))
            self.endpoint = (
                listen if cfg.port else next(e for e in listening_endpoints(session) if e.startswith("tcp/"))
            )
            self._serve_world(session)
            self._start_clients(self.endpoint)
        self.session = session
        self.announce()  # only now: a plain client session to the endpoint has just succeeded
        for r in self.robots:
            r.monitor = Monitor(session, r.keys, self.changed)
            stack.callback(r.monitor.close)
        expected = {base.alive_sim: "simulator", base.alive_planner: "planner"}
        if cfg.record is not None:
            expected[base.alive_recorder] = "recorder"
        if cfg.view_port is not None:
            expected[base.alive_viewer] = "viewer"
        for r in self.robots:
            expected[r.keys.alive_controller] = f"controller of {r.keys.robot!r}"
        tokens = self.tokens = Tokens(session, list(expected), self.changed)
        stack.callback(tokens.close)
        children = self.children
        if not wait_until(
            "tokens", lambda: not tokens.missing(list(expected)), children, self.stop, deadline, self.changed
        ):
            missing = tokens.missing(list(expected))
            raise RunEnded(
                "failed",
                "; ".join(
                    f"no liveliness token on {k} (the {expected[k]} never declared it)" for k in missing
                )
                + f" within the start timeout of {cfg.start_timeout_s:g} s",
            )
        if cfg.view_port is not None:  # the live view's page, on a line of its own
            print(f"http://127.0.0.1:{cfg.view_port}/", file=sys.stderr, flush=True)
        return self

    def _serve_world(self, session: zenoh.Session) -> None:
        """With an outside simulator the launcher answers ``P/sim/srv/world`` from the scenario it
        holds, so an outside planner needs no file either. The reply is encoded once per world;
        answering in the callback is only a ``reply`` of ready bytes."""
        key = self.base.sim_service("world")
        cache: dict[int, bytes] = {}

        def on_query(query: zenoh.Query) -> None:
            sc = self.scenario
            try:
                payload = cache.get(id(sc)) or cache.setdefault(id(sc), world_payload(sc))
                query.reply(key, payload)
            except TurnpathError as exc:
                query.reply_err(f"rejected:{key}:bad_value: {exc}")
            finally:
                query.drop()

        queryable = session.declare_queryable(key, on_query)
        self._exit.callback(queryable.undeclare)

    def _start_clients(self, endpoint: str) -> None:
        """The recorder, viewer, planners and our controllers, connecting to ``endpoint``."""
        cfg, sc, children = self.cfg, self.scenario, self.children
        assert children is not None
        base_argv = [sys.executable, "-m", "turnpath_hil.cli", "--log-level", cfg.child_log_level]
        bus_argv = ["--connect", endpoint, "--prefix", self.base.prefix]
        if cfg.record is not None:  # before the clock starts: the launcher waits for its token
            children.start("recorder", [*base_argv, "record", str(cfg.record), *bus_argv])
        if cfg.view_port is not None:
            view = ["view", "--port", str(cfg.view_port), "--until-run-end"]
            children.start("viewer", [*base_argv, *view, *bus_argv])
        for r in self.robots:
            if cfg.planner == "internal":
                children.start(f"planner{r.tag}", child_argv("planner", cfg, sc, endpoint, r.keys))
            if not r.external:
                children.start(f"controller{r.tag}", child_argv("controller", cfg, sc, endpoint, r.keys))

    def announce(self, on_ready: Callable[[str, str], None] | None = None) -> None:
        """Tell outside parts where to connect: the "waiting for external ...: connect to E, prefix
        'P'" line on stderr (when a part is outside) and ``on_ready(endpoint, prefix)`` (the
        stack's own, or ``on_ready`` when given). A warm worker repeats it for every run."""
        cfg = self.cfg
        outside = [role for role in ("sim", "planner") if getattr(cfg, role) == "external"]
        outside += [f"controller of {r.keys.robot!r}" for r in self.robots if r.external]
        if outside:
            print(
                f"waiting for external {', '.join(outside)}: connect to {self.endpoint},"
                f" prefix {self.prefix!r} (keys in docs/protocol.md)",
                file=sys.stderr,
                flush=True,
            )
        ready = on_ready if on_ready is not None else self.on_ready
        if ready is not None:
            ready(self.endpoint, self.prefix)

    def end(self, outcome: str, reason: str, missed_deadlines: int = 0) -> None:
        """Publish ``run/end`` (the recorder finishes its file on it, the viewer hands it to its
        clients) and wait for both to exit."""
        if self.session is None:
            return
        ending = RunEnd.fitting(outcome, reason, tuple(self.lost), missed_deadlines)
        try:
            declare_publisher(self.session, self.base.run_end)(encode(ending))
        except Exception as exc:  # the session is going down with a signal: the summary still prints
            log.debug("run/end: %s", exc)
        for name in ("recorder", "viewer"):  # each finishes on RunEnd (file; every client served)
            child = self.children.procs.get(name) if self.children is not None else None
            if child is None:
                continue
            try:
                wait_exit(child, RECORDER_FINISH_S)
            except subprocess.TimeoutExpired:
                log.warning("the %s did not finish within %.0f s; stopping it", name, RECORDER_FINISH_S)

    def close(self) -> None:
        """Stop watching, close the session, stop every child (within 2 s)."""
        if self.sim_start is not None:  # started ahead, never taken over by start()
            self.sim_start.close()
        self._exit.close()

    def __enter__(self) -> Stack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_stack(
    sc: Scenario,
    cfg: RunConfig,
    stop: threading.Event | None = None,
    on_ready: Callable[[str, str], None] | None = None,
) -> Stack:
    """A started :class:`Stack` for ``sc``'s robots (close it, or use it as a context manager);
    on a part that does not come up, everything started is stopped and the error raised."""
    stack = Stack(sc, cfg, stop, on_ready)
    try:
        return stack.start()
    except BaseException:
        stack.close()
        raise
