"""The ``turnpath`` pytest fixture: test a controller, planner or robot against turnpath-hil in
about ten lines (docs/api.md, "Testing your controller with pytest").

Registered through the ``pytest11`` entry point, so installing turnpath-hil is all it takes.
Every run gets its own port (bound by the OS) and key prefix, and everything a test started
through the fixture is stopped when the test ends, whatever way it ends.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

__all__ = ["Turnpath", "turnpath"]


class Turnpath:
    """What the ``turnpath`` fixture hands a test."""

    def __init__(self) -> None:
        self._launches: list[Any] = []
        self._procs: list[subprocess.Popen[bytes]] = []

    def launch(self, scenario: str | os.PathLike[str] | Any, **options: Any) -> Any:
        """Start ``turnpath-hil run`` for ``scenario`` (options: :class:`turnpath_hil.RunConfig`
        fields); returns the :class:`turnpath_hil.Launch` once its endpoint is usable."""
        from turnpath_hil.bus.convert import check_world_message
        from turnpath_hil.launcher.handle import READY_MARGIN_S, Launch
        from turnpath_hil.run_config import RunConfig
        from turnpath_hil.scenario import Scenario, load_scenario

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(Path(scenario))
        check_world_message(sc)
        config = RunConfig(**options)
        handle = Launch(sc, config).start()
        self._launches.append(handle)
        if not handle.ready(config.start_timeout_s + READY_MARGIN_S):
            summary = handle.wait(30.0)
            pytest.fail(f"the run never became ready: {summary.outcome}: {summary.reason}")
        return handle

    def spawn(self, argv: Sequence[str], **popen: Any) -> subprocess.Popen[bytes]:
        """Start a process (your controller, say) that is stopped when the test ends."""
        popen.setdefault("stdin", subprocess.DEVNULL)
        proc = subprocess.Popen(list(argv), **popen)
        self._procs.append(proc)
        return proc

    def simulate(self, scenario: str | os.PathLike[str] | Any, **options: Any) -> Any:
        """:func:`turnpath_hil.simulate` (in this process, no network)."""
        from turnpath_hil.inprocess import simulate
        from turnpath_hil.scenario import Scenario, load_scenario

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(Path(scenario))
        return simulate(sc, **options)

    @staticmethod
    def check(summary: Any) -> None:
        """Fail the test unless every expectation held, naming each one that did not."""
        failed = [c for c in summary.checks if not c["passed"]]
        if failed:
            lines = []
            for c in failed:
                who = f"{c['robot']}: " if c["robot"] else ""
                lines.append(f"{who}{c['check']} = {c['value']!r} (limit {c['limit']!r})")
            pytest.fail(
                f"{summary.scenario}: {summary.outcome}"
                + (f" ({summary.reason})" if summary.reason else "")
                + "\n  "
                + "\n  ".join(lines),
                pytrace=False,
            )

    def close(self) -> None:
        for proc in self._procs:
            if proc.poll() is None:
                proc.terminate()
        from turnpath_hil.launcher.children import wait_exit  # light: no zenoh

        for proc in self._procs:
            try:
                wait_exit(proc, 5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for handle in self._launches:
            handle.close()


@pytest.fixture
def turnpath() -> Iterator[Turnpath]:
    """A private turnpath-hil for one test: ``launch``, ``spawn``, ``simulate``, ``check``."""
    tp = Turnpath()
    try:
        yield tp
    finally:
        tp.close()
