"""A recording on disk: one MCAP file in rosbag2's MCAP layout, plus the raw bus traffic.

The file stands alone (``run.mcap``) or sits in a rosbag2 directory with its ``metadata.yaml``
(any other path: :func:`recording_file`), which ``ros2 bag`` and rosbags' ``Reader`` open.

Written with the ``mcap`` library (profile ``ros2``). Two kinds of channels:

* **raw**: every bus message, byte for byte, on a channel whose topic is its Zenoh key
  (``message_encoding`` ``json``, no schema); the world service's reply is kept on the key
  ``P/sim/srv/world``. Nothing the bus carried is lost: :mod:`.summary` and ``replay`` read these.
* **ROS 2**: what :mod:`.ros` derives from them, ``message_encoding`` ``cdr``, schemas
  ``ros2msg`` named ``pkg/msg/Type``, channel metadata ``offered_qos_profiles`` and
  ``topic_type_hash`` as rosbag2 writes them.

Metadata records: ``rosbag2`` (``serialized_metadata``, the bag's YAML as ``ros2 bag info`` reads
it) and ``turnpath_hil`` (format version, prefix, endpoint): a file without the latter is not ours.
Log times are sim time in nanoseconds (the recorder's :class:`SimStamper`).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import yaml

from turnpath_hil.errors import RecordingError
from turnpath_hil.record.ros import RosMessage, kind_of

__all__ = [
    "FORMAT_VERSION",
    "RawMessage",
    "Recording",
    "RecordingError",
    "RecordingWriter",
    "SimStamper",
    "open_target",
    "read_recording",
    "recording_file",
]

FORMAT_VERSION = "1"
METADATA_NAME = "turnpath_hil"
RAW_ENCODING = "json"
_SIM_TIME_LEAVES = ("sim/clock", "ground_truth", "odom")


BAG_METADATA = "metadata.yaml"


def recording_file(path: Path) -> tuple[Path, Path | None]:
    """Where a recording at ``path`` keeps its MCAP file, and its rosbag2 directory (or None).

    ``*.mcap`` is the file itself; any other path is a directory laid out as ``ros2 bag record -s
    mcap -o PATH`` makes it: ``PATH/metadata.yaml`` and ``PATH/<name>_0.mcap``.

    >>> recording_file(Path("run.mcap")), recording_file(Path("out/bag"))
    ((PosixPath('run.mcap'), None), (PosixPath('out/bag/bag_0.mcap'), PosixPath('out/bag')))
    """
    if path.suffix == ".mcap":
        return path, None
    return path / f"{path.name}_0.mcap", path


@contextmanager
def open_target(path: Path) -> Iterator[tuple[IO[bytes], str, Path | None]]:
    """The MCAP file of a new recording at ``path`` (a rosbag2 directory is created, and must not
    exist): ``(file, its name, the directory or None)`` for :class:`RecordingWriter`."""
    file, bag = recording_file(path)
    if bag is not None:
        bag.mkdir()
    with open(file, "wb") as out:
        yield out, file.name, bag


def _qos(latched: bool) -> str:
    """rosbag2's ``offered_qos_profiles`` (version 9 layout): reliable, keep last; a latched topic
    is transient-local so that ``ros2 bag play`` hands it to late joiners."""
    zero = {"sec": 0, "nsec": 0}
    profile = {
        "history": "keep_last",
        "depth": 1 if latched else 10,
        "reliability": "reliable",
        "durability": "transient_local" if latched else "volatile",
        "deadline": zero,
        "lifespan": zero,
        "liveliness": "automatic",
        "liveliness_lease_duration": zero,
        "avoid_ros_namespace_conventions": False,
    }
    return yaml.safe_dump([profile], default_flow_style=False).strip()


class SimStamper:
    """Log times in sim time: the latest ``t`` seen on the clock, ground truth or odometry.

    Messages before the first such ``t`` are held back and get that first ``t`` (in a run: 0, the
    clock starts at tick 0); if none ever comes they get 0. A reset makes time go back with it.
    """

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.latest_ns: int | None = None

    def observe(self, key: str, payload: bytes) -> int | None:
        """Update from one bus message; the log time of that message, None while still unknown."""
        kind = kind_of(self.prefix, key)
        if kind is not None and (kind[1] in _SIM_TIME_LEAVES):
            try:
                t = json.loads(payload)["t"]
                if isinstance(t, (int, float)) and not isinstance(t, bool) and 0 <= t < 1e9:
                    self.latest_ns = round(t * 1e9)
            except (ValueError, KeyError, TypeError):
                pass  # not a valid message: it keeps the time of the one before
        return self.latest_ns


class RecordingWriter:
    """Writes one recording; :meth:`close` finishes the file (summary, index, metadata)."""

    def __init__(
        self, out: IO[bytes], *, name: str, prefix: str, endpoint: str, bag_dir: Path | None = None
    ) -> None:
        from importlib.metadata import version

        from mcap.writer import CompressionType, Writer

        self._out = out
        self._name = name
        self._bag_dir = bag_dir  # also write its metadata.yaml (rosbag2's directory layout)
        self._w = Writer(out, compression=CompressionType.ZSTD)
        self._w.start(
            profile="ros2", library=f"turnpath-hil {version('turnpath-hil')}; mcap {version('mcap')}"
        )
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._ros_topics: dict[str, tuple[str, int]] = {}  # topic -> (type, count)
        self._seq: dict[int, int] = {}
        self._latched: set[str] = set()
        self._first_ns: int | None = None
        self._last_ns = 0
        self.prefix, self.endpoint = prefix, endpoint
        self.count = 0

    def _times(self, log_ns: int) -> None:
        self._first_ns = log_ns if self._first_ns is None else min(self._first_ns, log_ns)
        self._last_ns = max(self._last_ns, log_ns)
        self.count += 1

    def _add(self, channel: int, log_ns: int, data: bytes) -> None:
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        self._w.add_message(channel, log_time=log_ns, data=data, publish_time=log_ns, sequence=seq)
        self._times(log_ns)

    def raw(self, key: str, payload: bytes, log_ns: int) -> None:
        """One bus message as it was on the wire, on the channel named by its key."""
        ch = self._channels.get(key)
        if ch is None:
            ch = self._channels[key] = self._w.register_channel(key, RAW_ENCODING, 0)
        self._add(ch, log_ns, payload)

    def ros(self, msg: RosMessage, log_ns: int) -> None:
        """One ROS message, serialised to CDR."""
        from turnpath_hil.record import cdr

        ch = self._channels.get(msg.topic)
        if ch is None:
            schema = self._schemas.get(msg.schema)
            if schema is None:
                schema = self._schemas[msg.schema] = self._w.register_schema(
                    msg.schema, "ros2msg", cdr.msgdef(msg.schema).encode()
                )
            meta = {"offered_qos_profiles": _qos(msg.latched), "topic_type_hash": cdr.type_hash(msg.schema)}
            ch = self._channels[msg.topic] = self._w.register_channel(msg.topic, "cdr", schema, meta)
            self._ros_topics[msg.topic] = (msg.schema, 0)
            if msg.latched:
                self._latched.add(msg.topic)
        kind, n = self._ros_topics[msg.topic]
        self._ros_topics[msg.topic] = (kind, n + 1)
        self._add(ch, log_ns, cdr.serialize(msg.schema, msg.message))

    def close(self, facts: dict[str, str] | None = None) -> None:
        """Metadata (rosbag2's and ours), then the summary section and the footer; in a rosbag2
        directory, its ``metadata.yaml`` too."""
        start = self._first_ns or 0
        duration = max(self._last_ns - start, 0)
        ros_count = sum(n for _, n in self._ros_topics.values())
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": [self._name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": ros_count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": topic,
                        "type": kind,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": yaml.safe_load(_qos(topic in self._latched)),
                        "type_description_hash": _hash(kind),
                    },
                    "message_count": n,
                }
                for topic, (kind, n) in self._ros_topics.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self._name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": ros_count,
                }
            ],
            "custom_data": {"recorded_by": "turnpath-hil record"},
            "ros_distro": "jazzy",
        }
        self._w.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)})
        ours = {"format_version": FORMAT_VERSION, "prefix": self.prefix, "endpoint": self.endpoint}
        self._w.add_metadata(METADATA_NAME, {**ours, **(facts or {})})
        self._w.finish()
        self._out.flush()
        if self._bag_dir is not None:
            text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
            (self._bag_dir / BAG_METADATA).write_text(text, encoding="utf-8")


def _hash(kind: str) -> str:
    from turnpath_hil.record import cdr

    return cdr.type_hash(kind)


@dataclass(frozen=True)
class RawMessage:
    key: str
    log_ns: int
    payload: bytes


@dataclass(frozen=True)
class Recording:
    """What :func:`read_recording` found: the raw bus messages in the order they were recorded."""

    path: Path
    prefix: str
    endpoint: str
    raw: tuple[RawMessage, ...]
    ros_topics: dict[str, str]  # topic -> ROS type
    metadata: dict[str, dict[str, str]]


def _bag_file(path: Path) -> Path:
    """The MCAP file of the rosbag2 directory ``path`` (its metadata.yaml's only file)."""
    meta = path / BAG_METADATA
    try:
        info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        files = info["relative_file_paths"]
        storage = info["storage_identifier"]
    except FileNotFoundError:
        raise RecordingError(f"{path}: a directory without {BAG_METADATA} (not a rosbag2 bag)") from None
    except OSError as exc:
        raise RecordingError(f"{meta}: cannot read: {exc.strerror or exc}") from None
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise RecordingError(f"{meta}: not rosbag2 metadata ({type(exc).__name__}: {exc})") from None
    if storage != "mcap" or not isinstance(files, list) or len(files) != 1:
        raise RecordingError(
            f"{meta}: storage_identifier {storage!r} with {files!r}: this build reads one MCAP file"
        )
    return path / Path(str(files[0])).name


def read_recording(path: Path) -> Recording:
    """Read a whole recording (an MCAP file, or a rosbag2 directory holding one), checking it is
    complete and ours; else :class:`RecordingError` with one line naming the file."""
    from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    given = path
    if path.is_dir():
        path = _bag_file(path)

    channels: dict[int, Any] = {}
    schemas: dict[int, str] = {}
    raw: list[RawMessage] = []
    metadata: dict[str, dict[str, str]] = {}
    header = footer = None
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Header):
                    header = record
                elif isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        raise RecordingError(
                            f"{path}: a message on channel {record.channel_id}, never declared"
                        )
                    if ch.message_encoding == RAW_ENCODING:
                        raw.append(RawMessage(ch.topic, record.log_time, bytes(record.data)))
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    footer = record
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except RecordingError:
        raise
    except Exception as exc:  # mcap raises its own errors, struct.error, EOFError, ... for bad bytes
        name = type(exc).__name__
        if name == "InvalidMagic" or header is None:
            raise RecordingError(
                f"{path}: not an MCAP file (it does not start with the MCAP magic)"
            ) from None
        if name == "EndOfFile":
            raise RecordingError(
                f"{path}: truncated: the file ends before its footer (the recorder did not finish it)"
            ) from None
        what = "truncated or damaged" if header is not None else "not an MCAP file"
        raise RecordingError(f"{path}: {what} ({name}: {exc})") from None
    if header is None:
        raise RecordingError(f"{path}: not an MCAP file")
    if footer is None:
        raise RecordingError(
            f"{path}: truncated: the file ends before its footer (the recorder did not finish it)"
        )
    ours = metadata.get(METADATA_NAME)
    if ours is None or "prefix" not in ours:
        raise RecordingError(f"{path}: not a turnpath-hil recording (no {METADATA_NAME!r} metadata record)")
    if ours.get("format_version") != FORMAT_VERSION:
        raise RecordingError(
            f"{path}: recording format version {ours.get('format_version')!r},"
            f" this build reads {FORMAT_VERSION!r}"
        )
    ros_topics = {
        ch.topic: schemas.get(ch.schema_id, "") for ch in channels.values() if ch.message_encoding == "cdr"
    }
    return Recording(given, ours["prefix"], ours.get("endpoint", ""), tuple(raw), ros_topics, metadata)
