"""Strict JSON encoding of frozen message dataclasses: one encode and one decode for every type.

Every payload is a JSON object ``{"v": SCHEMA_VERSION, <fields>}``. Decoding is strict: the payload
must be UTF-8 JSON no larger than the type's limit, with exactly the declared fields, each of the
declared type, and an unknown schema version is rejected. The number rule (docs/protocol.md,
"Numbers"): an ``int`` field takes an integer literal only (``1.0`` and ``1e3`` are not), 0 to
2**53 unless its ``range`` says; a ``float`` field takes any JSON number, integer literals
included (``0``, ``3``), finite and within ±1e9 unless its ``range`` says (NaN, Infinity and 1e308
are rejected). Failures raise :class:`~turnpath_hil.errors.MessageError`
whose ``reason`` is a short stable tag (``too_large``, ``not_json``, ``bad_version``,
``missing_field``, ``unknown_field``, ``bad_type``, ``not_finite``, ``out_of_range``,
``bad_value``) used by :class:`RejectCounter`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import operator
import threading
import types
import typing
from collections import Counter
from collections.abc import Callable
from functools import cache
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

from turnpath_hil.errors import MessageError
from turnpath_hil.limits import DEFAULT_MESSAGE_BYTES, MAX_ABS_FLOAT, MAX_INT, MAX_ITEMS, MAX_STR

__all__ = [
    "SCHEMA_VERSION",
    "RejectCounter",
    "decode",
    "encode",
    "flat_encoder",
    "flat_values_encoder",
    "from_wire",
    "to_wire",
]

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
#: Bytes of any message type without a ``MAX_BYTES`` of its own; every limit is in :mod:`turnpath_hil.limits`.
DEFAULT_MAX_BYTES = DEFAULT_MESSAGE_BYTES

T = TypeVar("T")


def _reject(reason: str, detail: str) -> MessageError:
    return MessageError(reason, detail)


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _fields(cls: type) -> tuple[dataclasses.Field[Any], ...]:
    return tuple(f for f in dataclasses.fields(cls) if f.init)


def to_wire(msg: Any) -> Any:
    """The JSON-ready form of a message (dataclass -> dict, tuple -> list)."""
    if dataclasses.is_dataclass(msg) and not isinstance(msg, type):
        out: dict[str, Any] = {}
        kind = getattr(type(msg), "KIND", None)
        if kind is not None:
            out["kind"] = kind
        for f in _fields(type(msg)):
            out[f.name] = to_wire(getattr(msg, f.name))
        return out
    if isinstance(msg, (tuple, list)):
        return [to_wire(v) for v in msg]
    if isinstance(msg, dict):
        return {k: to_wire(v) for k, v in msg.items()}
    return msg


def encode(msg: Any) -> bytes:
    """Serialise a message dataclass to its wire bytes (compact JSON with the schema version)."""
    body = to_wire(msg)
    return json.dumps({"v": SCHEMA_VERSION, **body}, separators=(",", ":"), allow_nan=False).encode()


def _no_constants(name: str) -> Any:
    raise _reject("not_finite", f"JSON constant {name} is not allowed")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _reject("bad_value", f"duplicate field {key!r}")
        out[key] = value
    return out


#: One decoder for every payload (``json.loads`` with hooks builds a new one per call): NaN and
#: Infinity rejected, a key given twice rejected.
_STRICT_JSON = json.JSONDecoder(parse_constant=_no_constants, object_pairs_hook=_no_duplicates)


def decode(cls: type[T], payload: bytes | bytearray | memoryview | str) -> T:
    """Strictly decode ``payload`` into ``cls`` or raise :class:`MessageError`.

    >>> from turnpath_hil.bus.messages import WheelCommand
    >>> decode(WheelCommand, b'{"v":1,"tick":3,"left_rad_s":1.5,"right_rad_s":2}')
    WheelCommand(tick=3, left_rad_s=1.5, right_rad_s=2.0)
    >>> decode(WheelCommand, b'{"v":1,"tick":3,"left_rad_s":NaN,"right_rad_s":2}')
    Traceback (most recent call last):
    ...
    turnpath_hil.errors.MessageError: not_finite: JSON constant NaN is not allowed
    """
    limit = getattr(cls, "MAX_BYTES", DEFAULT_MAX_BYTES)
    try:
        raw = payload.encode() if isinstance(payload, str) else bytes(payload)
    except UnicodeEncodeError as exc:  # a str with a lone surrogate
        raise _reject("not_json", f"not UTF-8 text: {exc.reason}") from None
    if len(raw) > limit:
        raise _reject("too_large", f"{len(raw)} bytes > {limit}")
    try:
        data = _STRICT_JSON.decode(raw.decode("utf-8"))
    except MessageError:
        raise
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError, int digit limit
        raise _reject("not_json", str(exc)[:120]) from None
    if not isinstance(data, dict):
        raise _reject("bad_type", f"payload must be a JSON object, got {type(data).__name__}")
    version = data.pop("v", None)
    if version is None:
        raise _reject("missing_field", "v (schema version)")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise _reject("bad_version", f"schema version {version!r} is not {SCHEMA_VERSION}")
    return _build(cls, data, "")


def from_wire(cls: type[T], data: Any) -> T:
    """Decode an already-parsed JSON value (no version field) into ``cls``; strict like :func:`decode`."""
    return _build(cls, data, "")


_SCALARS = {float: "float", int: "int", bool: "bool", str: "str"}


def _as_float(value: int | float, where: str) -> float:
    try:
        return float(value)
    except OverflowError:  # an integer literal beyond the float range
        raise _reject("out_of_range", f"{where} is beyond the float range") from None


@cache
def _flat_plan(cls: type) -> tuple[tuple[str, str, float, float], ...] | None:
    """For a message of scalar fields only: (name, kind, lo, hi) per field, else None.

    Such messages (odometry, commands, clock: the lockstep hot path) skip the generic recursive
    walk; the checks and the error messages are the same.
    """
    if getattr(cls, "KIND", None) is not None or getattr(cls, "validate", None) is not None:
        return None
    hints = _hints(cls)
    plan = []
    for f in _fields(cls):
        kind = _SCALARS.get(hints[f.name])
        if (
            kind is None
            or "max_len" in (f.metadata or {})
            or f.default is not dataclasses.MISSING
            or f.default_factory is not dataclasses.MISSING
        ):
            return None
        default = (-MAX_ABS_FLOAT, MAX_ABS_FLOAT) if kind == "float" else (0, MAX_INT)
        lo, hi = f.metadata.get("range", default)  # metadata is always a mapping (empty by default)
        plan.append((f.name, kind, lo, hi))
    return tuple(plan)


def _build_flat(cls: type[T], data: dict[str, Any], plan: tuple[tuple[str, str, float, float], ...]) -> T:
    if len(data) != len(plan):
        names = {name for name, *_ in plan}
        extra = sorted(set(data) - names)
        if extra:
            raise _reject("unknown_field", extra[0])
    values = {}
    for name, kind, lo, hi in plan:
        try:
            value = data[name]
        except KeyError:
            raise _reject("missing_field", name) from None
        t = type(value)
        if kind == "float" and (t is float or t is int):
            number = _as_float(value, name)
            if not math.isfinite(number):
                raise _reject("not_finite", name)
            if not lo <= number <= hi:
                raise _reject("out_of_range", f"{name}={number:g} not in [{lo:g}, {hi:g}]")
            values[name] = number
        elif kind == "int" and t is int:
            if not lo <= value <= hi:
                raise _reject("out_of_range", f"{name}={value} not in [{lo}, {hi}]")
            values[name] = value
        else:
            # The generic path words the error. (ignore: mypy does not see type[T] as Hashable.)
            values[name] = _value(_hints(cls)[name], value, name)  # type: ignore[arg-type]
    return cls(**values)


def _build(cls: type[T], data: Any, path: str) -> T:
    # ignore: a class is hashable, but mypy does not see type[T] as Hashable (the @cache argument)
    plan = _flat_plan(cls) if not path else None  # type: ignore[arg-type]
    if plan is not None and isinstance(data, dict):
        return _build_flat(cls, data, plan)
    if not isinstance(data, dict):
        raise _reject("bad_type", f"{path or 'payload'} must be an object, got {type(data).__name__}")
    kind = getattr(cls, "KIND", None)
    data = dict(data)
    if kind is not None:
        got = data.pop("kind", None)
        if got != kind:
            raise _reject("bad_value", f"{path}kind must be {kind!r}, got {got!r}")
    hints = _hints(cls)  # type: ignore[arg-type]  # type[T] is hashable, as above
    fields = _fields(cls)
    names = {f.name for f in fields}
    extra = sorted(set(data) - names)
    if extra:
        raise _reject("unknown_field", f"{path}{extra[0]}")
    values: dict[str, Any] = {}
    for f in fields:
        where = f"{path}{f.name}"
        if f.name not in data:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise _reject("missing_field", where)
        values[f.name] = _value(hints[f.name], data[f.name], where, f.metadata)
    obj = cls(**values)
    check = getattr(obj, "validate", None)
    if check is not None:
        problem = check()
        if problem:
            raise _reject("bad_value", f"{path}{problem}")
    return obj


def _value(tp: Any, value: Any, where: str, meta: Any = None) -> Any:
    origin = get_origin(tp)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _reject("bad_type", f"{where} must be a number, got {type(value).__name__}")
        number = _as_float(value, where)
        if not math.isfinite(number):
            raise _reject("not_finite", where)
        lo, hi = (meta or {}).get("range", (-MAX_ABS_FLOAT, MAX_ABS_FLOAT))
        if not lo <= number <= hi:
            raise _reject("out_of_range", f"{where}={number:g} not in [{lo:g}, {hi:g}]")
        return number
    if tp is int:
        if type(value) is not int:
            raise _reject("bad_type", f"{where} must be an integer, got {type(value).__name__}")
        lo, hi = (meta or {}).get("range", (0, MAX_INT))
        if not lo <= value <= hi:
            raise _reject("out_of_range", f"{where}={value} not in [{lo}, {hi}]")
        return value
    if tp is bool:
        if type(value) is not bool:
            raise _reject("bad_type", f"{where} must be true or false, got {type(value).__name__}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise _reject("bad_type", f"{where} must be a string, got {type(value).__name__}")
        longest = (meta or {}).get("max_len", MAX_STR)
        if len(value) > longest:
            raise _reject("too_large", f"{where} longer than {longest} characters")
        return value
    if origin is Literal:
        if value not in get_args(tp) or isinstance(value, bool):
            raise _reject("bad_value", f"{where} must be one of {list(get_args(tp))}, got {value!r}")
        return value
    if origin in (Union, types.UnionType):
        options = get_args(tp)
        if value is None and type(None) in options:
            return None
        classes = [o for o in options if o is not type(None)]
        if len(classes) == 1:
            return _value(classes[0], value, where, meta)
        if isinstance(value, dict):
            for option in classes:
                if getattr(option, "KIND", None) == value.get("kind"):
                    return _build(option, value, f"{where}.")
        kinds = [getattr(o, "KIND", o) for o in classes]
        raise _reject("bad_value", f"{where} must be one of kinds {kinds}")
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list):
            raise _reject("bad_type", f"{where} must be a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            if len(value) > MAX_ITEMS:
                raise _reject("too_large", f"{where} has more than {MAX_ITEMS} items")
            return tuple(_value(args[0], v, f"{where}[{i}]", meta) for i, v in enumerate(value))
        if len(value) != len(args):
            raise _reject("bad_value", f"{where} must have {len(args)} items, got {len(value)}")
        return tuple(
            _value(a, v, f"{where}[{i}]", meta) for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is dict:
        key_tp, val_tp = get_args(tp)
        if not isinstance(value, dict):
            raise _reject("bad_type", f"{where} must be an object, got {type(value).__name__}")
        if len(value) > MAX_ITEMS:
            raise _reject("too_large", f"{where} has more than {MAX_ITEMS} items")
        return {_value(key_tp, k, where): _value(val_tp, v, f"{where}.{k}", meta) for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):  # tp is a type hint, never an instance
        return _build(tp, value, f"{where}.")
    raise TypeError(f"codec does not support field type {tp!r} at {where}")  # a bug in a message type


class RejectCounter:
    """Counts rejected payloads by ``key/reason`` and logs each kind once (thread-safe).

    >>> rc = RejectCounter("test")
    >>> rc.add("a/b", "not_json", "x"); rc.add("a/b", "not_json", "y"); rc.total
    2
    """

    def __init__(self, owner: str) -> None:
        self.owner = owner
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def add(self, key: str, reason: str, detail: str = "") -> None:
        tag = f"{key}:{reason}"
        with self._lock:
            self._counts[tag] += 1
            first = self._counts[tag] == 1
        if first:
            log.warning(
                "%s rejected a message on %s (%s): %s (logged once per kind)", self.owner, key, reason, detail
            )

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())

    def snapshot(self) -> dict[str, int]:
        """Counts keyed ``<key>:<reason>``."""
        with self._lock:
            return dict(self._counts)

    def status_counters(self) -> dict[str, int]:
        """Counts keyed ``rejected:<key>:<reason>``, the names status messages carry."""
        return {f"rejected:{tag}": n for tag, n in self.snapshot().items()}

    def decoder(self, cls: type[T], key: str) -> Callable[[bytes], T | None]:
        """A function decoding payloads of ``cls`` received on ``key``; None (counted) on rejection."""

        def run(payload: bytes) -> T | None:
            try:
                return decode(cls, payload)
            except MessageError as exc:
                self.add(key, exc.reason, exc.detail)
                return None

        return run


def flat_values_encoder(cls: type) -> Callable[[tuple[Any, ...]], bytes | None]:
    """The payload of a flat message of int and float fields from its field values in order, the
    bytes ``encode`` gives (precompiled); None when a value is not finite (then ``encode`` the
    message, which rejects it exactly as for every other message).

    >>> from turnpath_hil.bus.messages import Clock
    >>> flat_values_encoder(Clock)((3, 0.06, 1.5)), flat_values_encoder(Clock)((3, 0.06, math.nan))
    (b'{"v":1,"tick":3,"t":0.06,"wall":1.5}', None)
    """
    parts = []
    for f in dataclasses.fields(cls):
        if f.type not in ("int", "float", int, float):
            raise TypeError(f"{cls.__name__}.{f.name}: only int and float fields can use the fast path")
        parts.append(f'"{f.name}":' + ("%d" if f.type in ("int", int) else "%r"))
    template = f'{{"v":{SCHEMA_VERSION},' + ",".join(parts) + "}"
    isfinite = math.isfinite

    def run(values: tuple[Any, ...]) -> bytes | None:
        try:
            finite = isfinite(sum(values))  # NaN or an infinity anywhere makes the sum non-finite
        except OverflowError:  # an int too large for a float
            finite = False
        # (finite values whose sum overflows come back as None too: the codec decides)
        return (template % values).encode() if finite else None

    return run


def flat_encoder(cls: type) -> Callable[[Any], bytes]:
    """A fast encoder for a flat message of int and float fields, byte-identical to ``encode``.

    The per-tick messages (odometry, ground truth, clock) go out 50+ times a second in lockstep;
    a precompiled format string costs a tenth of the generic codec. Any non-finite value falls
    back to :func:`turnpath_hil.bus.encode`, which rejects it exactly as for every other message.
    """
    names = [f.name for f in dataclasses.fields(cls)]
    of_values = flat_values_encoder(cls)
    values_of = operator.attrgetter(*names) if len(names) > 1 else (lambda m: (getattr(m, names[0]),))

    def run(msg: Any) -> bytes:
        raw = of_values(values_of(msg))
        return encode(msg) if raw is None else raw

    return run
