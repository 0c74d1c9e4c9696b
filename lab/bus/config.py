"""Where a process meets the others of its rig: BusConfig and its endpoints (no zenoh here).

Rendezvous: ``[bus] listen`` (default ``tcp/127.0.0.1:7448``) is the hub endpoint. The
first process of a rig on a machine (``lab up``, or a lone ``lab daemon``) listens there;
the processes it starts open ``joiner(cfg)``: the same hosts on free ports, connected to
the hub. A second hub on the port fails with a BusError rather than silently joining
another run's loop. 7448, not zenoh's 7447, so that a zenohd on the machine does not clash.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable
from dataclasses import dataclass

from lab.errors import BusError

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
_ENDPOINT = re.compile(r"(?P<proto>[a-z][a-z0-9+-]*)/(?P<address>[^?#]+)([?#].*)?")
_HOST_PORT = re.compile(r"(?P<host>\[[^\]]+\]|[^:\[\]]+):(?P<port>[0-9]+)")
_IP_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
_LOOPBACK = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]"}  # how this machine reaches an any-address hub


def check_name(name: str, what: str) -> None:
    """Raise ValueError unless ``name`` is one key chunk: letters, digits, ``_ . -``."""
    if not _NAME.fullmatch(name):
        raise ValueError(
            f"{what} {name!r}: use letters, digits, '_', '.', '-' (no '/' or wildcards)"
        )


def check_endpoint(endpoint: str, *, listening: bool) -> None:
    """Raise ValueError with a one-line message unless ``endpoint`` is a zenoh endpoint.

    IP protocols need ``host:port``; port 0 (any free port) is only valid for listening.
    """
    m = _ENDPOINT.fullmatch(endpoint)
    if m is None:
        raise ValueError(
            f"endpoint {endpoint!r}: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7448"
        )
    if m["proto"] in _IP_PROTOCOLS:
        hp = _HOST_PORT.fullmatch(m["address"])
        if hp is None:
            raise ValueError(f"endpoint {endpoint!r}: expected host:port after {m['proto']}/")
        low = 0 if listening else 1
        if not low <= int(hp["port"]) <= 65535:
            raise ValueError(f"endpoint {endpoint!r}: port must be in {low}..65535")


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Where a process meets the others of its rig, and who may write to it."""

    rig: str  # namespace: every key is lab/<rig>/...
    listen: tuple[str, ...]  # zenoh endpoints to listen on; the first process's is the hub
    connect: tuple[str, ...]  # endpoints of peers to connect to (retried until they appear)
    trusted_interfaces: tuple[str, ...]  # NIC names whose peers may write; others only observe

    def __post_init__(self) -> None:
        check_name(self.rig, "rig name")
        for endpoint in self.listen:
            check_endpoint(endpoint, listening=True)
        for endpoint in self.connect:
            check_endpoint(endpoint, listening=False)
        for name in self.trusted_interfaces:
            if not name or name != name.strip():
                raise ValueError(f"trusted_interfaces: {name!r} is not an interface name")


def override(
    cfg: BusConfig, listen: Iterable[str] | None = None, connect: Iterable[str] | None = None
) -> BusConfig:
    """Apply ``--listen`` (replaces cfg.listen) and ``--connect`` (adds to cfg.connect)."""
    try:
        return dataclasses.replace(
            cfg,
            listen=cfg.listen if listen is None else tuple(listen),
            connect=tuple(dict.fromkeys((*cfg.connect, *(connect or ())))),
        )
    except ValueError as exc:
        raise BusError(str(exc)) from None


def joiner(cfg: BusConfig) -> BusConfig:
    """The bus of a process joining the hub at ``cfg.listen`` from this machine.

    It listens on loopback only (any free port) and reaches a hub that listens on every
    interface (``0.0.0.0``) through loopback: links over ``lo`` are trusted, so the daemons of
    a run write to each other even when the hub is open to the network, and peers elsewhere
    reach them only through the hub, which routes (``lab up`` opens it as a router).
    """
    listen, connect = {}, {}  # ordered sets
    for endpoint in cfg.listen:
        m = _ENDPOINT.fullmatch(endpoint)
        host = _HOST_PORT.fullmatch(m["address"]) if m and m["proto"] in _IP_PROTOCOLS else None
        if m and host:
            address = _LOOPBACK.get(host["host"], host["host"])
            listen[f"{m['proto']}/{'[::1]' if address.startswith('[') else '127.0.0.1'}:0"] = None
            connect[f"{m['proto']}/{address}:{host['port']}"] = None
        else:
            connect[endpoint] = None
    return dataclasses.replace(
        cfg, listen=tuple(listen), connect=tuple(dict.fromkeys((*cfg.connect, *connect)))
    )
