"""Shared test helpers: repository paths, free loopback ports, child-process hygiene."""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis.strategies import SearchStrategy

# No per-example deadline (Hypothesis' default is 200 ms of wall time): that is a wall-clock
# assertion, and on a shared 2-core machine one slow example made a property test fail for no
# fault of the code. The example counts bound the tests' time instead.
settings.register_profile("turnpath", deadline=None)
settings.load_profile("turnpath")

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (each test gets its own)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def examples(
    base: settings, default: int, soak: int, **strategies: SearchStrategy[Any]
) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """``@given(**strategies)`` with ``base``'s settings, as two tests: ``default`` examples in README's
    test command and ``soak`` examples under the ``soak`` marker (README's soak command; .ci/run runs
    both). The test's other arguments (pytest parameters, fixtures) pass through. Each test draws
    from its own fixed stream (``base`` should be derandomized): the name and the pytest arguments'
    ``repr`` seed it, so the default run is the same inputs every time and the soak run extends them."""

    def wrap(fn: Callable[..., None]) -> Callable[..., None]:
        outer = [p for name, p in inspect.signature(fn).parameters.items() if name not in strategies]

        def test(n_examples: int, **bound: Any) -> None:  # pytest passes every argument by name

            def run(**drawn: Any) -> None:
                fn(**bound, **drawn)

            # hypothesis derives a derandomized test's stream from its name: one per test and case
            case = hashlib.sha256(f"{fn.__module__}.{fn.__qualname__}{sorted(bound.items())!r}".encode())
            run.__name__ = f"{fn.__name__}_{case.hexdigest()[:16]}"
            settings(base, max_examples=n_examples)(given(**strategies)(run))()

        test.__name__, test.__qualname__, test.__doc__ = fn.__name__, fn.__qualname__, fn.__doc__
        test.__module__ = fn.__module__
        test.__signature__ = inspect.Signature(  # type: ignore[attr-defined]  # what pytest reads
            [*outer, inspect.Parameter("n_examples", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
        )
        cases = [
            pytest.param(default, id=f"{default}-examples"),
            pytest.param(soak, id=f"{soak}-examples", marks=pytest.mark.soak),
        ]
        return pytest.mark.parametrize("n_examples", cases)(test)

    return wrap


@pytest.fixture
def port() -> int:
    return free_port()


def child_pids(pid: int) -> list[int]:
    """Live (non-zombie) processes whose parent is ``pid``, read from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(entry.name))
    return found


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (children, their children, ...)."""
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in child_pids(todo.pop()):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` is a process that has not ended (a zombie has)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.fixture(autouse=True)
def no_child_left_behind() -> object:
    """Every test must stop what it started: a child process still alive afterwards fails it."""
    import os
    import signal

    before = set(child_pids(os.getpid()))
    yield
    left = [p for p in child_pids(os.getpid()) if p not in before]
    for p in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(p, signal.SIGKILL)
    assert not left, f"the test left child processes running: {left}"
