"""From bus messages to a recording: stamping in sim time, the raw channel and the ROS channels.

One pipeline serves the ``record`` process (bus messages as they arrive) and
:func:`turnpath_hil.simulate` with ``record=`` (the messages the simulator, planner, controller and
launcher would have published, in the same order). Pure: no zenoh.
"""

from __future__ import annotations

from turnpath_hil.record.mcapfile import RecordingWriter, SimStamper
from turnpath_hil.record.ros import Translator

__all__ = ["Pipeline"]


class Pipeline:
    """Feeds a :class:`RecordingWriter`: each message raw and as ROS messages, in sim time.

    The world (the world service's reply) comes first; messages before the first tick are held
    back and stamped with its time (docs/recording.md).
    """

    def __init__(self, writer: RecordingWriter, prefix: str, world_key: str, world_payload: bytes) -> None:
        self.writer = writer
        self.stamper = SimStamper(prefix)
        self.translator = Translator(prefix)
        self._pending: list[tuple[str, bytes]] = [(world_key, world_payload)]
        self._world_ros = self.translator.world(world_payload)

    def _write(self, key: str, payload: bytes, log_ns: int) -> None:
        self.writer.raw(key, payload, log_ns)
        for msg in self.translator.translate(key, payload):
            self.writer.ros(msg, log_ns)

    def _flush(self, log_ns: int) -> None:
        for msg in self._world_ros:
            self.writer.ros(msg, log_ns)
        self._world_ros.clear()
        for key, payload in self._pending:
            self._write(key, payload, log_ns)
        self._pending.clear()

    def feed(self, key: str, payload: bytes) -> None:
        """One bus message, in arrival order."""
        log_ns = self.stamper.observe(key, payload)
        if log_ns is None:
            self._pending.append((key, payload))  # before the first tick: stamped once it comes
        else:
            self._flush(log_ns)
            self._write(key, payload, log_ns)

    def finish(self) -> None:
        """Write what is still held back and the messages that sum the run up (the trajectory)."""
        last = self.stamper.latest_ns or 0
        self._flush(last)
        for msg in self.translator.finish():
            self.writer.ros(msg, last)
