"""Opening a zenoh session for a BusConfig: its zenoh configuration, access control, errors.

Every process is a zenoh peer: no router, multicast scouting off, gossip on, so peers
that connect to one endpoint learn each other and form a direct mesh (the hub of ``lab up``
is a router; of two peers, the one with the greater id connects: ``GOSSIP``).

Authentication: a rig's sessions hold its credentials (``lab.bus.credentials``) and use
zenoh's user/password authentication, so every session refuses a link from anyone who does
not prove the rig's password, whatever the interface or address. The access control (zenoh
ACL, default deny) grants every message to the subject ``usernames: [the rig's user]``.
zenoh's check is one way: the side that accepts a link learns the other's user name, the
side that opened it learns none. So a session that connects to others (every joiner) also
grants the links it opened, which reach only its configured hub and the peers that hub's
authenticated mesh told it of; the hub opens no link and grants the rig's user alone. Every
link is thus checked by user name at the end that accepted it, never by its interface.

TLS is optional: with ``[bus.tls]`` set (lab.bus.certificates makes the files) and ``tls/``
endpoints, every link of the rig's sessions is mutual TLS with the rig's certificate, so a
link must also show a certificate the rig's CA signed; user/password authentication and the
policy stay as above. Viewers keep TCP (``bus.viewer_endpoints``).

Viewers hold no credentials, so they cannot link to the rig's sessions at all: they are
clients of the hub's ``public`` session, on ``[bus] viewers``, which ``lab.bus.relay``
feeds one way. A ``public`` session accepts only subscriptions, liveliness watches and
schema queries from its links; a ``read_only`` session (a viewer) sends nothing else.
"""

from __future__ import annotations

import json
import os
import re
import socket
import time
from collections.abc import Iterable
from types import TracebackType
from typing import Any, Self

import zenoh

from lab.bus import credentials
from lab.bus.config import BusConfig, TlsConfig, override
from lab.bus.credentials import Credentials
from lab.bus.schemas import SCHEMA_PREFIX
from lab.core.messages import LOOP, NAMESPACE
from lab.errors import BusError, ConfigError, NoHub

CLIENT_RETRY_S = 0.25  # how often a viewer tries again to reach the hub
REFUSED_TRIES = 2  # a viewer's opens refused by a listening endpoint before it says so
PROBE_S = 1.0  # how long a viewer waits for a TCP endpoint to accept, to tell refused from absent
RUNTIME = (
    "(app:(worker_threads:1),tx:(worker_threads:1),"
    "rx:(handover:app),net:(handover:app),acc:(handover:app))"
)
"""zenoh's runtime pools for every lab process unless ``$ZENOH_RUNTIME`` says otherwise: one
app and one tx worker, the rest handed over to app. Fewer threads wake on the loop's CPU;
BENCHMARKS.md has the runs that chose it."""
GOSSIP = {"peer": {"to_router": "always", "to_peer": "greater-zid"}}
"""Of two peers that learn of each other, only the one with the greater zenoh id connects: when
both did at once, zenoh could close both links (measured with authentication: 6 of 12 meshes
of three peers lacked a link, none of 12 like this), so each peer must listen where the
others reach it (``bus.joiner``)."""
LOWLATENCY = {"lowlatency": True, "qos": {"enabled": False}}
"""zenoh's ``transport.unicast`` for lowlatency links: a put writes from the calling thread,
with no priorities (``[bus] lowlatency``; BENCHMARKS.md has the runs that chose it)."""
_RUST_LOCATION = re.compile(r" at /\S+\.rs:\d+\.?")
_BIND_ERROR = re.compile(r"bound to (?P<endpoint>\S+): \[.*?: (?P<reason>[^\[\]]*?) \(os error")
_ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
_OBSERVE = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")


def one_line(exc: zenoh.ZError) -> str:
    """A zenoh error's message on one line, without the Rust source location."""
    return " ".join(_RUST_LOCATION.sub("", str(exc)).split())


def key_expr(text: str) -> str:
    """``text`` as a canonical key expression (``a/**/**`` -> ``a/**``); BusError if invalid."""
    try:
        return str(zenoh.KeyExpr.autocanonize(text))
    except zenoh.ZError as exc:
        raise BusError(one_line(exc)) from None


def intersects(a: str, b: str) -> bool:
    """Whether some key matches both key expressions ``a`` and ``b`` (both valid)."""
    return bool(zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)))


