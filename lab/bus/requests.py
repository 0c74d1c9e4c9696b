"""Asking one process for something and getting it back: a zenoh queryable polled by its
owner's thread (:class:`Requests`, no Python runs in zenoh's threads) and :func:`ask`.

The recorder answers `lab snapshot` this way: the reply is a whole MCAP file, made by the
recorder's own thread between two batches, so the ring it reads needs no lock.
"""

from __future__ import annotations

from typing import Any

import zenoh

from lab.bus.session import Declared
from lab.errors import BusError

__all__ = ["Request", "Requests", "ask"]

_QUEUED = 16  # requests waiting for their owner; more are refused by zenoh (the asker times out)
_FAILED = b"\x00failed:"  # a reply that says why the request failed, not what was asked


class Request:
    """One request: its ``payload`` and its key; :meth:`reply` or :meth:`fail` once."""

    def __init__(self, query: zenoh.Query) -> None:
        self._query = query
        self.key = str(query.key_expr)
        self.payload = b"" if query.payload is None else query.payload.to_bytes()

    def reply(self, payload: bytes) -> None:
        with self._query:
            self._query.reply(self._query.key_expr, payload)

    def fail(self, reason: str) -> None:
        """Answer that the request cannot be met, for ``reason`` (one line)."""
        self.reply(_FAILED + reason.encode())


class Requests(Declared):
    """The requests on ``key``, queued inside zenoh and taken by polling."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._queryable = session.declare_queryable(key, zenoh.handlers.FifoChannel(_QUEUED))
        super().__init__(self._queryable)

    def take(self) -> list[Request]:
        """Every request waiting now, oldest first."""
        out = []
        while (query := self._queryable.try_recv()) is not None:
            out.append(Request(query))
        return out


def ask(session: Any, key: str, payload: bytes, timeout: float) -> bytes | None:
    """The reply of the one process that answers ``key`` to ``payload`` within ``timeout`` s;
    None if none answers; BusError with its reason if it says it cannot."""
    for reply in session.get(key, payload=payload, timeout=timeout):
        result = reply.result
        if isinstance(result, zenoh.ReplyError):
            raise BusError(f"{key}: {result.payload.to_bytes().decode(errors='replace')}")
        body = result.payload.to_bytes()
        if body.startswith(_FAILED):
            raise BusError(body[len(_FAILED) :].decode(errors="replace"))
        return body
    return None
