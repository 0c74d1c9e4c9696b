"""Asking one process for something and getting it back: a zenoh queryable polled by its
owner's thread (:class:`Requests`, no Python runs in zenoh's threads) and :func:`ask`.

The recorder answers `lab snapshot` this way: the reply is a whole MCAP file, made by the
recorder's own thread between two batches, so the ring it reads needs no lock. A reply goes
in pieces of ``PIECE`` bytes at most, each a reply of its own whose attachment names the
reply (a random id: two recorders of one run both answer) and numbers the piece: zenoh's
lowlatency links (``[bus] lowlatency``) do not fragment, so a message must fit one batch
(64 KiB). The asker takes the first reply whose pieces have all come.
"""

from __future__ import annotations

import os
import struct
from typing import Any

import zenoh

from lab.bus.session import Declared
from lab.errors import BusError

__all__ = ["Request", "Requests", "ask"]

_QUEUED = 16  # requests waiting for their owner; more are refused by zenoh (the asker times out)
_FAILED = b"\x00failed:"  # a reply that says why the request failed, not what was asked
PIECE = 32 * 1024  # bytes of a reply in one zenoh message
_NUMBER = struct.Struct("<8sII")  # a piece's attachment: reply id, index, how many there are


class Request:
    """One request: its ``payload`` and its key; :meth:`reply` or :meth:`fail` once."""

    def __init__(self, query: zenoh.Query) -> None:
        self._query = query
        self.key = str(query.key_expr)
        self.payload = b"" if query.payload is None else query.payload.to_bytes()

    def reply(self, payload: bytes) -> None:
        count, reply = max(1, -(-len(payload) // PIECE)), os.urandom(8)
        with self._query:
            for i in range(count):
                piece, number = payload[i * PIECE : (i + 1) * PIECE], _NUMBER.pack(reply, i, count)
                self._query.reply(self._query.key_expr, piece, attachment=number)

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
    """The reply of the one process that answers ``key`` to ``payload`` within ``timeout`` s,
    its pieces joined; None if none answers whole; BusError with its reason if it says it
    cannot."""
    pieces: dict[bytes, dict[int, bytes]] = {}  # by reply
    body = None
    replies = session.get(
        key,
        payload=payload,
        timeout=timeout,
        consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
    )
    for reply in replies:
        result = reply.result
        if isinstance(result, zenoh.ReplyError):
            raise BusError(f"{key}: {result.payload.to_bytes().decode(errors='replace')}")
        if result.attachment is None:
            continue  # not a reply of ours
        try:
            reply_id, index, count = _NUMBER.unpack(result.attachment.to_bytes())
        except struct.error:
            continue
        got = pieces.setdefault(reply_id, {})
        got[index] = result.payload.to_bytes()
        if len(got) == count:
            body = b"".join(got[i] for i in range(count))
            break
    if body is None:
        return None
    if body.startswith(_FAILED):
        raise BusError(body[len(_FAILED) :].decode(errors="replace"))
    return body