def _allow(rule_id: str, flow: str, messages: Iterable[str], keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": [*messages],
        "key_exprs": keys,
    }


def _rig_policy(user: str, opens_links: bool) -> dict[str, Any]:
    """Everything for the rig's user, and for the links this session opened if it opens any."""
    keys = ["**", f"{NAMESPACE}/*/{LOOP}/**"]  # no wildcard matches the loop's verbatim chunk
    rules = [_allow(f"all {flow}", flow, _ALL_MESSAGES, keys) for flow in ("ingress", "egress")]
    subjects: list[dict[str, Any]] = [{"id": "rig", "usernames": [user]}]
    if opens_links:  # zenoh names no user on the links a session opened: see the docstring
        subjects.append({"id": "opened"})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": [{"rules": [r["id"] for r in rules], "subjects": [s["id"] for s in subjects]}],
    }


def _tls(tls: TlsConfig, *, read_only: bool, public: bool) -> dict[str, Any]:
    """zenoh's TLS link settings for ``tls`` (files expanded, unchecked). A rig's session
    shows the rig's certificate both ways and takes only links that show one the rig's CA
    signed (mutual TLS); the public side shows it to viewers and asks them none; a viewer
    checks it. Names are not checked: the certificate is the rig's, not a host's."""
    ca, cert, key = (str(path) for path in tls.files().values())
    out: dict[str, Any] = {"root_ca_certificate": ca, "verify_name_on_connect": False}
    if not read_only:
        out |= {"listen_certificate": cert, "listen_private_key": key, "enable_mtls": not public}
    if not (read_only or public):
        out |= {"connect_certificate": cert, "connect_private_key": key}
    return out


def _check_readable(tls: TlsConfig) -> None:
    """ConfigError (one line) naming the first file of ``tls`` that cannot be read."""
    for name, path in tls.files().items():
        try:
            path.read_bytes()
        except OSError as exc:
            raise ConfigError(f"bus.tls.{name}: cannot read {path}: {exc.strerror}") from None


def _view_policy(read_only: bool) -> dict[str, Any]:
    """All flows one way, only observing the other: a viewer's (read_only) or the hub's public
    side's, whose links may subscribe, watch liveliness and query schemas, nothing else."""
    open_flow, observe_flow = ("ingress", "egress") if read_only else ("egress", "ingress")
    # every rig's schemas, asked for as lab/<rig>/schema/** or, by a viewer that does not
    # know the rigs yet, lab/**/schema/** (an ACL key must include the query's whole key)
    schemas = f"{NAMESPACE}/**/{SCHEMA_PREFIX}**"
    rules = [
        _allow("all", open_flow, _ALL_MESSAGES, ["**"]),
        _allow("observe", observe_flow, _OBSERVE, ["**"]),
        _allow("schemas", observe_flow, ["query"], [schemas]),
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": "anyone"}],
        "policies": [{"rules": ["all", "observe", "schemas"], "subjects": ["anyone"]}],
    }


def zenoh_config(
    cfg: BusConfig,
    credentials: Credentials | None,
    *,
    read_only: bool = False,
    public: bool = False,
    router: bool = False,
) -> dict[str, Any]:
    """The zenoh configuration (as JSON data) that ``open_session`` uses for ``cfg``.

    ``credentials`` are required unless the session is ``read_only`` or ``public``, which
    authenticate nothing and are never given any; a ``public`` session connects nowhere.
    """
    conf: dict[str, Any] = {
        "mode": "router" if router or public else "client" if read_only else "peer",
        "listen": {"endpoints": list(cfg.listen)},
        "connect": {"endpoints": [] if public else list(cfg.connect)},  # public: viewers come
        "scouting": {"multicast": {"enabled": False}, "gossip": {"autoconnect_strategy": GOSSIP}},
        "timestamping": {"enabled": True},
    }
    if router or public:  # a router waits scouting's delay (500 ms) at open, for no one here
        conf["scouting"]["delay"] = 0
    if cfg.tls.enabled:
        conf["transport"] = {"link": {"tls": _tls(cfg.tls, read_only=read_only, public=public)}}
    if read_only or public:
        conf["access_control"] = _view_policy(read_only)
        return conf
    if credentials is None:
        raise ValueError("an authenticated session needs credentials")
    conf.setdefault("transport", {})["auth"] = {
        "usrpwd": {
            "user": credentials.user,
            "password": credentials.password,
            "dictionary_file": str(credentials.path),
        }
    }
    if cfg.lowlatency:  # a link has it only if both ends ask; a peer without it still links
        conf["transport"]["unicast"] = LOWLATENCY
    conf["access_control"] = _rig_policy(credentials.user, opens_links=bool(cfg.connect))
    return conf


