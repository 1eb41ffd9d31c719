"""The 33-byte attachment (docs/design.md, Publishers) and the GIDs derived from tokens."""

from __future__ import annotations

import re
import struct

import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st
from zenoh.ext import Int64, z_deserialize, z_serialize

from turnpath_hil.ros2.attachment import Attachment, gid_of_token

INT64 = st.integers(-(2**63), 2**63 - 1)


def test_layout_is_seq_stamp_gid_length_and_gid() -> None:
    gid = bytes(range(0xA0, 0xB0))
    raw = Attachment(7, 1_700_000_000_123_456_789, gid).encode()
    assert raw == struct.pack("<qq", 7, 1_700_000_000_123_456_789) + b"\x10" + gid
    assert len(raw) == 33


@given(seq=INT64, stamp=INT64, gid=st.binary(min_size=16, max_size=16))
def test_it_is_what_zenohs_own_serializer_writes_for_int64_int64_and_16_bytes(
    seq: int, stamp: int, gid: bytes
) -> None:
    ours = Attachment(seq, stamp, gid).encode()
    assert ours == z_serialize((Int64(seq), Int64(stamp), gid)).to_bytes()
    assert z_deserialize(tuple[Int64, Int64, bytes], zenoh.ZBytes(ours)) == (seq, stamp, gid)
    assert Attachment.decode(ours) == Attachment(seq, stamp, gid)


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (b"", "attachment must be 33 bytes, got 0"),
        (bytes(32), "attachment must be 33 bytes, got 32"),
        (bytes(16) + b"\x18" + bytes(16), "attachment GID length must be 16, got 24"),
    ],
    ids=["empty", "short", "gid_of_24"],
)
def test_bad_attachments_are_refused(raw: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        Attachment.decode(raw)


def test_gid_is_xxh3_128_of_the_token_low_half_first() -> None:
    import xxhash

    token = "@ros2_lv/0/ab/0/1/MP/%/%/n/%odom/nav_msgs::msg::dds_::Odometry_/H/::,10:,:,:,,"
    gid = gid_of_token(token)
    digest = xxhash.xxh3_128(token.encode()).digest()  # canonical form: big-endian, high half first
    assert gid == digest[8:][::-1] + digest[:8][::-1]
    assert gid_of_token(token) == gid and gid_of_token(token + "x") != gid
