"""Putting samples on a key and taking them off: Flow, Publisher, Received, Fifo, Latest.

Delivery (``Flow``): state, reference, command and events use ``BLOCK``: never dropped, a
stalled subscriber stalls the publisher (zenoh closes the link after 5 s). Loop topics
get ``Priority.REAL_TIME``. Telemetry and simulator truth use ``DROP`` at ``Priority.DATA``:
under congestion they lose samples (the recorder counts gaps) but never delay the loop.
The sample index travels as an 8-byte little-endian attachment (the recorder needs no
decoding for ``sequence``); every put carries zenoh's HLC timestamp.

Blocks: a publisher of ``block`` > 1 samples puts them ``block`` at a time, as one zenoh
message (attachment :data:`_BLOCK`; payload, for each sample: its index and put time as two
little-endian uint64, its length as a uint32, its bytes). Every subscriber here hands a block
over as the samples it holds, each with its own index and put time: a consumer sees one
sample per sample. A publisher with a ``loop_key`` also puts each sample there at once, on
its own: the loop's link (``lab.core.messages.loop_key``), which only the loop's other end
subscribes to, so that each sample crosses the bus once on the loop's path and everyone else
(recorder, hub, viewers) takes it in the blocks.

Subscribers: ``Latest`` (the loop) blocks in zenoh's own channel with the GIL released,
with timeouts added by a watchdog; ``Fifo`` (the recorder) is a direct callback on zenoh's
network thread (``indirect=False``: no Python thread, so an unclosed one never keeps the
interpreter alive) into an unbounded queue.
"""

from __future__ import annotations

import functools
import queue
import struct
import threading
import time
from collections.abc import Iterator
from enum import Enum
from typing import NamedTuple

import zenoh

from lab.bus.session import Declared


class Flow(Enum):
    """Delivery class of a topic: (congestion control, priority)."""

    LOOP = (zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME)  # state, reference, command
    EVENT = (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH)  # events, switches
    TELEMETRY = (zenoh.CongestionControl.DROP, zenoh.Priority.DATA)  # truth, controller terms


class Publisher(Declared):
    """Puts bytes on one key; ``seq`` (the sample index) travels as the attachment. With
    ``block`` > 1 the samples wait until ``block`` of them go as one message (or ``flush``,
    or ``close``); with a ``loop_key`` each sample also goes there at once, alone."""

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        flow: Flow,
        encoding: str,
        block: int = 1,
        loop_key: str | None = None,
    ) -> None:
        congestion, priority = flow.value
        self.key = key_expr
        declare = functools.partial(
            session.declare_publisher,
            encoding=zenoh.Encoding(encoding),
            congestion_control=congestion,
            priority=priority,
        )
        self._pub = declare(key_expr)
        self._loop = None if loop_key is None else declare(loop_key)
        self._block = block
        self._held: list[bytes] = []
        super().__init__(self._pub)

    def put(self, payload: bytes, seq: int | None = None) -> None:
        """Publish ``payload``; ``seq`` must be in 0 .. 2**64 - 1 (in a block: given)."""
        attachment = None if seq is None else seq.to_bytes(8, "little")
        if self._loop is not None:
            self._loop.put(payload, attachment=attachment)
        if self._block == 1:
            self._pub.put(payload, attachment=attachment)
            return
        self._held.append(_ENTRY.pack(seq, time.time_ns(), len(payload)) + payload)
        if len(self._held) >= self._block:
            self.flush()

    def flush(self) -> None:
        """Put the samples a block holds now, if any, as one message."""
        if self._held:
            self._pub.put(b"".join(self._held), attachment=_BLOCK)
            self._held = []

    def close(self) -> None:
        if self._open:
            self.flush()
            if self._loop is not None:
                self._loop.undeclare()
        super().close()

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
    timestamp: zenoh.Timestamp | None = None  # the put's HLC stamp: its id is the publisher's

    @property
    def publisher(self) -> str:
        """The zenoh id of the session that published the sample ("unknown" without a stamp)."""
        return "unknown" if self.timestamp is None else str(self.timestamp.get_id())


def _received(sample: zenoh.Sample) -> list[Received]:
    """The samples a zenoh sample holds: itself, or each of a block's."""
    now = time.time_ns()
    attachment = sample.attachment
    stamp = sample.timestamp
    key, payload = str(sample.key_expr), sample.payload.to_bytes()
    raw = None if attachment is None else attachment.to_bytes()
    if raw == _BLOCK:
        return list(_unpacked(key, payload, now, stamp))
    return [
        Received(
            key,
            payload,
            None if raw is None else int.from_bytes(raw, "little"),
            None if stamp is None else stamp.get_time_as_ntp64().as_nanos(),
            now,
            stamp,
        )
    ]


