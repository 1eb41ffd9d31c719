"""The bus: Zenoh sessions with safe defaults, key names, and the typed wire messages.

The session helpers are imported on first use (PEP 562), so that the pure parts of the bus (keys,
messages, codec) can be used without loading zenoh: the simulator core ``turnpath_hil.sim.loop``
decodes and counts with them and must stay free of the network (tests/sim/test_loop.py).
"""

from typing import TYPE_CHECKING, Any

from turnpath_hil.bus import messages
from turnpath_hil.bus.codec import SCHEMA_VERSION, RejectCounter, decode, encode
from turnpath_hil.bus.keys import Keys

if TYPE_CHECKING:
    from turnpath_hil.bus.session import (
        DEFAULT_ENDPOINT,
        BusConfig,
        add_bus_arguments,
        bus_config_from_args,
        close_bounded,
        keys_from_args,
        open_session,
    )

_FROM_SESSION = frozenset(
    {
        "DEFAULT_ENDPOINT",
        "BusConfig",
        "add_bus_arguments",
        "bus_config_from_args",
        "close_bounded",
        "keys_from_args",
        "open_session",
    }
)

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


def __getattr__(name: str) -> Any:
    if name in _FROM_SESSION:
        from turnpath_hil.bus import session

        return getattr(session, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
