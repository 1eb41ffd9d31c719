"""Fuzzing every wire decoder: hostile bytes come back as a counted ``MessageError``, never a crash.

Each property goes through the one public entry point, ``decode(cls, payload)``, for every message
type in :mod:`turnpath_hil.bus.messages`. The invariant everywhere: either a valid message comes
back and its re-encoding decodes to itself, or ``MessageError`` is raised with a reason from the
documented set (docs/protocol.md, "Encoding"); no other exception escapes. Targeted mutations of
valid messages (missing, extra, mistyped, non-finite, out-of-range fields, wrong versions,
truncations, oversize payloads) must also be rejected with the specific reason.

Settings are derandomized so CI sees the same inputs on every run. Run with ``-s`` to print how
many inputs were tried and rejected (the figures in docs/reliability.md).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import sys
import types
import typing
from collections import Counter
from collections.abc import Iterator
from typing import Any, Literal, Union, get_args, get_origin

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from tests.conftest import examples
from turnpath_hil.bus import RejectCounter, decode, encode, messages
from turnpath_hil.bus.codec import DEFAULT_MAX_BYTES, MAX_ABS_FLOAT, MAX_INT
from turnpath_hil.bus.paging import path_parts
from turnpath_hil.errors import MessageError

#: The reasons docs/protocol.md promises; nothing else may come out of a rejection.
REASONS = frozenset(
    {
        "too_large",
        "not_json",
        "bad_version",
        "missing_field",
        "unknown_field",
        "bad_type",
        "not_finite",
        "out_of_range",
        "bad_value",
    }
)
MESSAGE_TYPES = [getattr(messages, name) for name in messages.__all__]
IDS = [cls.__name__ for cls in MESSAGE_TYPES]

#: Each property with each message type: 10 examples in the default suite, 30 under soak.
FUZZ = settings(
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

#: Tally of every input the properties fed to ``decode``: "accepted" or the rejection reason.
TALLY: Counter[str] = Counter()

KeyPath = tuple[str | int, ...]


def check(cls: type, payload: bytes) -> str | None:
    """The fuzzing invariant for one input; returns the rejection reason, or None if accepted."""
    try:
        msg = decode(cls, payload)
    except MessageError as exc:
        assert exc.reason in REASONS, (exc.reason, payload[:200])
        TALLY[exc.reason] += 1
        return exc.reason
    assert decode(cls, encode(msg)) == msg, payload[:200]
    TALLY["accepted"] += 1
    return None


@pytest.fixture(scope="module", autouse=True)
def _print_tally() -> Iterator[None]:
    yield
    rejected = sum(n for reason, n in TALLY.items() if reason != "accepted")
    print(
        f"\nfuzz tally: {sum(TALLY.values())} inputs, {rejected} rejected, "
        f"by reason {dict(sorted(TALLY.items()))}",
        file=sys.stderr,
    )


# ---- strategies built from the message types themselves ----------------------------------------


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _fields(cls: type) -> tuple[dataclasses.Field[Any], ...]:
    return tuple(f for f in dataclasses.fields(cls) if f.init)


def _is_union(tp: Any) -> bool:
    return get_origin(tp) in (Union, types.UnionType)


def _float_range(meta: Any) -> tuple[float, float]:
    return (meta or {}).get("range", (-MAX_ABS_FLOAT, MAX_ABS_FLOAT))


def _int_range(meta: Any) -> tuple[int, int]:
    return (meta or {}).get("range", (0, MAX_INT))


def values_of(tp: Any, meta: Any = None) -> st.SearchStrategy[Any]:
    """Valid Python values of field type ``tp`` (within the codec's documented limits)."""
    origin = get_origin(tp)
    if tp is float:
        lo, hi = _float_range(meta)
        return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)
    if tp is int:
        lo, hi = _int_range(meta)
        return st.integers(min_value=lo, max_value=hi)
    if tp is bool:
        return st.booleans()
    if tp is str:
        return st.text(max_size=12)
    if origin is Literal:
        return st.sampled_from(get_args(tp))
    if _is_union(tp):
        return st.one_of([st.none() if o is type(None) else values_of(o, meta) for o in get_args(tp)])
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(values_of(args[0], meta), max_size=4).map(tuple)
        return st.tuples(*(values_of(a, meta) for a in args))
    if origin is dict:
        key_tp, val_tp = get_args(tp)
        return st.dictionaries(values_of(key_tp), values_of(val_tp, meta), max_size=3)
    if dataclasses.is_dataclass(tp):
        return instances(tp)
    raise TypeError(f"no strategy for {tp!r}")