def _unpacked(
    key: str, block: bytes, now: int, stamp: zenoh.Timestamp | None
) -> Iterator[Received]:
    """A block's samples, up to the first that is cut short (a stranger's bytes: no error)."""
    at = 0
    while at + _ENTRY.size <= len(block):
        seq, sent_ns, size = _ENTRY.unpack_from(block, at)
        at += _ENTRY.size
        if at + size > len(block):
            return
        yield Received(key, block[at : at + size], seq, sent_ns, now, stamp)
        at += size


_BLOCK = b"\x00block"  # the attachment of a block of samples
_ENTRY = struct.Struct("<QQI")  # a block's sample: index, put time (ns since the epoch), length
_WAKE = b"\x00wake"  # attachment of the session-local samples that end a Latest.get at its timeout


def _wake_ticket(sample: zenoh.Sample) -> int | None:
    attachment = sample.attachment
    if attachment is None or len(attachment) != len(_WAKE) + 8:
        return None
    raw = attachment.to_bytes()
    return int.from_bytes(raw[len(_WAKE) :], "little") if raw.startswith(_WAKE) else None


class Fifo(Declared):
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
            for r in _received(sample):
                self._queue.put(r)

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


class Tap(Declared):
    """Every sample of a key expression in arrival order, queued inside zenoh and taken in
    batches by polling (the recorder's): no Python runs per sample until it is taken.

    The queue holds ``capacity`` samples (minutes of a run at 1 kHz); a consumer that far
    behind would make zenoh block its publishers, as lossless delivery must. With ``ring``
    it holds the newest ``capacity`` samples instead, dropping the oldest: never blocking.
    """

    def __init__(
        self, session: zenoh.Session, key_expr: str, capacity: int = 1 << 20, *, ring: bool = False
    ) -> None:
        self.key = key_expr
        channel = zenoh.handlers.RingChannel if ring else zenoh.handlers.FifoChannel
        self._sub = session.declare_subscriber(key_expr, channel(capacity))
        super().__init__(self._sub)

    def take(self) -> list[Received]:
        """Every sample queued now, oldest first (empty: none)."""
        out = []
        while (sample := self._sub.try_recv()) is not None:
            if _wake_ticket(sample) is None:
                out.extend(_received(sample))
        return out


class Latest(Declared):
    """The newest sample of one key (no wildcards), for one consumer thread: the loop's inbox.

    ``get`` blocks inside zenoh's channel with the GIL released (Ctrl-C still works). The
    channel has no timeout, so a watchdog thread ends a ``get`` at its deadline with a
    session-local wake sample. Between gets it sleeps until the deadline the last two
    foretell (the device's come once per sample, T apart), so a get due then, or up to
    ``SLACK_S`` before, needs no wake-up of the watchdog: it runs about once per sample, and
    a get may end up to ``SLACK_S`` after its deadline. Samples a newer one replaced are not
    counted: gaps show in ``Received.seq``. Call ``get``, ``poll`` and ``close`` from one thread.
    """

    SLACK_S = 50e-6  # how late a get may end past its deadline rather than wake the watchdog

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
        self._last: float | None = None  # the last get's deadline
        self._period: float | None = None  # the time from the get's deadline before it to it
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
        got = [] if sample is None else _received(sample)
        return got[-1] if got else None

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
                deadline = self._deadline = time.monotonic() + timeout
                if self._last is not None:
                    self._period = deadline - self._last
                self._last = deadline
                if self._sleep_until is None or deadline < self._sleep_until - self.SLACK_S:
                    self._cv.notify()  # rarely: the watchdog sleeps towards the foretold one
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
                if deadline is not None and now >= deadline:
                    self._deadline = None
                    attachment = _WAKE + self._ticket.to_bytes(8, "little")
                    self._session.put(
                        self.key,
                        b"",
                        attachment=attachment,
                        allowed_destination=zenoh.Locality.SESSION_LOCAL,
                    )
                    continue
                alarm = deadline if deadline is not None else self._foretold(now)
                self._sleep_until = alarm
                self._cv.wait(None if alarm is None else alarm - now)

    def _foretold(self, now: float) -> float | None:
        """The next get's deadline if gets keep their period (None: none foretold yet)."""
        if self._last is None or self._period is None or self._period <= 0:
            return None
        ahead = self._last + self._period
        return ahead if ahead > now else None

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        super().close()
