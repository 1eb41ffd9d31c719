"""ROS 2 message dicts to CDR bytes, and the message definitions rosbag2 stores beside them.

Built on ``rosbags``' type store (ROS 2 Jazzy's message definitions, shipped with the package:
no ROS install). Imported only by what writes or serves ROS messages, so the core never needs it.
A dict may leave fields out: they take the ROS default (zero, empty string, empty sequence).
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np

__all__ = ["msgdef", "serialize", "type_hash"]

_DTYPES = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}  # fmt: skip


@cache
def _store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@cache
def msgdef(typename: str) -> str:
    """The ``ros2msg`` schema text of ``typename`` (with its dependencies, rosbag2's layout)."""
    text, _ = _store().generate_msgdef(typename, ros_version=2)
    return str(text)


@cache
def type_hash(typename: str) -> str:
    """The type's ``RIHS01_...`` hash, as rosbag2 writes it into a channel's ``topic_type_hash``."""
    return str(_store().hash_rihs01(typename))


def _base_default(base: str) -> Any:
    if base == "string" or base == "wstring":
        return ""
    if base == "bool":
        return False
    return 0.0 if base.startswith("float") else 0


def _value(spec: tuple[Any, Any], value: Any) -> Any:
    from rosbags.interfaces import Nodetype

    kind, detail = spec
    if kind == Nodetype.NAME:
        return _build(detail, value or {})
    if kind == Nodetype.BASE:
        base = detail[0]
        return _base_default(base) if value is None else value
    inner, size = detail
    items = list(value) if value is not None else []
    if kind == Nodetype.ARRAY and not items:
        items = [None] * size
    if inner[0] == Nodetype.BASE and inner[1][0] in _DTYPES:
        base = inner[1][0]
        return np.array([_base_default(base) if v is None else v for v in items], dtype=_DTYPES[base])
    return [_value(inner, v) for v in items]


def _build(typename: str, data: dict[str, Any]) -> Any:
    store = _store()
    _, fields = store.fielddefs[typename]
    unknown = set(data) - {name for name, _ in fields}
    if unknown:
        raise ValueError(f"{typename}: no field {sorted(unknown)[0]!r}")
    values = {name: _value(spec, data.get(name)) for name, spec in fields}
    return store.types[typename](**values)


def serialize(typename: str, message: dict[str, Any]) -> bytes:
    """CDR bytes (little endian, with the 4-byte encapsulation header) of ``message``."""
    return bytes(_store().serialize_cdr(_build(typename, message), typename))
