"""Which daemons of a rig are alive: liveliness tokens at ``lab/<rig>/alive/<daemon>``."""

from __future__ import annotations

import threading
from collections.abc import Iterable

import zenoh

from lab.bus.config import check_name
from lab.bus.session import Declared
from lab.core.messages import rig_key

ALIVE_PREFIX = "alive/"  # lab/<rig>/alive/<daemon>: a daemon's liveliness token


def declare_alive(session: zenoh.Session, rig: str, daemon: str) -> zenoh.LivelinessToken:
    """Announce ``daemon`` at ``lab/<rig>/alive/<daemon>`` until the token or session closes.

    Declare it after the daemon's subscribers and queryables: declarations travel in order,
    so a peer that sees the token also knows them (alive means ready).
    """
    check_name(daemon, "daemon name")
    return session.liveliness().declare_token(rig_key(rig, ALIVE_PREFIX + daemon))


def alive(session: zenoh.Session, rig: str, timeout: float) -> frozenset[str]:
    """The daemons of ``rig`` alive now (one liveliness query, for ``lab status``)."""
    prefix = rig_key(rig, ALIVE_PREFIX)
    replies = session.liveliness().get(prefix + "*", timeout=timeout)
    return frozenset(str(r.ok.key_expr).removeprefix(prefix) for r in replies if r.ok is not None)


class Presence(Declared):
    """The set of alive daemons of a rig, kept current by a liveliness subscriber."""

    def __init__(self, session: zenoh.Session, rig: str) -> None:
        self._prefix = rig_key(rig, ALIVE_PREFIX)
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
