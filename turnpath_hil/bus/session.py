"""Opening and closing Zenoh sessions with the product's safe defaults.

Safe default: loopback only, multicast and gossip scouting off. A process that is given
``--listen`` endpoints runs in peer mode and accepts connections there; one that is not runs in
client mode and only connects out (so it opens no listening socket at all). ``--zenoh-config FILE``
replaces all of this with Zenoh's own JSON5 configuration, for TLS, access control or other networks.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from turnpath_hil.errors import Interrupted, NodeError

__all__ = [
    "DEFAULT_ENDPOINT",
    "BusConfig",
    "close_bounded",
    "listening_endpoints",
    "open_session",
    "zenoh_config",
]

log = logging.getLogger(__name__)

#: Where the simulator listens and the other parts connect when nobody says otherwise.
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_log_ready = False


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: Path | None = None
    connect_timeout_s: float | None = None  # client mode: None retries for ever, else open fails after it

    @property
    def mode(self) -> str:
        return "peer" if self.listen else "client"


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The zenoh.Config for ``cfg``: the user's file, or loopback endpoints with scouting off."""
    if cfg.config_file is not None:
        try:
            return zenoh.Config.from_file(str(cfg.config_file))
        except Exception as exc:  # zenoh raises its own ZError for any bad file
            raise NodeError(f"{cfg.config_file}: cannot use Zenoh config: {exc}") from None
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # A client retries its router for ever instead of failing at start: peers may start in any order.
    if any(_port_zero(e) for e in cfg.listen):
        # The OS picks the port; the session reads what it got from its own admin space
        # (read-only), see listening_endpoints().
        conf.insert_json5("adminspace/enabled", "true")
        conf.insert_json5("adminspace/permissions", '{"read": true, "write": false}')
    if cfg.mode == "client":
        timeout_ms = -1 if cfg.connect_timeout_s is None else int(cfg.connect_timeout_s * 1000)
        conf.insert_json5("connect/timeout_ms", str(timeout_ms))
        conf.insert_json5("connect/exit_on_failure", "false")
    return conf


def close_bounded(session: zenoh.Session, timeout_s: float = 1.0) -> bool:
    """Close ``session`` but never wait longer than ``timeout_s`` (a hung peer can block close)."""
    done = threading.Event()

    def run() -> None:
        try:
            session.close()
        except Exception as exc:  # closing twice or after a crash of the runtime: nothing left to do
            log.debug("zenoh close: %s", exc)
        finally:
            done.set()

    threading.Thread(target=run, name="zenoh-close", daemon=True).start()
    if not done.wait(timeout_s):
        log.warning("zenoh session did not close within %.1f s; leaving it to process exit", timeout_s)
        return False
    return True


def _port_zero(endpoint: str) -> bool:
    """``tcp/127.0.0.1:0`` style: let the OS choose the port."""
    return endpoint.startswith(("tcp/", "tls/", "udp/", "quic/")) and endpoint.split("#")[0].endswith(":0")


def listening_endpoints(session: zenoh.Session, timeout_s: float = 2.0) -> list[str]:
    """The endpoints ``session`` really listens on (a ``:0`` port resolved to the one the OS gave).

    Needs the session's admin space, which :func:`zenoh_config` switches on (read-only) exactly
    when a listen endpoint has port 0.
    """
    zid = str(session.zid())
    for reply in session.get(f"@/{zid}/*", timeout=timeout_s):
        if reply.ok is None or str(reply.ok.key_expr).count("/") != 2:
            continue
        try:
            data = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            continue
        if isinstance(data, dict) and isinstance(data.get("locators"), list):
            return [str(x) for x in data["locators"]]
    raise NodeError("the Zenoh session did not report its listening endpoints")


def _open(conf: zenoh.Config, stop: threading.Event | None) -> zenoh.Session:
    """``zenoh.open``, but a set ``stop`` event ends the wait at once (SIGTERM during a pending
    first connection: the handler only sets the event, and the main thread must be free to see it)."""
    if stop is None:
        return zenoh.open(conf)
    box: list[Any] = []
    done = threading.Event()

    def run() -> None:
        try:
            box.append(zenoh.open(conf))
        except Exception as exc:  # handed to the waiting thread
            box.append(exc)
        finally:
            done.set()

    threading.Thread(target=run, name="zenoh-open", daemon=True).start()
    while not done.wait(0.05):
        if stop.is_set():
            raise Interrupted("stopped while the Zenoh session was still connecting")
    if isinstance(box[0], Exception):
        raise box[0]
    return box[0]


@contextmanager
def open_session(
    cfg: BusConfig, close_timeout_s: float = 1.0, stop: threading.Event | None = None
) -> Iterator[zenoh.Session]:
    """Open a Zenoh session for ``cfg`` and close it (bounded) on every way out.

    With ``stop``, setting the event while the first connection is still pending raises
    :class:`~turnpath_hil.errors.Interrupted` at once (the half-open session is left to process
    exit, which the caller is about to do).
    """
    global _log_ready
    if not _log_ready:
        zenoh.init_log_from_env_or("error")
        _log_ready = True
    try:
        session = _open(zenoh_config(cfg), stop)
    except (NodeError, Interrupted):
        raise
    except Exception as exc:
        raise NodeError(
            f"cannot open Zenoh session (listen={list(cfg.listen)}, connect={list(cfg.connect)}): {exc}"
        ) from None
    try:
        yield session
    finally:
        close_bounded(session, close_timeout_s)
