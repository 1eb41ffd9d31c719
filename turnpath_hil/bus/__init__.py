"""The bus: Zenoh sessions with safe defaults, key names, and the typed wire messages.

Every name is imported lazily (PEP 562): code that only needs key names (the launcher's first
steps) loads neither the message types nor zenoh, and code that only needs the message types and
their codec (the in-process :func:`turnpath_hil.simulate`, recordings) does not load zenoh.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from turnpath_hil.bus import messages
    from turnpath_hil.bus.codec import SCHEMA_VERSION, RejectCounter, decode, encode
    from turnpath_hil.bus.keys import Keys
    from turnpath_hil.bus.session import (
        DEFAULT_ENDPOINT,
        BusConfig,
        close_bounded,
        open_session,
    )

__all__ = [
    "DEFAULT_ENDPOINT",
    "SCHEMA_VERSION",
    "BusConfig",
    "Keys",
    "RejectCounter",
    "close_bounded",
    "decode",
    "encode",
    "messages",
    "open_session",
]

_HOME = {
    "SCHEMA_VERSION": "codec",
    "RejectCounter": "codec",
    "decode": "codec",
    "encode": "codec",
    "Keys": "keys",
    "DEFAULT_ENDPOINT": "session",
    "BusConfig": "session",
    "close_bounded": "session",
    "open_session": "session",
}


def __getattr__(name: str) -> Any:
    if name == "messages":
        return importlib.import_module("turnpath_hil.bus.messages")
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'turnpath_hil.bus' has no attribute {name!r}")
    return getattr(importlib.import_module(f"turnpath_hil.bus.{home}"), name)
