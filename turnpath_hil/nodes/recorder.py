"""``turnpath-hil record PATH``: every bus message of a running network into one MCAP file.

``PATH.mcap`` is the file; any other ``PATH`` is a new rosbag2 directory (``metadata.yaml`` and
``PATH/<name>_0.mcap``), as ``ros2 bag record -s mcap -o PATH`` writes it.

Joins the bus as a client (``--connect``, default ``tcp/127.0.0.1:7447``), subscribes to
``P/**``, asks the simulator's world service for the world, and only then declares its
liveliness token ``P/alive/recorder`` (so ``run`` may start the clock once it sees it). It writes
every message raw (its key as the topic) and as ROS 2 messages (:mod:`turnpath_hil.record.ros`),
with sim-time log times. It finishes the file and exits 0 on ``RunEnd`` (``P/run/end``) or on
SIGTERM/SIGINT. The Zenoh callback only enqueues; the main loop converts and writes.

The process is :func:`main` with a :class:`RecorderConfig`; its flags are
:mod:`turnpath_hil.commands.record`'s.
"""

from __future__ import annotations

import logging
import queue
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from turnpath_hil.bus import DEFAULT_ENDPOINT, BusConfig, Keys, open_session
from turnpath_hil.errors import Interrupted, NodeError
from turnpath_hil.nodes.common import ServiceError, call_service, install_stop_signals
from turnpath_hil.text import printable

if TYPE_CHECKING:
    from turnpath_hil.record.mcapfile import RecordingWriter

__all__ = ["BusTap", "RecorderConfig", "fetch_world", "main"]

log = logging.getLogger(__name__)


class BusTap:
    """Every sample under ``P/**`` as ``(key, payload)`` in arrival order (the callback only enqueues)."""

    def __init__(self, session: zenoh.Session, prefix: str) -> None:
        self.queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()

        def on_sample(sample: zenoh.Sample) -> None:
            self.queue.put((str(sample.key_expr), sample.payload.to_bytes()))

        self._sub = session.declare_subscriber(f"{prefix}/**", on_sample)

    def get(self, timeout_s: float) -> tuple[str, bytes] | None:
        try:
            return self.queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def close(self) -> None:
        self._sub.undeclare()


def fetch_world(session: zenoh.Session, keys: Keys, stop: threading.Event) -> bytes | None:
    """The world service's reply, asked again until the simulator answers (None on ``stop``)."""
    key = keys.sim_service("world")
    while not stop.is_set():
        try:
            raw = call_service(session, key, timeout_s=0.5)
        except ServiceError as exc:
            log.warning("world service: %s", exc)
            raw = None
        if raw is not None:
            return raw
        stop.wait(0.1)
    return None


@dataclass(frozen=True)
class RecorderConfig:
    """What ``turnpath-hil record`` is told (:mod:`turnpath_hil.commands.record` builds it)."""

    file: Path  # PATH.mcap, or any other PATH: a new rosbag2 directory
    keys: Keys = field(default_factory=Keys)  # the prefix it records (every robot under it)
    bus: BusConfig = field(default_factory=lambda: BusConfig(connect=(DEFAULT_ENDPOINT,)))


def main(config: RecorderConfig) -> int:
    """Record until RunEnd or a signal: 0 when the file was finished, 1 when the bus or the file
    failed. Needs the ``record`` extra (the command says so before it gets here)."""
    from turnpath_hil.record.mcapfile import RecordingWriter, open_target

    cfg, keys = config.bus, config.keys
    stop = install_stop_signals()
    endpoint = ",".join(cfg.connect or cfg.listen)
    log.info("recording %s/** from %s into %s", keys.prefix, endpoint or cfg.config_file, config.file)
    try:
        with open_target(config.file) as (out, name, bag), open_session(cfg, stop=stop) as session:
            writer = RecordingWriter(out, name=name, prefix=keys.prefix, endpoint=endpoint, bag_dir=bag)
            try:
                reason = _record(session, keys, stop, writer)
            finally:
                writer.close({"ended_by": "interrupted"} if stop.is_set() else {})
            log.info("recorded %d messages to %s (%s)", writer.count, config.file, reason)
    except Interrupted:
        return 0  # stopped while connecting: the file holds a header and nothing else
    except NodeError as exc:
        print(f"turnpath-hil record: {printable(str(exc))}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"turnpath-hil record: {printable(str(config.file))}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0


def _record(
    session: zenoh.Session,
    keys: Keys,
    stop: threading.Event,
    writer: RecordingWriter,
) -> str:
    """Subscribe, hold the world, declare the token, then write until RunEnd or ``stop``."""
    from turnpath_hil.record.pipeline import Pipeline

    tap = BusTap(session, keys.prefix)
    token = None
    try:
        world = fetch_world(session, keys, stop)
        if world is None:
            return "stopped before the world service answered"
        pipe = Pipeline(writer, keys.prefix, keys.sim_service("world"), world)
        token = session.liveliness().declare_token(keys.alive_recorder)
        reason = "stopped by a signal"
        while not stop.is_set():
            item = tap.get(0.1)
            if item is None:
                continue
            pipe.feed(*item)
            if item[0] == keys.run_end:
                reason = "the run ended"
                break
        if stop.is_set():
            for _ in range(tap.queue.qsize()):  # what had arrived before the signal
                pipe.feed(*tap.queue.get())
        pipe.finish()
        return reason
    finally:
        if token is not None:
            token.undeclare()
        tap.close()