def instances(cls: type) -> st.SearchStrategy[Any]:
    if cls is messages.PathPart:  # a part comes from a path (its index rules hold): any part of one
        return instances(messages.PathMessage).flatmap(lambda m: st.sampled_from(path_parts(m)))
    hints = _hints(cls)
    return st.builds(cls, **{f.name: values_of(hints[f.name], f.metadata) for f in _fields(cls)})


def wire(msg: Any) -> dict[str, Any]:
    return json.loads(encode(msg))


def nodes(tp: Any, value: Any, meta: Any = None, path: KeyPath = ()) -> Iterator[tuple[KeyPath, Any, Any]]:
    """Every (path, declared type, field metadata) in the wire form ``value`` of a ``tp`` value."""
    if _is_union(tp):
        if value is None:
            yield path, tp, meta
            return
        classes = [o for o in get_args(tp) if o is not type(None)]
        if len(classes) == 1:  # Optional[X]: this node may be null; its children are X's
            yield path, tp, meta
            yield from (n for n in nodes(classes[0], value, meta, path) if n[0] != path)
            return
        yield path, tp, meta  # a tagged union: pick the member by its kind
        member = next(c for c in classes if getattr(c, "KIND", None) == value["kind"])
        yield from nodes(member, value, meta, path)
        return
    yield path, tp, meta
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        hints = _hints(tp)
        for f in _fields(tp):
            yield from nodes(hints[f.name], value[f.name], f.metadata, (*path, f.name))
    elif origin is tuple:
        args = get_args(tp)
        items = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        for i, (item_tp, item) in enumerate(zip(items, value, strict=True)):
            yield from nodes(item_tp, item, meta, (*path, i))
    elif origin is dict:
        for key, item in value.items():
            yield from nodes(get_args(tp)[1], item, meta, (*path, key))


def replaced(doc: dict[str, Any], path: KeyPath, new: Any) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    if not path:
        return new
    node = out
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = new
    return out


def wrong_values(tp: Any) -> st.SearchStrategy[Any]:
    """JSON values that are of the wrong type for ``tp`` (so must be bad_type or bad_value)."""
    origin = get_origin(tp)
    not_number = st.one_of(st.booleans(), st.none(), st.text(max_size=4), st.just([]), st.just({}))
    if tp is float:
        return not_number
    if tp is int:
        return st.one_of(not_number, st.floats(min_value=-1e6, max_value=1e6))
    if tp is bool:
        return st.one_of(st.integers(0, 1), st.none(), st.sampled_from(["true", "false"]), st.just([]))
    if tp is str:
        return st.one_of(st.integers(), st.booleans(), st.none(), st.just(["a"]), st.just({}))
    if origin is Literal:
        other_text = st.text(max_size=8).filter(lambda s: s not in get_args(tp))
        return st.one_of(other_text, st.integers(), st.booleans())
    if _is_union(tp):
        classes = [o for o in get_args(tp) if o is not type(None)]
        if len(classes) == 1:
            return wrong_values(classes[0]).filter(lambda v: v is not None)
        return st.one_of(st.integers(), st.text(max_size=4), st.just([]), st.just({"kind": "nonsense"}))
    if origin is tuple:
        args = get_args(tp)
        wrong = st.one_of(st.integers(), st.text(max_size=4), st.none(), st.just({}))
        if len(args) == 2 and args[1] is Ellipsis:
            return wrong
        return st.one_of(wrong, st.just([0.0] * (len(args) + 1)), st.just([]))  # wrong length
    if origin is dict:
        return st.one_of(st.integers(), st.text(max_size=4), st.none(), st.just([]))
    if dataclasses.is_dataclass(tp):
        return st.one_of(st.integers(), st.text(max_size=4), st.none(), st.just([]))
    raise TypeError(tp)


def payload_of(doc: Any) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


def limit_of(cls: type) -> int:
    return getattr(cls, "MAX_BYTES", DEFAULT_MAX_BYTES)


