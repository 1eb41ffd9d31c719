"""Paths in parts (docs/protocol.md, "Path parts"): split, join, and the order rules.

``path_parts`` then ``PathAssembler`` gives the path back exactly, whatever the order the parts
come in; the rules for old, newer, repeated and contradicting parts hold; and the outside
controller example (zenoh and the standard library only) joins parts the same way.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import re
import sys
import types

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import REPO
from turnpath_hil.bus import decode, encode
from turnpath_hil.bus.messages import ArcSegmentMsg, LineSegmentMsg, PathMessage, PathPart
from turnpath_hil.bus.paging import PathAssembler, assemble, path_parts
from turnpath_hil.errors import MessageError
from turnpath_hil.limits import PATH_PART_BYTES

SETTINGS = settings(
    derandomize=True,
    deadline=None,
    database=None,
    max_examples=40,
    suppress_health_check=[HealthCheck.too_slow],
)
coord = st.floats(min_value=-1e5, max_value=1e5, allow_nan=False)
point = st.tuples(coord, coord)
segment = st.one_of(
    st.builds(LineSegmentMsg, point, point),
    st.builds(
        ArcSegmentMsg, point, st.floats(0.01, 10.0), st.floats(-math.pi, math.pi), st.floats(-6.0, 6.0)
    ),
)


@st.composite
def paths(draw: st.DrawFn, seq: int | None = None) -> PathMessage:
    segments = tuple(draw(st.lists(segment, max_size=120)))
    return PathMessage(
        seq=draw(st.integers(0, 2**53)) if seq is None else seq,
        goal_seq=draw(st.integers(0, 2**53)),
        status="ok" if segments else "no_path",
        reason="" if segments else "goal_blocked",
        start=draw(point),
        goal=draw(point),
        safety_radius=0.22,
        length=draw(st.floats(0, 1e6)),
        min_clearance=0.22,
        planning_ms=draw(st.floats(0, 1e5)),
        turning_points=tuple(draw(st.lists(point, max_size=60))),
        segments=segments,
    )


def line_path(seq: int, n: int) -> PathMessage:
    segments = tuple(LineSegmentMsg((float(i), 0.0), (i + 1.0, 0.0)) for i in range(n))
    return PathMessage(seq, 1, "ok", "", (0.0, 0.0), (float(n), 0.0), 0.2, float(n), 0.2, 0.1, (), segments)


@SETTINGS
@given(
    msg=paths(), order=st.randoms(use_true_random=False), budget=st.sampled_from([700, 1200, PATH_PART_BYTES])
)
def test_parts_fit_the_budget_and_join_to_the_path_in_any_order(msg: PathMessage, order, budget: int) -> None:
    parts = list(path_parts(msg, budget=budget))
    assert all(len(encode(p)) <= budget for p in parts)
    assert [p.part for p in parts] == list(range(len(parts))) and {p.parts for p in parts} == {len(parts)}
    assert all(decode(PathPart, encode(p)) == p for p in parts)
    order.shuffle(parts)
    assert assemble(parts) == msg


def test_a_part_too_small_for_one_item_is_an_error() -> None:
    with pytest.raises(ValueError, match="one item does not fit a part of 350 bytes"):
        path_parts(line_path(1, 2), budget=350)


def test_old_repeated_newer_and_interleaved_parts() -> None:
    a, b, c = (path_parts(line_path(seq, 60)) for seq in (10, 11, 12))
    assert len(a) == len(b) == len(c) >= 3
    asm = PathAssembler()
    assert asm.offer(b[0]) is None and asm.assembling_seq == 11
    assert asm.offer(a[1]) is None and asm.assembling_seq == 11  # older than the one being joined: ignored
    assert asm.offer(c[0]) is None and asm.assembling_seq == 12  # newer: b's parts are dropped
    for part in b[1:]:
        assert asm.offer(part) is None  # b is superseded: never completes
    for part in c[1:-1]:
        assert asm.offer(c[0]) is None  # a repeat changes nothing
        assert asm.offer(part) is None
    done = asm.offer(c[-1])
    assert done is not None and done.seq == 12 and asm.held_seq == 12 and asm.assembling_seq == -1
    assert all(asm.offer(p) is None for p in (*a, *b, *c))  # at or below the path held: old
    asm.reset()
    assert asm.held_seq == -1 and assemble(a).seq == 10


def test_a_part_that_contradicts_its_seq_is_rejected() -> None:
    first, second, *rest = path_parts(line_path(5, 60))
    asm = PathAssembler()
    asm.offer(first)
    with pytest.raises(MessageError, match="part 1 disagrees with the others") as info:
        asm.offer(dataclasses.replace(second, segment_count=second.segment_count + 1))
    assert info.value.reason == "bad_value"
    with pytest.raises(MessageError, match="leaves a gap or overlaps"):
        assemble([first, dataclasses.replace(second, first_segment=second.first_segment + 1), *rest])


def test_the_index_rules_are_checked_when_a_part_is_decoded() -> None:
    (part,) = path_parts(line_path(5, 2))
    for changes, detail in (
        ({"part": 1}, "part 1 of 1 parts"),
        ({"segment_count": 1}, "segments 0+2 beyond segment_count 1"),
        ({"first_turning_point": 1}, "turning points 1+0 beyond turning_point_count 0"),
    ):
        with pytest.raises(MessageError, match="^bad_value: " + re.escape(detail)):
            decode(PathPart, encode(dataclasses.replace(part, **changes)))  # type: ignore[arg-type]


def _example(name: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(f"paging_example_{name}", REPO / "examples" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@SETTINGS
@given(msg=paths(), order=st.randoms(use_true_random=False))
def test_the_examples_split_and_join_as_the_product_does(msg: PathMessage, order) -> None:
    planner, controller = _example("external_planner"), _example("external_controller")
    wire = json.loads(encode(msg))
    del wire["v"]
    payloads = planner.path_parts(wire)
    assert [decode(PathPart, p.encode()) for p in payloads] == list(path_parts(msg))
    order.shuffle(payloads)
    joiner = controller.PathParts()
    joined = [joiner.offer(controller.parse_part(p.encode())) for p in payloads]
    whole = [j for j in joined if j is not None]
    assert len(whole) == 1 and joined[-1] is whole[0]
    assert whole[0]["seq"] == msg.seq and whole[0]["status"] == msg.status
    assert [decode(PathMessage, json.dumps({"v": 1, **wire, "segments": whole[0]["segments"]}).encode())] == [
        msg
    ]
