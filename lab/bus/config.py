"""Where a process meets the others of its rig: BusConfig and its endpoints (no zenoh here).

Rendezvous: ``[bus] listen`` (default ``tcp/127.0.0.1:7448``) is the hub endpoint. The
first process of a rig on a machine (``lab up``) listens there; the processes it starts,
and operators' commands, open ``joiner(cfg)``: the same hosts on free ports, connected to
the hub. A second hub on the port fails with a BusError rather than silently joining
another run's loop. 7448, not zenoh's 7447, so that a zenohd on the machine does not clash.
Viewers, who hold no credentials, open ``watcher(cfg)``: connected to the hub's viewer
endpoints (``[bus] viewers``, by default the hub's port + 1: 7449). ``with_rig`` renames the
rig (``--rig``) on the same bus: the credentials stay those of the configured rig, so that
rigs sharing a hub (runs under test names, a replay beside a run) share them.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from lab.bus.credentials import default_path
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
class TlsConfig:
    """``[bus.tls]``: the rig's certificate authority and the certificate with its key that
    every session of the rig shows (PEM files; all three "" for no TLS): lab.bus.session, made
    by lab.bus.certificates."""

    ca: str  # the CA that signed the rig's certificate: links must show one it signed
    certificate: str  # the rig's certificate, one for all its hosts (like its password)
    key: str  # the certificate's private key

    def __post_init__(self) -> None:
        given = [name for name, path in self._named() if path]
        if given and len(given) != 3:
            raise ValueError(f"give ca, certificate and key together (got {', '.join(given)})")

    @property
    def enabled(self) -> bool:
        return bool(self.ca)

    def files(self) -> dict[str, Path]:
        """The three files by key (ca, certificate, key), ``~`` expanded."""
        return {name: Path(path).expanduser() for name, path in self._named()}

    def _named(self) -> tuple[tuple[str, str], ...]:
        return (("ca", self.ca), ("certificate", self.certificate), ("key", self.key))


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Where a process meets the others of its rig, and how it proves it belongs to it."""

    rig: str  # namespace: every key is lab/<rig>/...
    listen: tuple[str, ...]  # zenoh endpoints to listen on; the first process's is the hub
    connect: tuple[str, ...]  # endpoints of peers to connect to (retried until they appear)
    credentials: str  # file of the rig's user:password; "": the rig's own (lab.bus.credentials)
    viewers: Literal["auto"] | tuple[str, ...]  # the hub's endpoints for viewers; auto: port + 1
    tls: TlsConfig  # TLS with the rig's certificates on tls/ endpoints (optional)
    lowlatency: bool = True  # zenoh's lowlatency links between the rig's sessions (lab.bus.session)

    def __post_init__(self) -> None:
        check_name(self.rig, "rig name")
        for endpoint in self.listen:
            check_endpoint(endpoint, listening=True)
        for endpoint in self.connect:
            check_endpoint(endpoint, listening=False)
        if self.viewers != "auto":
            for endpoint in self.viewers:
                check_endpoint(endpoint, listening=True)


def with_rig(cfg: BusConfig, rig: str) -> BusConfig:
    """``cfg`` under the rig name ``rig``, with the configured rig's credentials; ValueError
    if ``rig`` is not a name."""
    keys = cfg.credentials or str(default_path(cfg.rig))
    return dataclasses.replace(cfg, rig=rig, credentials=keys)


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

    It listens on the hub's hosts (any free port), where the rig's other peers reach it, and
    reaches a hub that listens on every interface (``0.0.0.0``) through loopback. Every link
    is authenticated, whatever its interface (``lab.bus.session``).
    """
    listen = {}  # an ordered set
    for endpoint in cfg.listen:
        split = _ip_endpoint(endpoint)
        if split is not None:
            proto, host, _ = split
            listen[f"{proto}/{host}:0"] = None
    connect = _reach(cfg.listen)
    return dataclasses.replace(
        cfg, listen=tuple(listen), connect=tuple(dict.fromkeys((*cfg.connect, *connect)))
    )


def viewer_endpoints(cfg: BusConfig) -> tuple[str, ...]:
    """Where the hub of ``cfg`` listens for viewers: ``[bus] viewers``, or (auto) each IP
    endpoint of ``[bus] listen`` on the next port (a free port for a free port), over TCP for
    a TLS hub (viewers hold no secret and need none: what the relay gives is public)."""
    if cfg.viewers != "auto":
        return cfg.viewers
    out = []
    for endpoint in cfg.listen:
        split = _ip_endpoint(endpoint)
        if split is not None:
            proto, host, port = split
            if port == 65535:
                raise BusError(f"viewers: no port after {endpoint}; set [bus] viewers")
            out.append(f"{'tcp' if proto == 'tls' else proto}/{host}:{port + 1 if port else 0}")
    return tuple(out)


def watcher(cfg: BusConfig) -> BusConfig:
    """The bus of a viewer on this machine: no listener, connected to the hub's viewer endpoints."""
    return dataclasses.replace(cfg, listen=(), connect=_reach(viewer_endpoints(cfg)))


def _ip_endpoint(endpoint: str) -> tuple[str, str, int] | None:
    """(protocol, host, port) of an IP endpoint, or None for any other (checked) endpoint."""
    m = _ENDPOINT.fullmatch(endpoint)
    host = _HOST_PORT.fullmatch(m["address"]) if m and m["proto"] in _IP_PROTOCOLS else None
    return (m["proto"], host["host"], int(host["port"])) if m and host else None


def _reach(endpoints: Iterable[str]) -> tuple[str, ...]:
    """How this machine connects to ``endpoints``: an any-address host through loopback."""
    out = {}
    for endpoint in endpoints:
        split = _ip_endpoint(endpoint)
        if split is None:
            out[endpoint] = None
        else:
            proto, host, port = split
            out[f"{proto}/{_LOOPBACK.get(host, host)}:{port}"] = None
    return tuple(out)
