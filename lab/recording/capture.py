"""What the recorder keeps besides a whole run: the bus's newest samples (:class:`Held`, what
`lab snapshot` asks for) and windows around triggers (:class:`WindowedWriter`, `lab up
--trigger`), one segment each.

Both go by sample index. A window's segment is a complete recording (``run`` metadata, the
config, ``summary``) with a ``window`` metadata record: its first and last sample, the
sample where a trigger first held and the text of each that held. Conditions are evaluated
on the frame ``lab.load`` would make of the same samples (:func:`lab.analysis.frames.
frame_of_payloads`), ``SETTLE_S`` behind the newest sample of the lossless topics they read,
so that lossy topics and events of those samples have come; event kinds count when their
event arrives. Nothing here runs in the loop's processes.
"""

from __future__ import annotations

import json
import tempfile
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from lab.analysis.frames import frame_columns, frame_of_payloads
from lab.core import messages as msgs
from lab.core.triggers import Trigger, Window, Windows, compile_trigger
from lab.errors import ConfigError, MessageError
from lab.recording.segments import next_segment, segment_path
from lab.recording.writer import RecordingWriter, Summary

__all__ = ["SETTLE_S", "Held", "WindowedWriter", "compile_triggers", "sample_of", "write_snapshot"]

SETTLE_S = 0.05  # conditions wait this long behind the newest lossless sample they read
EVAL_S = 0.1  # how often the windowed writer evaluates its triggers
LOSSLESS = (msgs.RigState.SUFFIX, msgs.Reference.SUFFIX, msgs.Command.SUFFIX)
_EVENTS = "/" + msgs.Event.SUFFIX


class Arrived(Protocol):
    """A sample off the bus (``lab.bus.Received``)."""

    key: str
    payload: bytes
    seq: int | None
    sent_ns: int | None
    received_ns: int


def sample_of(key: str, payload: bytes, seq: int | None) -> int | None:
    """The sample index of a message: its attachment's, or an event's own; None if none."""
    if seq is not None:
        return seq
    event = _event(key, payload)
    return None if event is None else event.sample


def _event(key: str, payload: bytes) -> msgs.Event | None:
    if not key.endswith(_EVENTS):
        return None
    try:
        return msgs.decode(msgs.Event, payload)
    except MessageError:
        return None


def compile_triggers(texts: Iterable[str], topics: Iterable[str]) -> list[Trigger]:
    """The triggers ``texts`` over the frame of a run's ``topics`` (suffixes); ConfigError
    naming the first that does not compile."""
    columns = frame_columns(topics)
    try:
        return [compile_trigger(t, columns) for t in texts]
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


class Held:
    """The messages of the newest ``samples`` sample indices of the bus (by ``clock``'s key,
    the state), and the newest sample index of every key."""

    def __init__(self, samples: int, clock: str) -> None:
        self.samples, self.clock = samples, clock
        self.newest: dict[str, int] = {}
        self._items: deque[tuple[int, Arrived]] = deque()

    def add(self, r: Arrived, sample: int | None) -> None:
        if sample is None:
            return
        self._items.append((sample, r))
        if sample > self.newest.get(r.key, -1):
            self.newest[r.key] = sample

    def trim(self) -> None:
        """Forget what is older than the newest ``samples`` samples."""
        cutoff = self.newest.get(self.clock, -1) - self.samples
        while self._items and self._items[0][0] <= cutoff:
            self._items.popleft()

    def last(self, n: int, top: int | None = None) -> tuple[range, list[Arrived]]:
        """The ``n`` samples up to ``top`` (default: the newest state), as many as are held,
        and their messages, as they came."""
        top = self.newest.get(self.clock, -1) if top is None else top
        span = range(max(top - n + 1, 0, self._items[0][0] if self._items else 0), top + 1)
        return span, [r for s, r in self._items if s in span]