# ---- properties ----------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, msg=st.data())
def test_valid_messages_round_trip(cls: type, msg: st.DataObject) -> None:
    value = msg.draw(instances(cls))
    assert check(cls, encode(value)) is None
    assert decode(cls, encode(value)) == value


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, payload=st.binary(max_size=256))
def test_random_bytes_are_rejected_or_round_trip(cls: type, payload: bytes) -> None:
    check(cls, payload)


def json_values(*, finite: bool) -> st.SearchStrategy[Any]:
    """Arbitrary JSON values; with ``finite=False`` floats may be ±inf (encoded as ``Infinity``)."""
    return st.recursive(
        st.none()
        | st.booleans()
        | st.integers()
        | st.floats(allow_nan=False, allow_infinity=not finite)
        | st.text(max_size=8),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
        max_leaves=12,
    )


JSON_VALUES = json_values(finite=False)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_right_keys_with_random_values_are_rejected_or_round_trip(cls: type, data: st.DataObject) -> None:
    """Objects shaped like the message (its field names, a version) but holding arbitrary JSON values."""
    names = [f.name for f in _fields(cls)]
    body = data.draw(st.fixed_dictionaries({n: JSON_VALUES for n in names}))
    version = data.draw(st.sampled_from([1, 1, 1, 0, 2, "1", 1.0, True]))
    check(cls, payload_of({"v": version, **({"kind": cls.KIND} if hasattr(cls, "KIND") else {}), **body}))


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_truncated_valid_json_is_not_json(cls: type, data: st.DataObject) -> None:
    payload = encode(data.draw(instances(cls)))
    cut = data.draw(st.integers(min_value=0, max_value=len(payload) - 1))
    assert check(cls, payload[:cut]) == "not_json"


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_flipped_bytes_in_valid_json_are_rejected_or_round_trip(cls: type, data: st.DataObject) -> None:
    payload = bytearray(encode(data.draw(instances(cls))))
    for _ in range(data.draw(st.integers(1, 4))):
        payload[data.draw(st.integers(0, len(payload) - 1))] = data.draw(st.integers(0, 255))
    check(cls, bytes(payload))


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_a_wrongly_typed_field_is_rejected(cls: type, data: st.DataObject) -> None:
    doc = wire(data.draw(instances(cls)))
    path, tp, _meta = data.draw(st.sampled_from([n for n in nodes(cls, doc) if n[0]]))
    bad = data.draw(wrong_values(tp))
    assert check(cls, payload_of(replaced(doc, path, bad))) in {"bad_type", "bad_value"}, (path, tp, bad)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_nan_and_infinity_anywhere_are_not_finite(cls: type, data: st.DataObject) -> None:
    doc = wire(data.draw(instances(cls)))
    path, _tp, _meta = data.draw(st.sampled_from([n for n in nodes(cls, doc) if n[0]]))
    literal = data.draw(st.sampled_from(["NaN", "Infinity", "-Infinity"]))
    text = payload_of(replaced(doc, path, "@@FUZZ@@")).replace(b'"@@FUZZ@@"', literal.encode())
    assert check(cls, text) == "not_finite"


def _numeric_nodes(cls: type, doc: Any) -> list[tuple[KeyPath, Any, Any]]:
    return [n for n in nodes(cls, doc) if n[1] in (float, int) and n[0]]


def _has_numbers(tp: Any) -> bool:
    if tp in (float, int):
        return True
    if dataclasses.is_dataclass(tp):
        hints = _hints(tp)
        return any(_has_numbers(hints[f.name]) for f in _fields(tp))
    return any(_has_numbers(a) for a in get_args(tp) if a is not Ellipsis)


