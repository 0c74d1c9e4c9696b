"""Opening a zenoh session for a BusConfig: its zenoh configuration, access control, errors.

Every process is a zenoh peer: no router, multicast scouting off, gossip on, so peers
that connect to one endpoint learn each other and form a direct mesh (the hub of ``lab up``
is a router, viewers are clients of it).

Access control (zenoh ACL, default deny, fail-closed): a session accepts everything from
links on ``[bus] trusted_interfaces`` (default ``["lo"]``). A peer on any other interface
may only subscribe, watch liveliness and query ``lab/*/schema/**``; its puts, deletes,
queries, queryables and tokens are dropped (silently, as zenoh does), so a remote viewer
can never move the rig, nor feed it data. A ``read_only`` session (a viewer) accepts all
incoming data but sends nothing except subscriptions and liveliness and schema queries.
"""

from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Iterable
from types import TracebackType
from typing import Any, Self

import zenoh

from lab.bus.config import BusConfig, override
from lab.bus.schemas import SCHEMA_PREFIX
from lab.core.messages import NAMESPACE
from lab.errors import BusError

CLIENT_RETRY_S = 0.25  # how often a viewer tries again to reach the hub
RUNTIME = (
    "(app:(worker_threads:1),tx:(worker_threads:1),"
    "rx:(handover:app),net:(handover:app),acc:(handover:app))"
)
"""zenoh's runtime pools for every lab process unless ``$ZENOH_RUNTIME`` says otherwise: one
app and one tx worker, the rest handed over to app. Fewer threads wake on the loop's CPU;
BENCHMARKS.md has the runs that chose it."""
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


def _access_control(trusted: tuple[str, ...], read_only: bool) -> dict[str, Any]:
    """Allow rules over a default deny: all flows one way, only observing the other way."""
    open_flow, observe_flow = ("ingress", "egress") if read_only else ("egress", "ingress")
    schemas = f"{NAMESPACE}/*/{SCHEMA_PREFIX}**"  # every rig's schemas
    rules = [
        _allow("all", open_flow, _ALL_MESSAGES, ["**"]),
        _allow("observe", observe_flow, _OBSERVE, ["**"]),
        _allow("schemas", observe_flow, ["query"], [schemas]),
    ]
    subjects: list[dict[str, Any]] = [{"id": "anyone"}]
    policies = [{"rules": ["all", "observe", "schemas"], "subjects": ["anyone"]}]
    if trusted and not read_only:  # zenoh rejects an empty interface list
        rules.append(_allow("trusted", "ingress", _ALL_MESSAGES, ["**"]))
        subjects.append({"id": "trusted", "interfaces": list(trusted)})
        policies.append({"rules": ["trusted"], "subjects": ["trusted"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def zenoh_config(
    cfg: BusConfig, *, read_only: bool = False, router: bool = False
) -> dict[str, Any]:
    """The zenoh configuration (as JSON data) that ``open_session`` uses for ``cfg``."""
    return {
        "mode": "router" if router else "client" if read_only else "peer",
        "listen": {"endpoints": list(cfg.listen)},
        "connect": {"endpoints": list(cfg.connect)},
        "scouting": {"multicast": {"enabled": False}},
        "timestamping": {"enabled": True},
        "access_control": _access_control(cfg.trusted_interfaces, read_only),
    }


def open_session(
    cfg: BusConfig,
    listen: Iterable[str] | None = None,
    connect: Iterable[str] | None = None,
    *,
    read_only: bool = False,
    router: bool = False,
    wait_s: float = 0.0,
) -> zenoh.Session:
    """Open a session (use it as a context manager); errors are one-line BusErrors.

    ``listen`` replaces ``cfg.listen``, ``connect`` adds to ``cfg.connect``; ``router`` makes
    the hub, which forwards between the sessions linked to it (peers do not forward);
    ``read_only`` makes a viewer that cannot write to the bus, opened as a zenoh client of the
    hub (a peer viewer that listens on loopback only, or not at all, receives nothing routed
    from a remote hub; a client does). A peer's unreachable ``connect`` endpoints are retried
    in the background; a client retries for up to ``wait_s`` seconds, then fails.
    """
    cfg = override(cfg, listen, connect)
    conf = json.dumps(zenoh_config(cfg, read_only=read_only, router=router))
    os.environ.setdefault("ZENOH_RUNTIME", RUNTIME)  # read when the first session opens
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(zenoh.Config.from_json5(conf))
        except zenoh.ZError as exc:
            text = one_line(exc)
            if not (
                read_only and text.startswith("Unable to connect") and time.monotonic() < deadline
            ):
                break
        time.sleep(CLIENT_RETRY_S)
    if read_only and text.startswith("Unable to connect"):
        raise BusError(
            f"no lab hub at {', '.join(cfg.connect)} (is a run going? see --connect)"
        ) from None
    m = _BIND_ERROR.search(text)
    if m is None:
        raise BusError(f"cannot open the zenoh session: {text}")
    hint = " (another lab hub on this port? join it with joiner(), or choose --listen)"
    in_use = "in use" in m["reason"]
    raise BusError(
        f"cannot listen on {m['endpoint']}: {m['reason'].lower()}{hint if in_use else ''}"
    )


class Declared:
    """Owns one zenoh entity; ``close()`` (idempotent) or leaving ``with`` undeclares it."""

    def __init__(self, entity: Any) -> None:
        self._entity = entity
        self._open = True

    def close(self) -> None:
        if self._open:
            self._open = False
            self._entity.undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
