"""The attachment rmw_zenoh puts on every sample, and the GIDs of our entities.

``docs/design.md`` (Publishers) and ``attachment_helpers.cpp`` of ``ros2/rmw_zenoh``: the
attachment is written with Zenoh's serializer (``zenoh::ext::Serializer``) as

=======  ===================================================  ========================
bytes    field                                                encoding
=======  ===================================================  ========================
0..7     sequence number (per publisher, from 1)              int64, little-endian
8..15    source timestamp: ns since the Unix epoch            int64, little-endian
16       length of the GID, always 16                         LEB128 varint: ``0x10``
17..32   publisher GID                                        16 raw bytes
=======  ===================================================  ========================

An rmw_zenoh subscription drops a sample without one ("Unable to obtain attachment"), so the
bridge sends it on every put and, as strict as rmw_zenoh, drops incoming samples that lack it.

An entity's GID is the 128-bit XXH3 hash of its liveliness token, low 64 bits first, each half in
little-endian byte order (``liveliness::Entity``'s constructor), so ``ros2 topic info -v`` and the
attachment name the same GID.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = ["ATTACHMENT_BYTES", "GID_BYTES", "Attachment", "gid_of_token"]

GID_BYTES = 16
ATTACHMENT_BYTES = 8 + 8 + 1 + GID_BYTES
_HEAD = struct.Struct("<qqB")
_INT64 = (-(2**63), 2**63 - 1)


@dataclass(frozen=True)
class Attachment:
    """One sample's attachment.

    >>> a = Attachment(1, 2, bytes(range(16)))
    >>> a.encode().hex()
    '0100000000000000020000000000000010000102030405060708090a0b0c0d0e0f'
    >>> Attachment.decode(a.encode()) == a
    True
    """

    sequence_number: int
    source_timestamp_ns: int  # [ns] since the Unix epoch (wall clock of the sender)
    gid: bytes

    def __post_init__(self) -> None:
        for name in ("sequence_number", "source_timestamp_ns"):
            value = getattr(self, name)
            if not _INT64[0] <= value <= _INT64[1]:
                raise ValueError(f"{name} must fit an int64, got {value}")
        if len(self.gid) != GID_BYTES:
            raise ValueError(f"gid must be {GID_BYTES} bytes, got {len(self.gid)}")

    def encode(self) -> bytes:
        return _HEAD.pack(self.sequence_number, self.source_timestamp_ns, GID_BYTES) + bytes(self.gid)

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        """Strict: exactly 33 bytes with a GID length of 16, else ValueError saying what is wrong."""
        if len(data) != ATTACHMENT_BYTES:
            raise ValueError(f"attachment must be {ATTACHMENT_BYTES} bytes, got {len(data)}")
        seq, stamp, gid_len = _HEAD.unpack_from(data)
        if gid_len != GID_BYTES:
            raise ValueError(f"attachment GID length must be {GID_BYTES}, got {gid_len}")
        return cls(seq, stamp, bytes(data[_HEAD.size :]))


def gid_of_token(token: str) -> bytes:
    """The GID rmw_zenoh derives from a liveliness token (needs ``xxhash``, in the ``ros2`` extra)."""
    import xxhash  # lazily: only the bridge needs it

    return int(xxhash.xxh3_128_intdigest(token.encode())).to_bytes(GID_BYTES, "little")