def open_session(
    cfg: BusConfig,
    listen: Iterable[str] | None = None,
    connect: Iterable[str] | None = None,
    *,
    read_only: bool = False,
    public: bool = False,
    router: bool = False,
    wait_s: float = 0.0,
) -> zenoh.Session:
    """Open a session (use it as a context manager); errors are one-line BusErrors.

    ``listen`` replaces ``cfg.listen``, ``connect`` adds to ``cfg.connect``. By default the
    session authenticates with the rig's credentials (made on first use: ConfigError if they
    cannot be read). ``router`` makes the hub, which forwards between the sessions linked to it
    (peers do not forward); ``public`` the hub's side for viewers (a router without
    credentials that accepts only observation); ``read_only`` a viewer that cannot write,
    opened as a zenoh client (a peer viewer that listens on loopback only, or not at all,
    receives nothing routed from a remote hub; a client does). A peer's unreachable
    ``connect`` endpoints are retried in the background; a client retries for up to
    ``wait_s`` seconds, then fails.
    """
    cfg = override(cfg, listen, connect)
    creds = None if read_only or public else credentials.load(cfg.credentials, cfg.rig)
    if cfg.tls.enabled:
        _check_readable(cfg.tls)
    conf = json.dumps(zenoh_config(cfg, creds, read_only=read_only, public=public, router=router))
    os.environ.setdefault("ZENOH_RUNTIME", RUNTIME)  # read when the first session opens
    deadline = time.monotonic() + wait_s
    refused = 0  # failed opens in a row while an endpoint answers: its listener refuses us
    while True:
        try:
            return zenoh.open(zenoh.Config.from_json5(conf))
        except zenoh.ZError as exc:
            text = one_line(exc)
            unreachable = read_only and text.startswith("Unable to connect")
            answering = [e for e in cfg.connect if unreachable and _answers(e)]
            refused = refused + 1 if answering else 0
            retrying = unreachable and time.monotonic() < deadline
            if answering and (refused >= REFUSED_TRIES or not retrying):
                raise BusError(_refusal(answering[0])) from None
            if not retrying:
                break
        time.sleep(CLIENT_RETRY_S)
    if read_only and text.startswith("Unable to connect"):
        raise NoHub(
            f"no lab hub for viewers at {', '.join(cfg.connect)} "
            "(is a run going? viewers join [bus] viewers, the hub's port + 1: see --connect)"
        ) from None
    m = _BIND_ERROR.search(text)
    if m is None:
        raise BusError(f"cannot open the zenoh session: {text}")
    hint = (
        " (another lab hub on this port? give another --listen, or join its run:"
        f" lab daemon NAME --listen {m['endpoint']})"
    )
    in_use = "in use" in m["reason"]
    raise BusError(
        f"cannot listen on {m['endpoint']}: {m['reason'].lower()}{hint if in_use else ''}"
    )


def _answers(endpoint: str) -> bool:
    """Whether a TCP (or TLS) endpoint accepts a connection: something listens there."""
    m = re.fullmatch(r"(?:tcp|tls)/\[?([^\]]+?)\]?:(\d+)", endpoint)
    if m is None:
        return False
    try:
        with socket.create_connection((m[1], int(m[2])), timeout=PROBE_S):
            return True
    except OSError:
        return False


def _refusal(endpoint: str) -> str:
    """What a viewer says when ``endpoint`` listens but refuses its session."""
    host, _, port = endpoint.rpartition(":")
    viewers = f"{host}:{int(port) + 1}" if port.isdigit() else "the hub's port + 1"
    return (
        f"{endpoint} listens but refused this session: it is a rig's hub, which takes only"
        f" sessions with the rig's credentials; viewers connect to its viewer port"
        f" (--connect {viewers})"
    )


class Closing:
    """A context manager whose ``with`` ends by ``close()``."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Declared(Closing):
    """Owns one zenoh entity; ``close()`` (idempotent) or leaving ``with`` undeclares it."""

    def __init__(self, entity: Any) -> None:
        self._entity = entity
        self._open = True

    def close(self) -> None:
        if self._open:
            self._open = False
            self._entity.undeclare()
