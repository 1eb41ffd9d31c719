"""The one number rule (docs/protocol.md, "Numbers"): the codec does what the doc's table says.

Integers: integer literals only, 0 to 2^53 unless the field says; floats: any JSON number,
integer literals included, finite, within ±1e9 unless the field says.
"""

from __future__ import annotations

import json
import re

import pytest

from tests.conftest import REPO
from turnpath_hil import limits
from turnpath_hil.bus import decode, encode
from turnpath_hil.bus.messages import Clock, ControllerStatus, Odometry, PathPart, StepRequest, WheelCommand
from turnpath_hil.errors import MessageError

DOC = (REPO / "docs" / "protocol.md").read_text()
NUMBERS = DOC.split("### Numbers", 1)[1].split("\n## ", 1)[0]


def reason(cls: type, doc: dict) -> str | None:
    try:
        decode(cls, json.dumps({"v": 1, **doc}).encode())
    except MessageError as exc:
        return exc.reason
    return None


def status(**changes: object) -> dict:
    base = {
        "tick": 0,
        "mode": "idle",
        "segment_index": -1,
        "cross_track_m": 0.0,
        "heading_error_rad": 0.0,
        "distance_to_goal_m": -1.0,
        "path_seq": -1,
    }
    return {**base, **changes}


def test_the_doc_states_the_limits_of_the_code() -> None:
    assert f"2^53 = {limits.MAX_INT}" in NUMBERS
    assert limits.MAX_ABS_FLOAT == 1e9 and "−1e9 to 1e9" in NUMBERS
    assert re.search(r"`Clock.wall` 0 to 1e11", NUMBERS)
    low, high = Clock.__dataclass_fields__["wall"].metadata["range"]
    assert (low, high) == (0.0, 1e11)
    assert StepRequest.__dataclass_fields__["n"].metadata["range"] == (1, 1_000_000)
    assert ControllerStatus.__dataclass_fields__["segment_index"].metadata["range"] == (-1, 2**31)
    assert ControllerStatus.__dataclass_fields__["path_seq"].metadata["range"] == (-1, 2**53)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (0, None),
        (1_797_069_600_250_000, None),  # the planner's seq: a microsecond time
        (2**53, None),
        (2**53 + 1, "out_of_range"),
        (-1, None),  # path_seq: no path yet
        (-2, "out_of_range"),
        (3.0, "bad_type"),  # 3.0 is a float literal, not an integer
        (1e3, "bad_type"),
        (True, "bad_type"),
        ("3", "bad_type"),
    ],
    ids=repr,
)
def test_an_integer_field_takes_integer_literals_up_to_2_53(value: object, expected: str | None) -> None:
    assert reason(ControllerStatus, status(path_seq=value)) == expected


def test_tick_and_seq_at_2_53_round_trip_through_every_integer_field() -> None:
    top = 2**53
    odom = decode(Odometry, encode(Odometry(top, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
    assert odom.tick == top
    assert reason(ControllerStatus, status(tick=top, path_seq=top)) is None
    assert reason(ControllerStatus, status(tick=top + 1)) == "out_of_range"


@pytest.mark.parametrize(
    ("literal", "expected"),
    [
        ("0", None),  # what C's %g prints for 0.0
        ("3", None),
        ("-2", None),
        ("1e9", None),
        ("-1e9", None),
        ("1000000001", "out_of_range"),
        ("1e400", "not_finite"),  # beyond a double: Python reads it as inf
        ("1" + "0" * 400, "out_of_range"),  # an integer literal beyond a double
        ("NaN", "not_finite"),
        ("Infinity", "not_finite"),
        ("-Infinity", "not_finite"),
        ("true", "bad_type"),
        ('"1.5"', "bad_type"),
    ],
)
def test_a_float_field_takes_any_finite_number_in_range(literal: str, expected: str | None) -> None:
    raw = (
        '{"v":1,"tick":0,"mode":"idle","segment_index":-1,"cross_track_m":' + literal + ","
        '"heading_error_rad":0,"distance_to_goal_m":-1,"path_seq":-1}'
    )
    try:
        msg = decode(ControllerStatus, raw.encode())
    except MessageError as exc:
        assert exc.reason == expected
    else:
        assert expected is None
        assert type(msg.cross_track_m) is float and msg.cross_track_m == float(literal)


def test_integer_literals_in_float_fields_decode_as_floats() -> None:
    cmd = decode(WheelCommand, b'{"v":1,"tick":7,"left_rad_s":0,"right_rad_s":3}')
    assert cmd == WheelCommand(7, 0.0, 3.0) and type(cmd.left_rad_s) is float
    assert reason(WheelCommand, {"tick": 7, "left_rad_s": 1001, "right_rad_s": 0}) == "out_of_range"
    assert reason(Clock, {"tick": 0, "t": 0, "wall": 1_797_069_600}) is None  # a Unix time, beyond 1e9


def test_a_path_part_carries_a_microsecond_seq_exactly() -> None:
    text = DOC.split("<!-- example: PathPart -->", 1)[1].split("```json\n", 1)[1].split("```", 1)[0]
    part = decode(PathPart, text.encode())
    assert part.seq == 1_797_069_600_250_003 and int(float(part.seq)) == part.seq  # exact as a double
    assert b'"seq":1797069600250003,' in encode(part)  # printed as an integer, never 1.79707e+15
