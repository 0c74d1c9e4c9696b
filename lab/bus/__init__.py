"""The message bus: the one package of lab that imports zenoh.

``config`` (BusConfig, endpoints, ``joiner``, ``watcher``) and ``credentials`` import no
zenoh, so that configuration and ``lab sim`` never load it; ``session`` opens sessions (zenoh
configuration, authentication, access control, errors); ``subscribers`` puts and takes
samples; ``presence`` tracks liveliness; ``schemas`` serves and fetches topic schemas;
``relay`` opens the hub and copies its bus one way onto a public session for viewers. Names are
imported from their module on first use, so ``import lab.bus.config`` does not load zenoh
while ``from lab.bus import Fifo`` works.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lab.bus.config import (
        BusConfig,
        TlsConfig,
        check_endpoint,
        check_name,
        joiner,
        override,
        viewer_endpoints,
        watcher,
        with_rig,
    )
    from lab.bus.presence import Presence, alive, declare_alive
    from lab.bus.relay import Hub, Relay
    from lab.bus.requests import Request, Requests, ask
    from lab.bus.schemas import fetch_schemas, serve_schemas
    from lab.bus.session import intersects, key_expr, open_session, zenoh_config
    from lab.bus.subscribers import Fifo, Flow, Latest, Publisher, Received, Tap

__all__ = [
    "BusConfig",
    "Fifo",
    "Flow",
    "Hub",
    "Latest",
    "Presence",
    "Publisher",
    "Received",
    "Relay",
    "Request",
    "Requests",
    "Tap",
    "TlsConfig",
    "alive",
    "ask",
    "check_endpoint",
    "check_name",
    "declare_alive",
    "fetch_schemas",
    "intersects",
    "joiner",
    "key_expr",
    "open_session",
    "override",
    "serve_schemas",
    "viewer_endpoints",
    "watcher",
    "with_rig",
    "zenoh_config",
]

_MODULES = (
    "config",
    "session",
    "subscribers",
    "presence",
    "schemas",
    "relay",
    "requests",
)  # zenoh-free one first


def __getattr__(name: str) -> Any:
    """A name of ``__all__``, imported from the first module of the package that has it."""
    if name in __all__:
        for module in _MODULES:
            home = importlib.import_module(f"{__name__}.{module}")
            if hasattr(home, name):
                globals()[name] = value = getattr(home, name)
                return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
