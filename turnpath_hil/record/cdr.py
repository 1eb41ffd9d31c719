"""ROS 2 message dicts to CDR bytes, and the message definitions rosbag2 stores beside them.

Built on ``rosbags``' type store (ROS 2 Jazzy's message definitions, shipped with the package:
no ROS install). Imported only by what writes or serves ROS messages, so the core never needs it.
A dict may leave fields out: they take the ROS default (zero, empty string, empty sequence).
"""

from __future__ import annotations

from collections.abc import Callable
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


Builder = Callable[[Any], Any]


@cache
def _builder(typename: str) -> Builder:
    """A function from a dict (or None: all defaults) to the rosbags message of ``typename``,
    planned once per type."""
    store = _store()
    _, fields = store.fielddefs[typename]
    cls = store.types[typename]
    plan = [(name, _field_builder(spec)) for name, spec in fields]
    names = {name for name, _ in fields}

    def build(data: Any) -> Any:
        data = data or {}
        if not names.issuperset(data):
            raise ValueError(f"{typename}: no field {sorted(set(data) - names)[0]!r}")
        return cls(**{name: fn(data.get(name)) for name, fn in plan})

    return build


def _field_builder(spec: tuple[Any, Any]) -> Builder:
    from rosbags.interfaces import Nodetype

    kind, detail = spec
    if kind == Nodetype.NAME:
        return lambda v: _builder(detail)(v)
    if kind == Nodetype.BASE:
        default = _base_default(detail[0])
        return lambda v: default if v is None else v
    inner, size = detail
    fixed = size if kind == Nodetype.ARRAY else 0
    if inner[0] == Nodetype.BASE and inner[1][0] in _DTYPES:
        dtype, default = _DTYPES[inner[1][0]], _base_default(inner[1][0])
        return lambda v: np.array(list(v) if v is not None else [default] * fixed, dtype=dtype)
    item = _field_builder(inner)
    return lambda v: [item(x) for x in (v if v is not None else [None] * fixed)]


def serialize(typename: str, message: dict[str, Any]) -> bytes:
    """CDR bytes (little endian, with the 4-byte encapsulation header) of ``message``."""
    return bytes(_store().serialize_cdr(_builder(typename)(message), typename))
