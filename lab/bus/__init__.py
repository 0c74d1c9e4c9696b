"""The message bus: the one module of lab that imports zenoh.

Every process is a zenoh peer: no router, multicast scouting off, gossip on, so peers
that connect to one endpoint learn each other and form a direct mesh.

Rendezvous: ``[bus] listen`` (default ``tcp/127.0.0.1:7448``) is the hub endpoint. The
first process of a rig on a machine (``lab up``, or a lone ``lab daemon``) listens there;
the processes it starts open ``joiner(cfg)``: the same hosts on free ports, connected to
the hub. A second hub on the port fails with a BusError rather than silently joining
another run's loop. 7448, not zenoh's 7447, so that a zenohd on the machine does not clash.

Delivery (``Flow``): state, reference, command and events use ``BLOCK``: never dropped, a
stalled subscriber stalls the publisher (zenoh closes the link after 5 s). Loop topics
get ``Priority.REAL_TIME``. Telemetry and simulator truth use ``DROP`` at ``Priority.DATA``:
under congestion they lose samples (the recorder counts gaps) but never delay the loop.
The sample index travels as an 8-byte little-endian attachment (the recorder needs no
decoding for ``sequence``); every put carries zenoh's HLC timestamp.

Subscribers: ``Latest`` (the loop) blocks in zenoh's own channel with the GIL released,
with timeouts added by a watchdog; ``Fifo`` (the recorder) is a direct callback on zenoh's
network thread (``indirect=False``: no Python thread, so an unclosed one never keeps the
interpreter alive) into an unbounded queue. State->command round trips between two
processes on the 2-vCPU VM, medians: ``Latest`` 66-104 us back to back on one pinned CPU,
212-236 us paced at 1 kHz (p99 about 0.5 ms); zenoh's bare channel was 6-47 us faster, a
callback handing samples to the loop thread 24-62 us slower. The ACL cost nothing visible.

Access control (zenoh ACL, default deny, fail-closed): a session accepts everything from
links on ``[bus] trusted_interfaces`` (default ``["lo"]``). A peer on any other interface
may only subscribe, watch liveliness and query ``lab/*/schema/**``; its puts, deletes,
queries, queryables and tokens are dropped (silently, as zenoh does), so a remote viewer
can never move the rig, nor feed it data. A ``read_only`` session (a viewer) accepts all
incoming data but sends nothing except subscriptions and liveliness and schema queries.
"""

from __future__ import annotations

import dataclasses
import json
import queue
import re
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import Enum
from types import TracebackType
from typing import Any, NamedTuple, Self

import zenoh

from lab.errors import BusError

ROOT = "lab"

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
_ENDPOINT = re.compile(r"(?P<proto>[a-z][a-z0-9+-]*)/(?P<address>[^?#]+)([?#].*)?")
_HOST_PORT = re.compile(r"(?P<host>\[[^\]]+\]|[^:\[\]]+):(?P<port>[0-9]+)")
_IP_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
CLIENT_RETRY_S = 0.25  # how often a viewer tries again to reach the hub
_RUST_LOCATION = re.compile(r" at /\S+\.rs:\d+\.?")
_BIND_ERROR = re.compile(r"bound to (?P<endpoint>\S+): \[.*?: (?P<reason>[^\[\]]*?) \(os error")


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


def key(rig: str, suffix: str) -> str:
    """The key expression ``lab/<rig>/<suffix>``."""
    return f"{ROOT}/{rig}/{suffix}"


def _one_line(exc: zenoh.ZError) -> str:
    """A zenoh error's message on one line, without the Rust source location."""
    return " ".join(_RUST_LOCATION.sub("", str(exc)).split())


def key_expr(text: str) -> str:
    """``text`` as a canonical key expression (``a/**/**`` -> ``a/**``); BusError if invalid."""
    try:
        return str(zenoh.KeyExpr.autocanonize(text))
    except zenoh.ZError as exc:
        raise BusError(_one_line(exc)) from None


def intersects(a: str, b: str) -> bool:
    """Whether some key matches both key expressions ``a`` and ``b`` (both valid)."""
    return bool(zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)))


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