_Item = tuple[str, str, bytes, int, int | None, int | None]  # key, suffix, payload, times, seq


def write_snapshot(
    span: range,
    messages: Sequence[Arrived],
    run: Mapping[str, str],
    config_file: Any,
    compression: str,
) -> bytes:
    """An MCAP file (its bytes) of ``messages``, the samples ``span`` of a run: its ``run``
    metadata and config, as a recording's, and a ``snapshot`` record naming the span."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "snapshot.mcap"
        with RecordingWriter(path, compression=compression) as writer:
            writer.start(run, config_file, time_ns=messages[0].received_ns if messages else 0)
            for r in messages:
                writer.write(r.key, r.payload, r.received_ns, r.sent_ns, r.seq)
            writer.metadata(
                "snapshot", {"first_sample": str(span.start), "last_sample": str(span.stop - 1)}
            )
        return path.read_bytes()


class WindowedWriter:
    """Writes only the samples within ``pre`` before to ``post`` after (sample counts) each
    sample where one of ``triggers`` held: a segment of ``base`` per window. ``make(path)``
    opens a segment; ``dt`` (s) and ``links`` (m) make the frame the conditions read.
    The interface is the recorder's other writers' (start, write, maybe_flush, stats, close).
    """

    def __init__(
        self,
        base: Path,
        make: Callable[[Path], RecordingWriter],
        triggers: Sequence[Trigger],
        pre: int,
        post: int,
        dt: float,
        links: tuple[float, float],
    ) -> None:
        self.base, self._make, self.dt, self.links = base, make, dt, links
        self.windows = Windows(pre, post)
        self.conditions = [t for t in triggers if t.columns]
        self.kinds: dict[str, list[str]] = {}  # event kind: the triggers that are just it
        for t in triggers:
            for kind in t.events if not t.columns else ():
                self.kinds.setdefault(kind, []).append(t.text)
        columns = frame_columns(msgs.REGISTRY)
        self._reads = {s for t in self.conditions for c in t.columns for s in columns.get(c, ())}
        self._waits = sorted((self._reads & set(LOSSLESS)) or {msgs.RigState.SUFFIX})
        self._settle = round(SETTLE_S / dt)
        self._pending: dict[int, list[_Item]] = {}  # by sample, until its window is known
        self._newest: dict[str, int] = {}  # by suffix
        self._suffix: dict[str, str | None] = {}
        self._evaluated = self._decided = -1
        self._evaluated_ns = 0
        self._open: dict[int, RecordingWriter] = {}  # by the window's first sample
        self._number = next_segment(base)
        self._run: Mapping[str, str] = {}
        self._config: Any = None
        self.paths: list[Path] = []
        self.closed: list[tuple[Window, Summary]] = []

    def start(self, run: Mapping[str, str], config_file: Any = None, *, time_ns: int) -> None:
        """Keep the ``run`` metadata and config file for every window's segment."""
        self._run, self._config, self._evaluated_ns = dict(run), config_file, time_ns

    def write(
        self,
        key: str,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> bool:
        """Hold one message until its window is known (False: not ours, or no sample index)."""
        suffix = self._suffix.get(key, "")
        if suffix == "":
            try:
                suffix = self._suffix[key] = msgs.parse_key(key)[1].SUFFIX
            except MessageError:
                suffix = self._suffix[key] = None
        event = _event(key, payload) if sequence is None else None  # decoded once
        sample = sequence if sequence is not None else None if event is None else event.sample
        if sample is None or suffix is None:
            return False
        item = (key, suffix, payload, log_time_ns, publish_time_ns, sequence)
        if sample <= self._decided:  # late: into its window if that is still open
            self._place(sample, item)
        else:
            self._pending.setdefault(sample, []).append(item)
        if sample > self._newest.get(suffix, -1):
            self._newest[suffix] = sample
        if self.kinds and event is not None:
            for text in self.kinds.get(event.kind, ()):
                self.windows.add(np.array([sample]), text)
        return True

    def maybe_flush(self, now_ns: int) -> bool:
        """Every ``EVAL_S``: evaluate the triggers, write what is decided, close windows."""
        if now_ns - self._evaluated_ns < EVAL_S * 1e9:
            return False
        self._evaluated_ns = now_ns
        self._step(final=False)
        for w in self._open.values():
            w.maybe_flush(now_ns)
        return True

    def _step(self, final: bool) -> None:
        if final:
            horizon = max(self._pending, default=self._evaluated)
        else:
            horizon = min(self._newest.get(s, -1) for s in self._waits) - self._settle
        if horizon > self._evaluated:
            self._evaluate(self._evaluated + 1, horizon)
            self._evaluated = horizon
        decided = horizon if final else self.windows.decided(self._evaluated)
        for sample in range(self._decided + 1, decided + 1):
            for item in self._pending.pop(sample, ()):
                self._place(sample, item)
        self._decided = max(self._decided, decided)
        for window in self.windows.close(None if final else self._evaluated):
            writer = self._open.pop(window.first, None)
            if writer is not None:
                writer.metadata("window", _window_metadata(window, self.windows, self.dt))
                self.closed.append((window, writer.close()))

    def _place(self, sample: int, item: _Item) -> None:
        window = self.windows.window_of(sample)
        if window is not None:
            key, _, payload, log_time_ns, publish_time_ns, seq = item
            self._segment(window, log_time_ns).write(
                key, payload, log_time_ns, publish_time_ns, seq
            )

    def _evaluate(self, first: int, last: int) -> None:
        if not self.conditions:
            return
        payloads: dict[str, list[bytes]] = {s: [] for s in self._reads}
        events: list[tuple[int, str]] = []
        sizes = {s: msgs.dtype(msgs.REGISTRY[s]).itemsize for s in self._reads}
        for sample in range(first, last + 1):
            for key, suffix, payload, *_ in self._pending.get(sample, ()):
                if suffix in sizes and len(payload) == sizes[suffix]:
                    payloads[suffix].append(payload)
                elif (event := _event(key, payload)) is not None:
                    events.append((sample, event.kind))
        if not any(payloads.values()):
            return
        frame = frame_of_payloads(payloads, self.dt, self.links)
        samples = frame["sample"].to_numpy()
        columns = {c: frame[c].to_numpy(np.float64) for c in frame.columns if c != "controller"}
        at = {
            k: np.isin(samples, [s for s, e in events if e == k])
            for k in {k for t in self.conditions for k in t.events}
        }
        for t in self.conditions:
            if t.columns <= columns.keys():  # else a topic it reads has not come: no sample holds
                self.windows.add(samples[t.holds(columns, at, len(samples))], t.text)

    def _segment(self, window: Window, log_time_ns: int) -> RecordingWriter:
        writer = self._open.get(window.first)
        if writer is None:
            path = segment_path(self.base, self._number)
            self._number += 1
            writer = self._open[window.first] = self._make(path)
            writer.start(self._run, self._config, time_ns=log_time_ns)
            self.paths.append(path)
        return writer

    @property
    def stats(self) -> Summary:
        """Every window's counters so far, added up (the samples between windows are not
        missing: they were left out)."""
        parts = [s for _, s in self.closed] + [w.stats for w in self._open.values()]
        return Summary.total(parts, between=False)

    def close(self) -> Summary:
        """Evaluate and write the rest, and close every window's segment."""
        self._step(final=True)
        return self.stats


def _window_metadata(window: Window, windows: Windows, dt: float) -> dict[str, str]:
    return {
        "first_sample": str(window.first),
        "last_sample": str(window.last),
        "trigger_sample": str(window.at),
        "triggers": json.dumps(list(window.triggers)),
        "pre_s": repr(windows.pre * dt),
        "post_s": repr(windows.post * dt),
    }