@pytest.mark.parametrize("cls", [c for c in MESSAGE_TYPES if _has_numbers(c)], ids=lambda c: c.__name__)
@examples(FUZZ, 10, 30, data=st.data())
def test_out_of_range_numbers_are_rejected(cls: type, data: st.DataObject) -> None:
    doc = wire(data.draw(instances(cls)))
    numeric = _numeric_nodes(cls, doc)
    if not numeric:  # e.g. an empty scan: nothing numeric in this draw
        return
    path, tp, meta = data.draw(st.sampled_from(numeric))
    if tp is float:
        lo, hi = _float_range(meta)
        bad = data.draw(st.sampled_from([1e308, -1e308, 1e300, hi * 1.5 + 1.0, lo - abs(lo) * 0.5 - 1.0]))
        text = payload_of(replaced(doc, path, bad))
        assert check(cls, text) == "out_of_range", (path, bad)
        # 1e400 parses to inf before any range check: still refused, as not finite
        text = payload_of(replaced(doc, path, "@@FUZZ@@")).replace(b'"@@FUZZ@@"', b"1e400")
        assert check(cls, text) == "not_finite"
    else:
        lo, hi = _int_range(meta)
        bad = data.draw(st.sampled_from([hi + 1, lo - 1, 2**63, -(2**63)]))
        assert check(cls, payload_of(replaced(doc, path, bad))) == "out_of_range", (path, bad)
        assert check(cls, payload_of(replaced(doc, path, 1e308))) == "bad_type"


def _optional_member(tp: Any) -> Any:
    """X for Optional[X], else ``tp``."""
    if _is_union(tp):
        classes = [o for o in get_args(tp) if o is not type(None)]
        if len(classes) == 1:
            return classes[0]
    return tp


def _struct_nodes(cls: type, doc: Any) -> list[tuple[KeyPath, Any]]:
    found = [(p, _optional_member(tp)) for p, tp, _ in nodes(cls, doc) if _get(doc, p) is not None]
    return [(p, tp) for p, tp in found if dataclasses.is_dataclass(tp)]


def _get(doc: Any, path: KeyPath) -> Any:
    for step in path:
        doc = doc[step]
    return doc


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_a_missing_field_is_rejected_unless_it_has_a_default(cls: type, data: st.DataObject) -> None:
    doc = wire(data.draw(instances(cls)))
    path, tp = data.draw(st.sampled_from(_struct_nodes(cls, doc)))
    f = data.draw(st.sampled_from(_fields(tp)))
    doc = copy.deepcopy(doc)
    del _get(doc, path)[f.name]
    reason = check(cls, payload_of({"v": 1, **doc}))
    has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
    assert reason == (None if has_default else "missing_field"), (path, f.name)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_an_extra_field_is_rejected(cls: type, data: st.DataObject) -> None:
    doc = wire(data.draw(instances(cls)))
    path, tp = data.draw(st.sampled_from(_struct_nodes(cls, doc)))
    taken = {f.name for f in _fields(tp)} | {"kind"} | ({"v"} if not path else set())
    name = data.draw(st.text(min_size=1, max_size=10).filter(lambda s: s not in taken))
    doc = copy.deepcopy(doc)
    _get(doc, path)[name] = data.draw(json_values(finite=True))
    assert check(cls, payload_of({"v": 1, **doc})) == "unknown_field", (path, name)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_a_duplicated_field_is_rejected(cls: type, data: st.DataObject) -> None:
    payload = encode(data.draw(instances(cls)))
    name = data.draw(st.sampled_from(["v", *(f.name for f in _fields(cls))]))
    assert check(cls, payload[:-1] + f',"{name}":0}}'.encode()) == "bad_value"


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 10, 30, data=st.data())
def test_wrong_or_missing_versions_are_rejected(cls: type, data: st.DataObject) -> None:
    doc = wire(data.draw(instances(cls)))
    version = data.draw(st.sampled_from([0, 2, -1, 10**6, 2**70, "1", 1.0, 1.5, True, False, [1], {"v": 1}]))
    assert check(cls, payload_of({**doc, "v": version})) == "bad_version", version
    del doc["v"]
    assert check(cls, payload_of(doc)) == "missing_field"


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=IDS)
@examples(FUZZ, 4, 8, data=st.data())
def test_oversize_payloads_are_too_large_before_parsing(cls: type, data: st.DataObject) -> None:
    payload = encode(data.draw(instances(cls)))
    limit = limit_of(cls)
    extra = data.draw(st.integers(min_value=1, max_value=4096))
    padded = payload + b" " * (limit - len(payload) + extra)  # valid JSON, one byte or more too long
    assert check(cls, padded) == "too_large"
    assert check(cls, b"[" * (limit + extra)) == "too_large"
    assert check(cls, payload + b" " * (limit - len(payload))) is None  # exactly at the limit: fine


