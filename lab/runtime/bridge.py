"""`lab view`: every topic of a rig served over the Foxglove WebSocket protocol (foxglove-sdk).

A read-only viewer session (like `lab echo`) takes the rig's samples from a lossy
:class:`lab.bus.Tap` every ``POLL_S`` and hands each payload, untouched, to a foxglove-sdk
channel named by its key (``lab/<rig>/rig/state``), whose schema comes from the bus's schema
queryable: ros2msg with message encoding ``cdr``, events as JSON with their JSON schema. A
channel appears with the first sample of its key; its log time is the time the sample was
taken off the tap (receive time, within ``POLL_S``).

Nothing here can slow the lab: the tap drops its oldest sample when the bridge falls behind
(counted as sample-index gaps per topic), and foxglove-sdk drops a slow client's oldest
messages from its backlog (``BACKLOG`` per client) instead of waiting for it.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

import foxglove
from foxglove.websocket import WebSocketServer

from lab import bus
from lab.core import messages as msgs
from lab.errors import BusError, ConfigError

POLL_S = 0.005  # how often the bridge takes what came (the bound on its log times' lag)
INBOX = 1 << 16  # samples the tap holds (over 10 s of every topic at 1 kHz) before dropping
BACKLOG = 4096  # messages foxglove-sdk queues per client before dropping that client's oldest
SCHEMA_TIMEOUT_S = 1.0  # how long a schema query waits for the rig's daemons
SCHEMA_RETRY_S = 1.0  # a key without a served schema is looked up again after this long


@dataclass
class TopicCount:
    """What the bridge did with one key: forwarded, lost on the way in, or held back."""

    forwarded: int = 0
    dropped: int = 0  # sample indices skipped (the tap's drops, or the publisher's)
    unserved: int = 0  # samples held back: no schema served for the key (yet)
    last: int | None = None  # newest sample index forwarded

    def add(self, seq: int | None) -> None:
        self.forwarded += 1
        if seq is None:
            return
        if self.last is not None and seq > self.last + 1:
            self.dropped += seq - self.last - 1
        self.last = seq if self.last is None else max(self.last, seq)


@dataclass
class Bridge:
    """Forwards the samples of ``rig`` from ``session`` to the channels of ``context``."""

    session: Any  # a zenoh session (lab.bus opens it)
    rig: str
    context: foxglove.Context
    counts: dict[str, TopicCount] = field(default_factory=dict)
    channels: dict[str, foxglove.Channel] = field(default_factory=dict)  # by key, as they came
    _schemas: dict[str, msgs.Schema] = field(default_factory=dict)
    _looked_up: float = -math.inf  # time.monotonic() of the last schema query

    def __post_init__(self) -> None:
        self._tap = bus.Tap(self.session, msgs.wildcard(self.rig), INBOX, ring=True)

    def pump(self) -> int:
        """Forward every sample that came since the last call; return how many came."""
        batch = self._tap.take()
        for received in batch:
            count = self.counts.get(received.key) or self.counts.setdefault(
                received.key, TopicCount()
            )
            channel = self.channels.get(received.key) or self._open(received.key)
            if channel is None:
                count.unserved += 1
                continue
            channel.log(received.payload, log_time=received.received_ns)
            count.add(received.seq)
        return len(batch)

    def _open(self, key: str) -> foxglove.Channel | None:
        """The channel of ``key``, made from its served schema; None if none is served yet."""
        prefix = msgs.rig_key(self.rig, "")
        suffix = key.removeprefix(prefix)
        if suffix not in self._schemas and time.monotonic() - self._looked_up >= SCHEMA_RETRY_S:
            self._looked_up = time.monotonic()
            try:
                self._schemas.update(bus.fetch_schemas(self.session, self.rig, SCHEMA_TIMEOUT_S))
            except BusError as exc:  # a malformed reply on the bus: not ours to stop for
                print(f"lab view: {exc}", file=sys.stderr, flush=True)
        schema = self._schemas.get(suffix)
        if schema is None:
            return None
        channel = self.channels[key] = foxglove.Channel(
            key,
            schema=foxglove.Schema(name=schema.name, encoding=schema.encoding, data=schema.data),
            message_encoding=schema.message_encoding,
            context=self.context,
        )
        return channel

    def close(self) -> None:
        self._tap.close()
        for channel in self.channels.values():
            channel.close()


def start_server(context: foxglove.Context, host: str, port: int, rig: str) -> WebSocketServer:
    """The Foxglove WebSocket server of ``context`` on ``host:port`` (port 0: any free one)."""
    try:
        return foxglove.start_server(
            name=f"lab {rig}",
            host=host,
            port=port,
            context=context,
            message_backlog_size=BACKLOG,
        )
    except RuntimeError as exc:  # foxglove-sdk's error for a host or port it cannot bind
        reason = str(exc).removeprefix("FoxgloveError: ")
        raise ConfigError(f"cannot serve Foxglove on {host}:{port}: {reason}") from None


def serve(
    cfg: bus.BusConfig,
    host: str,
    port: int,
    *,
    duration_s: float | None = None,
    out: TextIO | None = None,
) -> dict[str, TopicCount]:
    """Serve ``cfg.rig`` on ``ws://host:port`` until Ctrl-C, SIGTERM or ``duration_s``.

    Prints where it serves, then one line per channel as it appears, on ``out`` (stdout);
    returns the counts per key.
    """
    out = sys.stdout if out is None else out
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    deadline = math.inf if duration_s is None else time.monotonic() + duration_s
    context = foxglove.Context()
    server = start_server(context, host, port, cfg.rig)
    try:
        out.write(f"lab view: rig {cfg.rig} on ws://{host}:{server.port}\n")
        out.flush()
        with bus.open_session(cfg, read_only=True, wait_s=math.inf) as session:
            bridge = Bridge(session, cfg.rig, context)
            try:
                while not stop.is_set() and time.monotonic() < deadline:
                    known = len(bridge.channels)
                    bridge.pump()
                    for key in list(bridge.channels)[known:]:
                        out.write(f"channel {key}\n")
                        out.flush()
                    stop.wait(POLL_S)
            except KeyboardInterrupt:
                pass
            finally:
                bridge.close()
    finally:
        server.stop()
        signal.signal(signal.SIGTERM, previous)
    return bridge.counts
