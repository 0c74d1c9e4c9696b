"""A minimal client of the Foxglove WebSocket protocol (the published v1 spec), over `websockets`.

What `lab view` is measured and tested with (bench/view_realtime.py, tests/integration): it
connects, keeps the channels the server advertises, subscribes, and hands over each binary
message-data frame (opcode 0x01: subscription id u32, log time u64 ns, payload; little endian).
The spec names the subprotocol ``foxglove.websocket.v1``; foxglove-sdk's server answers the
same messages as ``foxglove.sdk.v1``, so the client offers both, as the Foxglove app does.
Needs the ``test`` extra (websockets).
"""

from __future__ import annotations

import contextlib
import json
import struct
import time
from typing import Any, NamedTuple

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA = 0x01
_HEAD = struct.Struct("<BIQ")  # opcode, subscription id, log time
RETRY_S = 0.2  # how often to try again while no server listens


class Message(NamedTuple):
    """One message-data frame: the channel it came on (as advertised), log time, payload."""

    channel: dict[str, Any]
    log_time_ns: int
    payload: bytes


class FoxgloveClient:
    """One connection to a Foxglove WebSocket server on loopback; use as a context manager."""

    def __init__(self, port: int, timeout: float, host: str = "127.0.0.1") -> None:
        deadline = time.monotonic() + timeout
        self._stack = contextlib.ExitStack()
        while True:
            try:
                self._ws: ClientConnection = self._stack.enter_context(
                    connect(
                        f"ws://{host}:{port}",
                        subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
                        open_timeout=timeout,
                        max_size=None,
                        compression=None,
                    )
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(RETRY_S)
        self.subprotocol = self._ws.subprotocol
        self.server_info: dict[str, Any] = {}
        self.channels: dict[int, dict[str, Any]] = {}  # by channel id, as advertised
        self._subscribed: dict[int, dict[str, Any]] = {}  # by subscription id

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def _handle(self, text: str) -> None:
        op = json.loads(text)
        if op["op"] == "serverInfo":
            self.server_info = op
        elif op["op"] == "advertise":
            self.channels |= {c["id"]: c for c in op["channels"]}
        elif op["op"] == "unadvertise":
            for channel_id in op["channelIds"]:
                self.channels.pop(channel_id, None)

    def wait_advertised(self, topics: set[str], timeout: float) -> dict[str, dict[str, Any]]:
        """Read until every topic of ``topics`` is advertised; their channels by topic."""
        deadline = time.monotonic() + timeout
        while not topics <= {c["topic"] for c in self.channels.values()}:
            frame = self._ws.recv(timeout=max(deadline - time.monotonic(), 0.0))
            if isinstance(frame, str):
                self._handle(frame)
        return {c["topic"]: c for c in self.channels.values() if c["topic"] in topics}

    def subscribe(self, channels: list[dict[str, Any]]) -> None:
        """Subscribe to ``channels`` (advertised ones)."""
        subscriptions = []
        for channel in channels:
            sub_id = len(self._subscribed) + 1
            self._subscribed[sub_id] = channel
            subscriptions.append({"id": sub_id, "channelId": channel["id"]})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def receive(self, timeout: float) -> Message | None:
        """The next message of a subscribed channel; None on timeout or once the server left."""
        deadline = time.monotonic() + timeout
        try:
            while True:
                frame = self._ws.recv(timeout=max(deadline - time.monotonic(), 0.0))
                if isinstance(frame, str):
                    self._handle(frame)
                    continue
                opcode, sub_id, log_time = _HEAD.unpack_from(frame)
                if opcode == MESSAGE_DATA and sub_id in self._subscribed:
                    return Message(self._subscribed[sub_id], log_time, frame[_HEAD.size :])
        except (TimeoutError, ConnectionClosed):
            return None