@pytest.mark.parametrize(
    "msg",
    [
        messages.SimStatus("lockstep", False, 1, 0.02, "s", {}),
        messages.LoadRequest("scenarios/paper/fig9a.yaml"),
        messages.WatchdogEvent(1, 0.02, 0.26, "no valid command"),
    ],
    ids=lambda m: type(m).__name__,
)
def test_overlong_strings_inside_the_size_limit_are_too_large(msg: Any) -> None:
    cls = type(msg)
    doc = wire(msg)
    key = next(n[0] for n in nodes(cls, doc) if n[1] is str)
    assert check(cls, payload_of(replaced(doc, key, "x" * 5000))) == "too_large"


def test_deeply_nested_json_is_not_json() -> None:
    for cls in MESSAGE_TYPES:
        n = limit_of(cls) // 2 - 1  # as deep as the type's size limit lets it be
        assert check(cls, b"[" * n + b"]" * n) in {"not_json", "bad_type"}


# ---- the reject counter ------------------------------------------------------------------------

HOSTILE = st.one_of(
    st.binary(max_size=64),
    st.builds(lambda m: encode(m)[: len(encode(m)) // 2], instances(messages.WheelCommand)),
    st.builds(encode, instances(messages.WheelCommand)),
    st.sampled_from(
        [
            b'{"v":1,"tick":1,"left_rad_s":NaN,"right_rad_s":0}',
            b'{"v":2,"tick":1,"left_rad_s":0,"right_rad_s":0}',
            b'{"v":1,"tick":1,"left_rad_s":1e308,"right_rad_s":0}',
            b'{"v":1,"tick":1.0,"left_rad_s":0,"right_rad_s":0}',
            b'{"v":1,"tick":1,"left_rad_s":0}',
            b'{"v":1,"tick":1,"left_rad_s":0,"right_rad_s":0,"x":1}',
            b" " * (DEFAULT_MAX_BYTES + 1),
        ]
    ),
)


@examples(FUZZ, 10, 30, payloads=st.lists(HOSTILE, min_size=1, max_size=40))
def test_reject_counter_counts_every_rejected_input_by_reason(payloads: list[bytes]) -> None:
    counter = RejectCounter("fuzz")
    key = "fuzz/robot/cmd/wheels"
    run = counter.decoder(messages.WheelCommand, key)
    expected: Counter[str] = Counter()
    for payload in payloads:
        reason = check(messages.WheelCommand, payload)
        out = run(payload)
        assert (out is None) == (reason is not None)
        if reason is not None:
            expected[f"{key}:{reason}"] += 1
    assert counter.total == sum(expected.values())
    assert counter.snapshot() == dict(expected)


def test_reject_counter_logs_once_per_kind(caplog: pytest.LogCaptureFixture) -> None:
    counter = RejectCounter("fuzz")
    run = counter.decoder(messages.WheelCommand, "k")
    with caplog.at_level(logging.WARNING, logger="turnpath_hil.bus.codec"):
        for _ in range(1000):
            assert run(b"not json") is None
            assert run(b'{"v":7}') is None
    assert counter.snapshot() == {"k:not_json": 1000, "k:bad_version": 1000}
    assert len(caplog.records) == 2


# ---- inputs the properties above do not generate: once escaped the codec, fixed there ----------
#
# Inputs beyond what the property strategies generate, found by them once and fixed in the codec.

KNOWN_ESCAPES = [
    pytest.param(
        b'{"v":1,"tick":1,"left_rad_s":1' + b"0" * 400 + b',"right_rad_s":0}',
        id="int-beyond-float-range-in-a-float-field",
    ),
    pytest.param(
        b'{"v":1,"tick":1' + b"0" * 4400 + b',"left_rad_s":1,"right_rad_s":0}',
        id="integer-literal-over-4300-digits",
    ),
    pytest.param(
        '{"v":1,"tick":1,"left_rad_s":"\ud800","right_rad_s":0}', id="str-payload-with-a-lone-surrogate"
    ),
]


@pytest.mark.parametrize("payload", KNOWN_ESCAPES)
def test_inputs_that_once_escaped_the_codec(payload: bytes | str) -> None:
    try:
        decode(messages.WheelCommand, payload)
    except MessageError as exc:
        assert exc.reason in REASONS
    run = RejectCounter("fuzz").decoder(messages.WheelCommand, "k")
    assert run(payload) is None  # type: ignore[arg-type]
