"""The bus: Zenoh sessions with safe defaults, key names, and the typed wire messages.

The session helpers are imported lazily (PEP 562), so code that only needs the message types and
their codec (the in-process :func:`turnpath_hil.simulate`, recordings) does not load zenoh.
"""

from typing import Any

from turnpath_hil.bus import messages
from turnpath_hil.bus.codec import SCHEMA_VERSION, RejectCounter, decode, encode
from turnpath_hil.bus.keys import Keys

__all__ = [
    "DEFAULT_ENDPOINT",
    "SCHEMA_VERSION",
    "BusConfig",
    "Keys",
    "RejectCounter",
    "add_bus_arguments",
    "bus_config_from_args",
    "close_bounded",
    "decode",
    "encode",
    "keys_from_args",
    "messages",
    "open_session",
]

_SESSION = {
    "DEFAULT_ENDPOINT",
    "BusConfig",
    "add_bus_arguments",
    "bus_config_from_args",
    "close_bounded",
    "keys_from_args",
    "open_session",
}


def __getattr__(name: str) -> Any:
    if name in _SESSION:
        from turnpath_hil.bus import session

        return getattr(session, name)
    raise AttributeError(f"module 'turnpath_hil.bus' has no attribute {name!r}")
