"""The hub and its one-way relay: the bus copied onto the public session that viewers join.

Viewers hold no credentials, and a zenoh session with user/password authentication refuses
every link without them, so viewers cannot link to the rigs' sessions. The hub (``lab up``,
``lab replay``) opens a second, ``public`` session beside its router and relays onto it,
for every rig on the hub:

- every sample of ``lab/**``, with its encoding, attachment (the sample index) and
  timestamp, only while some viewer subscribes to a key of it (no viewer, no cost): queued
  inside zenoh and put by one thread, at most ``QUEUE`` behind (then the oldest are dropped,
  as a viewer's samples may be: they never hold up the hub);
- the liveliness tokens ``lab/<rig>/alive/*``, declared and dropped as the daemons' are;
- the topics' schemas, answered on ``lab/<rig>/schema/**`` for each rig with a token.

Nothing goes the other way: the relay puts on the public session only, and that session's
access policy drops every put, query reply, queryable and token its links send.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

import zenoh

from lab.bus.config import BusConfig, viewer_endpoints
from lab.bus.presence import ALIVE_PREFIX
from lab.bus.schemas import serve_schemas
from lab.bus.session import Closing, open_session
from lab.core.messages import NAMESPACE, Schema

QUEUE = 1 << 14  # samples the relay may fall behind before zenoh drops the oldest


class Hub(Closing):
    """The hub of ``cfg``: a router on ``[bus] listen`` and its relay to viewers on
    ``[bus] viewers``, serving ``schemas``. Opened at once (BusErrors as ``open_session``);
    ``with Hub(...) as session`` gives the router's session and closes all three after."""

    def __init__(self, cfg: BusConfig, schemas: Mapping[str, Schema]) -> None:
        self.session = open_session(cfg, router=True)
        try:
            self._public = open_session(cfg, viewer_endpoints(cfg), public=True)
            try:
                self._relay = Relay(self.session, self._public, schemas)
            except BaseException:
                self._public.close()
                raise
        except BaseException:
            self.session.close()
            raise

    def viewed(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until a viewer subscribes and the relay forwards to it."""
        return self._relay.forwarding.wait(timeout)

    def close(self) -> None:
        self._relay.close()
        self._public.close()
        self.session.close()

    def __enter__(self) -> zenoh.Session:  # type: ignore[override]  # gives the router's session
        return self.session


class Relay(Closing):
    """Relays ``bus`` onto ``public`` until closed (a context manager), every rig of it, with
    ``schemas`` for each rig that has a token."""

    def __init__(
        self, bus: zenoh.Session, public: zenoh.Session, schemas: Mapping[str, Schema]
    ) -> None:
        self._bus, self._public, self._schemas = bus, public, schemas
        self._everything = f"{NAMESPACE}/**"
        self._lock = threading.Lock()
        self._samples: zenoh.Subscriber | None = None
        self._thread: threading.Thread | None = None
        self._tokens: dict[str, zenoh.LivelinessToken] = {}
        self._served: dict[str, zenoh.Queryable] = {}  # by rig
        self._closed = False
        self.forwarding = threading.Event()  # set once a viewer first subscribed
        self._alive = bus.liveliness().declare_subscriber(
            f"{NAMESPACE}/*/{ALIVE_PREFIX}*", self._on_token, history=True
        )
        # A publisher on the namespace's wildcard, never put on: its matching status says
        # whether a viewer subscribes to anything.
        self._watch = public.declare_publisher(self._everything)
        self._listener = self._watch.declare_matching_listener(self._on_matching)
        self._on_matching(self._watch.matching_status)

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        with self._lock:
            if self._closed:
                return
            if status.matching and self._samples is None:
                self._samples = self._bus.declare_subscriber(
                    self._everything, zenoh.handlers.RingChannel(QUEUE)
                )
                self._thread = threading.Thread(
                    target=self._forward, args=(self._samples,), name="relay", daemon=True
                )
                self._thread.start()
                self.forwarding.set()
            elif not status.matching and self._samples is not None:
                self._stop_forwarding()

    def _stop_forwarding(self) -> None:
        """Undeclare the subscriber, which ends the thread's iteration, and wait for it."""
        assert self._samples is not None and self._thread is not None
        self._samples.undeclare()
        self._thread.join()
        self._samples = self._thread = None

    def _forward(self, samples: zenoh.Subscriber) -> None:
        """Put every sample of ``samples`` on the public session, until it is undeclared."""
        publishers: dict[str, zenoh.Publisher] = {}
        for sample in samples:
            key = str(sample.key_expr)
            pub = publishers.get(key)
            if pub is None:
                pub = publishers[key] = self._public.declare_publisher(
                    key,
                    congestion_control=zenoh.CongestionControl.DROP,  # never stalls the hub
                )
            pub.put(
                sample.payload,
                encoding=sample.encoding,
                attachment=sample.attachment,
                timestamp=sample.timestamp,
            )
        for pub in publishers.values():
            pub.undeclare()

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if self._closed:
                return
            if sample.kind == zenoh.SampleKind.PUT and key not in self._tokens:
                rig = key.split("/")[1]
                if rig not in self._served:  # before the token: alive means it answers
                    self._served[rig] = serve_schemas(self._public, rig, self._schemas)
                self._tokens[key] = self._public.liveliness().declare_token(key)
            elif sample.kind == zenoh.SampleKind.DELETE and key in self._tokens:
                self._tokens.pop(key).undeclare()

    def close(self) -> None:
        """Stop relaying (idempotent); the sessions stay open."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._samples is not None:
                self._stop_forwarding()
            tokens, self._tokens = list(self._tokens.values()), {}
            served, self._served = list(self._served.values()), {}
        self._listener.undeclare()
        self._alive.undeclare()
        for entity in (*tokens, *served, self._watch):
            entity.undeclare()
