"""What every process shell needs: a latest-value slot, stop signals, liveliness waits, publishers."""

from __future__ import annotations

import contextlib
import faulthandler
import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from turnpath_hil.errors import ServiceError

__all__ = [
    "LatestSlot",
    "ServiceError",
    "StopEvent",
    "call_service",
    "declare_publisher",
    "install_stop_signals",
    "wait_for_liveliness",
]

T = TypeVar("T")
log = logging.getLogger(__name__)


class LatestSlot(Generic[T]):
    """Holds the newest value put into it; Zenoh callbacks put, the owning loop takes.

    >>> slot = LatestSlot[int]()
    >>> slot.put(1); slot.put(2); slot.take(0.0), slot.take(0.0)
    (2, None)
    """

    def __init__(self) -> None:
        self._value: T | None = None
        self._fresh = False
        self._cond = threading.Condition()

    def put(self, value: T) -> None:
        with self._cond:
            self._value = value
            self._fresh = True
            self._cond.notify_all()

    def offer(self, value: T | None) -> None:
        """:meth:`put` unless ``value`` is None (a decoder's answer to a rejected payload)."""
        if value is not None:
            self.put(value)

    def take(self, timeout: float | None = None) -> T | None:
        """The value put since the last take, waiting up to ``timeout`` seconds; else None."""
        with self._cond:
            if not self._fresh and timeout:
                self._cond.wait_for(lambda: self._fresh, timeout)
            if not self._fresh:
                return None
            self._fresh = False
            return self._value

    def peek(self) -> T | None:
        """The newest value, fresh or not (does not consume it)."""
        with self._cond:
            return self._value


class StopEvent(threading.Event):
    """The event :func:`install_stop_signals` returns; also a context manager that puts the signal
    handlers it replaced back on exit (:meth:`restore`).

    The kernel hands a process's signal to any of its threads, often one of Zenoh's, and Python
    runs a Python-level handler in the main thread only when that thread next runs Python code: a
    main thread blocked in a wait with a timeout (the paused simulator's inbox, 0.5 s) saw SIGTERM
    only when the wait ran out. So the C-level handler's byte on a wakeup pipe
    (``signal.set_wakeup_fd``, written in whichever thread got the signal) is what counts: a small
    thread reads it and runs the handler at once. The Python-level handler does nothing (setting an
    event inside a signal handler can deadlock a main thread that is inside that event's wait).
    Bytes of other signals are passed on to the wakeup descriptor that was there before (asyncio's,
    say); a stop scope inside another one therefore wakes both."""

    def __init__(self) -> None:
        super().__init__()
        self._previous: dict[int, Any] = {}
        self._wakeup: tuple[int, int] | None = None  # (the previous wakeup fd, our pipe's write end)
        self._lock = threading.Lock()  # the reader's handler calls against restore()
        self._restored = False

    def _take(self, handler: Callable[[int, Any], None]) -> None:
        r, w = os.pipe()
        os.set_blocking(w, False)  # the C handler must never block
        old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        self._wakeup = (old_fd, w)
        reader = threading.Thread(
            target=self._read, args=(r, handler, old_fd), name="stop-signals", daemon=True
        )
        reader.start()
        for signum in (signal.SIGTERM, signal.SIGINT):
            self._previous[signum] = signal.signal(signum, _ignore)

    def _read(self, r: int, handler: Callable[[int, Any], None], forward: int) -> None:
        """The reader thread: the handler for each SIGTERM/SIGINT the pipe brings."""
        stops = (signal.SIGTERM, signal.SIGINT)
        try:
            while True:
                try:
                    data = os.read(r, 64)
                except InterruptedError:
                    continue
                if not data:
                    return
                if forward >= 0:
                    with contextlib.suppress(OSError):
                        os.write(forward, data)
                for signum in data:
                    if signum in stops:
                        with self._lock:
                            if not self._restored:
                                handler(signum, None)
        except OSError:
            return
        finally:
            os.close(r)

    def restore(self) -> None:
        """Put back the SIGTERM and SIGINT handlers and the wakeup descriptor that were there
        before (idempotent), and cancel the hang report a signal armed. From the main thread;
        nested scopes close in the reverse order they were opened, as with-blocks do."""
        with self._lock:
            self._restored = True
        wakeup, self._wakeup = self._wakeup, None
        if wakeup is not None:
            old_fd, w = wakeup
            current = signal.set_wakeup_fd(-1)
            if current == w:
                try:
                    signal.set_wakeup_fd(old_fd)
                except (ValueError, OSError):  # the previous owner closed its descriptor meanwhile
                    log.debug("wakeup fd %d is gone; none set", old_fd)
                os.close(w)  # the reader sees the end of the pipe and closes its end
            else:  # another scope took it after us and is still open: keep ours for it to go back to
                signal.set_wakeup_fd(current)
        previous, self._previous = self._previous, {}
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        faulthandler.cancel_dump_traceback_later()

    def __enter__(self) -> StopEvent:
        return self

    def __exit__(self, *exc: object) -> None:
        self.restore()


