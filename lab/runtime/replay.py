"""`lab replay`: a recording published back onto the bus, under a rig name of its own.

Every message of the recording goes out in file order (receive order) with its original
payload, its sample index as the attachment (CDR topics), and the recorded log times' spacing
divided by ``rate`` (``None``: as fast as the bus takes them). The rig is ``replay-<rig>`` by
default, so a live rig's loop is never fed; a rig with live daemons (any but a recorder) is
refused. Schemas are served as a live lab serves them, and a ``replay`` liveliness token says
it is there, so `lab echo`, `lab status` and `lab view` work on it unchanged. All topics go
lossless at one priority (``Flow.EVENT``): a second recorder gets the same payloads in the
same order.

It opens the bus as `lab up` does, the hub on ``[bus] listen``; if a hub already listens there
it joins that one instead.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lab import bus
from lab.core import messages as msgs
from lab.errors import BusError, ConfigError, LabError
from lab.recording import Recording
from lab.runtime.daemon import schemas

NAME = "replay"  # its liveliness token: lab/<rig>/alive/replay
LISTENERS = frozenset({"recorder"})  # daemons that may be alive on the rig it plays into
SETTLE_S = 0.5  # how long the links to a rig's daemons take to show them
MATCH_S = 5.0  # with listeners alive: how long each topic may wait for their subscription
AHEAD_NS = 1_000_000  # a message less than this ahead of its time goes out at once


class Refused(LabError):
    """The rig replayed into has live daemons, or the recording holds nothing to replay."""


@dataclass(frozen=True, slots=True)
class Played:
    """What a replay did: messages put, passes begun, its wall time and one pass's recorded
    span (first to last log time), s."""

    rig: str
    messages: int
    passes: int
    wall_s: float
    recorded_s: float


def recorded_rig(recording: Recording) -> str:
    """The rig a recording is of (that of its first lab topic); Refused if it has none."""
    for channel in recording.channels.values():
        if channel.type is not None:
            return msgs.parse_key(channel.topic)[0]
    raise Refused(f"{recording.path}: no lab topics to replay")


def _open(cfg: bus.BusConfig) -> Any:
    """The hub on ``cfg.listen`` (with its relay to viewers); if that port is taken, a peer
    joining the hub there."""
    try:
        return bus.Hub(cfg, schemas())
    except BusError as hub_error:
        if "in use" not in str(hub_error):
            raise
        return bus.open_session(bus.joiner(cfg))


def replay(
    path: Path,
    cfg: bus.BusConfig,
    rig: str | None,
    rate: float | None,
    loop: bool = False,
) -> Played:
    """Publish ``path`` on ``rig`` (default ``replay-<recorded rig>``) until done or stopped."""
    if rate is not None and not (rate > 0 and math.isfinite(rate)):
        raise ConfigError(f"--rate must be a finite number > 0, got {rate}")
    recording = Recording(path)
    target = rig or f"{NAME}-{recorded_rig(recording)}"
    try:
        cfg = bus.with_rig(cfg, target)  # on the configured bus, with its credentials
    except ValueError as exc:
        raise ConfigError(f"--rig: {exc}") from None
    topics = {t: c.type for t, c in recording.channels.items() if c.type is not None}
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    try:
        with _open(cfg) as session, bus.Presence(session, target) as presence:
            presence.wait_alive(msgs.DAEMONS, SETTLE_S)  # the links to them form in this time
            live = presence.alive - LISTENERS
            if live:
                raise Refused(
                    f"rig {target!r} has live daemons ({', '.join(sorted(live))}): "
                    "replay under another --rig"
                )
            served = bus.serve_schemas(session, target, schemas())
            token = bus.declare_alive(session, target, NAME)
            publishers = {t: _publisher(session, target, cls) for t, cls in topics.items()}
            try:
                if presence.alive & LISTENERS:
                    for publisher in publishers.values():
                        publisher.wait_matched(MATCH_S)
                begun = time.perf_counter()
                count, passes, span = _play(recording, publishers, topics, rate, loop, stop)
                return Played(target, count, passes, time.perf_counter() - begun, span)
            finally:
                for publisher in publishers.values():
                    publisher.close()
                token.undeclare()
                served.undeclare()
    finally:
        signal.signal(signal.SIGTERM, previous)


def _publisher(session: Any, rig: str, cls: type[msgs.Message]) -> bus.Publisher:
    encoding = "application/json" if cls.ENCODING == "json" else "application/cdr"
    return bus.Publisher(session, msgs.key(cls, rig), bus.Flow.EVENT, encoding)


def _play(
    recording: Recording,
    publishers: dict[str, bus.Publisher],
    topics: dict[str, type[msgs.Message]],
    rate: float | None,
    loop: bool,
    stop: threading.Event,
) -> tuple[int, int, float]:
    """Put the recording's messages; return (messages, passes begun, one pass's span in s)."""
    count = passes = span = 0
    try:
        while not stop.is_set():
            start, first = time.perf_counter_ns(), None
            passes += 1
            for m in recording.messages(publishers):
                first = m.log_time_ns if first is None else first
                if rate is not None:
                    wait = start + int((m.log_time_ns - first) / rate) - time.perf_counter_ns()
                    if wait > AHEAD_NS and stop.wait(wait / 1e9):
                        break
                publishers[m.topic].put(m.payload, _sample(topics[m.topic], m.payload))
                count += 1
                span = max(span, m.log_time_ns - first)
            if not loop:
                break
    except KeyboardInterrupt:
        pass
    return count, passes, span / 1e9


def _sample(cls: type[msgs.Message], payload: bytes) -> int | None:
    """The sample index of a CDR payload (its attachment); None for JSON or a malformed one."""
    if cls.ENCODING == "json":
        return None
    try:
        return msgs.header(cls, payload)[1]
    except msgs.MessageError:
        return None  # replayed as recorded: a malformed payload goes out as it was