_LOOPBACK = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]"}  # how this machine reaches an any-address hub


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
    rules = [
        _allow("all", open_flow, _ALL_MESSAGES, ["**"]),
        _allow("observe", observe_flow, _OBSERVE, ["**"]),
        _allow("schemas", observe_flow, ["query"], [key("*", "schema/**")]),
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
    hub (measured in network namespaces: a peer viewer that listens on loopback only, or not
    at all, receives nothing routed from a remote hub; a client does). A peer's unreachable
    ``connect`` endpoints are retried in the background (opening then takes about 0.5 s); a
    client retries for up to ``wait_s`` seconds, then fails.
    """
    cfg = override(cfg, listen, connect)
    conf = json.dumps(zenoh_config(cfg, read_only=read_only, router=router))
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(zenoh.Config.from_json5(conf))
        except zenoh.ZError as exc:
            text = _one_line(exc)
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


class _Declared:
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


class Flow(Enum):
    """Delivery class of a topic: (congestion control, priority)."""

    LOOP = (zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME)  # state, reference, command
    EVENT = (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH)  # events, switches
    TELEMETRY = (zenoh.CongestionControl.DROP, zenoh.Priority.DATA)  # truth, controller terms


class Publisher(_Declared):
    """Puts bytes on one key; ``seq`` (the sample index) travels as the attachment."""

    def __init__(self, session: zenoh.Session, key_expr: str, flow: Flow, encoding: str) -> None:
        congestion, priority = flow.value
        self.key = key_expr
        self._pub = session.declare_publisher(
            key_expr,
            encoding=zenoh.Encoding(encoding),
            congestion_control=congestion,
            priority=priority,
        )
        super().__init__(self._pub)

    def put(self, payload: bytes, seq: int | None = None) -> None:
        """Publish ``payload``; ``seq`` must be in 0 .. 2**64 - 1."""
        self._pub.put(payload, attachment=None if seq is None else seq.to_bytes(8, "little"))

    def wait_matched(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until a subscriber matches (puts before that are lost)."""
        matched = threading.Event()

        def on_status(status: zenoh.MatchingStatus) -> None:
            if status.matching:
                matched.set()

        listener = self._pub.declare_matching_listener(
            zenoh.handlers.Callback(on_status, indirect=False)
        )
        try:
            return bool(self._pub.matching_status.matching) or matched.wait(timeout)
        finally:
            listener.undeclare()


class Received(NamedTuple):
    """One sample as a subscriber hands it over."""

    key: str
    payload: bytes
    seq: int | None  # sample index from the attachment, if the publisher gave one
    sent_ns: int | None  # zenoh HLC timestamp of the put, ns since the UNIX epoch
    received_ns: int  # time.time_ns() on arrival (Fifo) or when taken (Latest)


def _received(sample: zenoh.Sample) -> Received:
    now = time.time_ns()
    attachment = sample.attachment
    stamp = sample.timestamp
    return Received(
        str(sample.key_expr),
        sample.payload.to_bytes(),
        None if attachment is None else int.from_bytes(attachment.to_bytes(), "little"),
        None if stamp is None else stamp.get_time_as_ntp64().as_nanos(),
        now,
    )


_WAKE = b"\x00wake"  # attachment of the session-local samples that end a Latest.get at its timeout


def _wake_ticket(sample: zenoh.Sample) -> int | None:
    attachment = sample.attachment
    if attachment is None or len(attachment) != len(_WAKE) + 8:
        return None
    raw = attachment.to_bytes()
    return int.from_bytes(raw[len(_WAKE) :], "little") if raw.startswith(_WAKE) else None


class Fifo(_Declared):
    """Every sample of a key expression in arrival order, never dropped (the recorder's tap).

    The queue is unbounded: zenoh's receive path never blocks on it; ``backlog`` shows how
    far the consumer is behind.
    """

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self.key = key_expr
        self._queue: queue.SimpleQueue[Received] = queue.SimpleQueue()
        super().__init__(
            session.declare_subscriber(
                key_expr, zenoh.handlers.Callback(self._on_sample, indirect=False)
            )
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if _wake_ticket(sample) is None:  # a Latest of this session may wake itself on a key we see
            self._queue.put(_received(sample))

    def get(self, timeout: float | None) -> Received | None:
        """The next sample, waiting up to ``timeout`` s (None: forever); None on timeout."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    @property
    def backlog(self) -> int:
        """Samples received and not yet taken."""
        return self._queue.qsize()


class Latest(_Declared):
    """The newest sample of one key (no wildcards), for one consumer thread: the loop's inbox.

    ``get`` blocks inside zenoh's channel with the GIL released (Ctrl-C still works). The
    channel has no timeout, so a watchdog thread ends a ``get`` at its deadline with a
    session-local wake sample; it sleeps until the pending deadline, so at 1 kHz it runs
    about once per timeout. Samples a newer one replaced are not counted: gaps show in
    ``Received.seq``. Call ``get``, ``poll`` and ``close`` from one thread.
    """

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        if "*" in key_expr:
            raise ValueError(f"Latest needs one key, not the pattern {key_expr!r}")
        self.key = key_expr
        self._session = session
        ring = zenoh.handlers.RingChannel(2)  # room for a wake beside a sample: it never evicts one
        self._sub = session.declare_subscriber(key_expr, ring)
        self._cv = threading.Condition()
        self._deadline: float | None = None  # time.monotonic() at which the pending get times out
        self._ticket = 0  # numbers the gets, so that a late wake cannot end a later get
        self._sleep_until: float | None = None  # the watchdog's alarm; None: waits for a deadline
        self._closed = False
        self._watchdog = threading.Thread(
            target=self._watch, name=f"timeouts of {key_expr}", daemon=True
        )
        self._watchdog.start()
        super().__init__(self._sub)

    def poll(self) -> Received | None:
        """The newest sample not taken yet, without waiting; None if there is none."""
        return self.get(0)

    def get(self, timeout: float | None) -> Received | None:
        """The newest sample not taken yet, waiting up to ``timeout`` s (None: forever)."""
        sample = self._drain()
        if sample is None and timeout != 0:
            sample = self._wait(timeout)
            if sample is not None:
                sample = self._drain() or sample
        return None if sample is None else _received(sample)

    def _drain(self) -> zenoh.Sample | None:
        newest = None
        while (sample := self._sub.try_recv()) is not None:
            if _wake_ticket(sample) is None:
                newest = sample
        return newest

    def _wait(self, timeout: float | None) -> zenoh.Sample | None:
        with self._cv:
            self._ticket += 1
            ticket = self._ticket
            if timeout is not None:
                self._deadline = time.monotonic() + timeout
                if self._sleep_until is None or self._deadline < self._sleep_until:
                    self._cv.notify()  # rarely: the same timeout each time only moves it later
        try:
            while True:
                sample = self._sub.recv()
                wake = _wake_ticket(sample)
                if wake is None:
                    return sample
                if wake == ticket:
                    return None
        finally:
            self._deadline = None

    def _watch(self) -> None:
        with self._cv:
            while not self._closed:
                deadline, now = self._deadline, time.monotonic()
                self._sleep_until = deadline if deadline is None or now < deadline else now
                if deadline is None:
                    self._cv.wait()
                elif now < deadline:
                    self._cv.wait(deadline - now)
                else:
                    self._deadline = None
                    attachment = _WAKE + self._ticket.to_bytes(8, "little")
                    self._session.put(
                        self.key,
                        b"",
                        attachment=attachment,
                        allowed_destination=zenoh.Locality.SESSION_LOCAL,
                    )

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        super().close()


def declare_alive(session: zenoh.Session, rig: str, daemon: str) -> zenoh.LivelinessToken:
    """Announce ``daemon`` at ``lab/<rig>/alive/<daemon>`` until the token or session closes.

    Declare it after the daemon's subscribers and queryables: declarations travel in order,
    so a peer that sees the token also knows them (alive means ready).
    """
    check_name(daemon, "daemon name")
    return session.liveliness().declare_token(key(rig, "alive/") + daemon)


def alive(session: zenoh.Session, rig: str, timeout: float) -> frozenset[str]:
    """The daemons of ``rig`` alive now (one liveliness query, for ``lab status``)."""
    prefix = key(rig, "alive/")
    replies = session.liveliness().get(prefix + "*", timeout=timeout)
    return frozenset(str(r.ok.key_expr).removeprefix(prefix) for r in replies if r.ok is not None)


class Presence(_Declared):
    """The set of alive daemons of a rig, kept current by a liveliness subscriber."""

    def __init__(self, session: zenoh.Session, rig: str) -> None:
        self._prefix = key(rig, "alive/")
        self._changed = threading.Condition()
        self._alive: set[str] = set()
        sub = session.liveliness().declare_subscriber(
            self._prefix + "*",
            zenoh.handlers.Callback(self._on_sample, indirect=False),
            history=True,
        )
        super().__init__(sub)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).removeprefix(self._prefix)
        with self._changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(name)
            else:
                self._alive.discard(name)
            self._changed.notify_all()

    @property
    def alive(self) -> frozenset[str]:
        with self._changed:
            return frozenset(self._alive)

    def wait_alive(self, names: Iterable[str], timeout: float) -> frozenset[str]:
        """Wait up to ``timeout`` s for all ``names`` to be alive; return those missing."""
        wanted = frozenset(names)
        with self._changed:
            self._changed.wait_for(lambda: wanted <= self._alive, timeout)
            return wanted - self._alive

    def wait_gone(self, names: Iterable[str], timeout: float) -> frozenset[str]:
        """Wait up to ``timeout`` s for all ``names`` to vanish; return those still alive."""
        wanted = frozenset(names)
        with self._changed:
            self._changed.wait_for(lambda: not wanted & self._alive, timeout)
            return wanted & self._alive


class Schema(NamedTuple):
    """How a topic's payload is described: e.g. ("lab_msgs/msg/RigState", "ros2msg", text)."""

    name: str
    encoding: str
    text: str


def serve_schemas(
    session: zenoh.Session, rig: str, schemas: Mapping[str, tuple[str, str, str]]
) -> zenoh.Queryable:
    """Answer queries on ``lab/<rig>/schema/**``: one JSON reply per topic suffix asked for.

    Several processes may each serve the schemas of the topics they publish.
    """
    prefix = key(rig, "schema/")
    bodies = {
        prefix + suffix: json.dumps(Schema(*value)._asdict()).encode()
        for suffix, value in schemas.items()
    }
    keys = {k: zenoh.KeyExpr(k) for k in bodies}
    json_encoding = zenoh.Encoding.APPLICATION_JSON

    def on_query(query: zenoh.Query) -> None:
        with query:
            for k, body in bodies.items():
                if query.key_expr.intersects(keys[k]):
                    query.reply(k, body, encoding=json_encoding)

    return session.declare_queryable(
        prefix + "**", zenoh.handlers.Callback(on_query, indirect=False)
    )


def fetch_schemas(session: zenoh.Session, rig: str, timeout: float) -> dict[str, Schema]:
    """The schemas every process of ``rig`` serves, by topic suffix (e.g. "rig/state").

    Only queryables this session already knows answer: wait for the servers' liveliness.
    """
    prefix = key(rig, "schema/")
    replies = session.get(
        prefix + "**",
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
        timeout=timeout,
    )
    found = {}
    for reply in replies:
        sample = reply.result
        if isinstance(sample, zenoh.ReplyError):
            raise BusError(
                f"{prefix}**: error reply: {sample.payload.to_bytes().decode(errors='replace')}"
            )
        where = str(sample.key_expr)
        try:
            body = json.loads(sample.payload.to_bytes())
            found[where.removeprefix(prefix)] = Schema(
                str(body["name"]), str(body["encoding"]), str(body["text"])
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise BusError(f"{where}: malformed schema reply ({exc})") from None
    return found
