"""What every process shell needs: a latest-value slot, stop signals, liveliness waits, publishers."""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

__all__ = [
    "LatestSlot",
    "ServiceError",
    "call_service",
    "declare_publisher",
    "install_stop_signals",
    "wait_for_liveliness",
]

T = TypeVar("T")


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


def install_stop_signals() -> threading.Event:
    """An event set by SIGTERM or SIGINT, so the main loop can wind down and close its session."""
    stop = threading.Event()

    def handler(signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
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


class ServiceError(Exception):
    """A service answered with an error reply."""

    def __init__(self, key: str, text: str) -> None:
        super().__init__(f"{key}: {text}")
        self.key = key
        self.text = text