def _ignore(_signum: int, _frame: Any) -> None:
    """The Python-level handler of a stop signal: nothing (see :class:`StopEvent`)."""


#: Seconds after a stop signal at which a process that has not exited yet prints the stack of
#: every thread to stderr (``faulthandler``): a shutdown that hangs names where, in the log.
HANG_REPORT_S = 6.0


def install_stop_signals(*, wake: Callable[[], None] | None = None) -> StopEvent:
    """An event set by SIGTERM or SIGINT, so the main loop can wind down and close its session.

    ``wake`` is called after the event is set, for a loop blocked on something else than the
    event (the simulator's inbox); it runs on the signal reader's thread. A process's ``main`` keeps
    the handlers for its life (``stop = install_stop_signals()``); a caller that runs in-process
    (the launcher, tests) scopes them: ``with install_stop_signals() as stop: ...``.
    """
    stop = StopEvent()

    def handler(signum: int, _frame: Any) -> None:
        if not stop.is_set():  # still alive HANG_REPORT_S later: every thread's stack to stderr
            with contextlib.suppress(OSError, ValueError):  # a stderr without a descriptor: none
                faulthandler.dump_traceback_later(HANG_REPORT_S, exit=False)
        stop.set()
        if wake is not None:
            wake()

    stop._take(handler)
    return stop


def wait_for_liveliness(
    session: zenoh.Session, key: str, timeout_s: float, stop: threading.Event | None = None
) -> bool:
    """Block until a liveliness token matching ``key`` is alive (or the timeout/stop); no sleeps as sync."""
    seen = threading.Event()

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()

    sub = session.liveliness().declare_subscriber(key, on_token, history=True)
    try:
        deadline = time.monotonic() + timeout_s
        while not seen.is_set():
            left = deadline - time.monotonic()
            if left <= 0 or (stop is not None and stop.is_set()):
                return False
            seen.wait(min(left, 0.1))
        return True
    finally:
        sub.undeclare()


def declare_publisher(
    session: zenoh.Session, key: str, *, droppable: bool = False, express: bool = False
) -> Callable[[bytes], None]:
    """A put function on ``key``: reliable; blocking congestion control unless ``droppable``;
    ``express`` sends each message at once instead of batching it (for the lockstep hot path)."""
    pub = session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.DROP if droppable else zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        express=express,
    )
    return pub.put


def call_service(
    session: zenoh.Session, key: str, payload: bytes | None = None, timeout_s: float = 2.0
) -> bytes | None:
    """Query ``key`` and return the first good reply's payload, or None when nobody answered in time.

    A reply that the server sent as an error comes back as ``ServiceError``.
    """
    replies = session.get(key, payload=payload, timeout=timeout_s)
    for reply in replies:
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
        raise ServiceError(key, reply.err.payload.to_bytes().decode("utf-8", "replace"))
    return None
