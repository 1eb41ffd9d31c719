"""The bus: Zenoh sessions with safe defaults, key names, and the typed wire messages."""

from turnpath_hil.bus import messages
from turnpath_hil.bus.codec import SCHEMA_VERSION, RejectCounter, decode, encode
from turnpath_hil.bus.keys import Keys
from turnpath_hil.bus.session import (
    DEFAULT_ENDPOINT,
    BusConfig,
    add_bus_arguments,
    bus_config_from_args,
    close_bounded,
    keys_from_args,
    open_session,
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
