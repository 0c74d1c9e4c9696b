"""The recorder's MCAP writer: payloads as they arrive, and per-topic counters.

Payloads go into the file untouched (CDR or JSON, as on the bus), one schema per message
type and one channel per key expression (the channel topic). A ``run`` metadata record and
the config file (an attachment) are written at start, a ``summary`` metadata record with
per-topic counts and sample-index gaps at close. Times are integer nanoseconds; the MCAP
``sequence`` is the sample index (mod 2**32). Chunks are compressed with zstd (default),
lz4 or none (:data:`COMPRESSIONS`). A write the filesystem refuses (a full disk) raises a
RecordingError naming the file and its mount point; the file keeps every record written
before it, which the readers and ``lab recover`` read.
"""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO

import mcap
from mcap.writer import CompressionType, Writer

import lab
from lab.core import messages as msgs
from lab.errors import MessageError
from lab.recording.scan import RecordingError

PROFILES = ("", "lab")
COMPRESSIONS = ("zstd", "lz4", "none")
NS_PER_S = 1_000_000_000
MAX_REJECTED_KEYS = 64  # distinct unknown keys remembered; the rest count under "<other>"

_U32, _U64 = 2**32 - 1, 2**64 - 1


@dataclass(slots=True)
class TopicStats:
    """Counters of one topic. Sample-index gaps are counted for CDR (periodic) topics only."""

    count: int = 0  # messages written
    malformed: int = 0  # payloads refused: wrong size, bad header, bad JSON, bad times
    missing: int = 0  # sample indices skipped
    gaps: int = 0  # runs of skipped sample indices
    backwards: int = 0  # samples repeated or older than the last one
    first: int | None = None  # first and last sample index
    last: int | None = None

    def add(self, sample: int) -> None:
        """Count one sample index, in arrival order."""
        if self.last is None:
            self.first = self.last = sample
        elif sample == self.last + 1:
            self.last = sample
        elif sample > self.last:
            self.missing += sample - self.last - 1
            self.gaps += 1
            self.last = sample
        else:
            self.backwards += 1


@dataclass(frozen=True, slots=True)
class Summary:
    """The ``summary`` metadata record: per-topic counters and refused keys with counts."""

    topics: dict[str, TopicStats]
    rejected: dict[str, int]

    def to_metadata(self) -> dict[str, str]:
        data = {topic: json.dumps(asdict(s)) for topic, s in self.topics.items()}
        data["rejected"] = json.dumps(self.rejected)
        return data

    @classmethod
    def from_metadata(cls, data: Mapping[str, str]) -> Summary:
        items = dict(data)
        rejected = json.loads(items.pop("rejected", "{}"))
        return cls({t: TopicStats(**json.loads(v)) for t, v in items.items()}, rejected)

    @classmethod
    def total(cls, parts: Iterable[Summary], *, between: bool = True) -> Summary:
        """The counters of consecutive segments added up; with ``between``, a gap between one
        segment's last sample and the next one's first counts as missing (an overlap does
        not); without, only what is missing within each (windows apart on purpose)."""
        topics: dict[str, TopicStats] = {}
        rejected: dict[str, int] = {}
        for part in parts:
            for key, n in part.rejected.items():
                rejected[key] = rejected.get(key, 0) + n
            for topic, s in part.topics.items():
                t = topics.setdefault(topic, TopicStats())
                t.count += s.count
                t.malformed += s.malformed
                t.missing += s.missing
                t.gaps += s.gaps
                t.backwards += s.backwards
                if s.first is None or s.last is None:
                    continue
                if between and t.last is not None and s.first > t.last + 1:
                    t.missing += s.first - t.last - 1
                    t.gaps += 1
                t.first = s.first if t.first is None else t.first
                t.last = s.last if t.last is None else max(t.last, s.last)
        return cls(topics, rejected)


def lock(file: IO[bytes]) -> None:
    """Hold ``file`` as being written (an advisory lock, released when it closes)."""
    with suppress(OSError):  # a filesystem without locks: nothing to hold
        fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)


def in_use(path: Path) -> bool:
    """Whether a writer (of this or another process) holds ``path`` (see :func:`lock`)."""
    try:
        with open(path, "rb") as file:
            fcntl.flock(file, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    return False


def mount_point(path: Path) -> Path:
    """The mount point of the filesystem that holds ``path`` (its nearest existing folder)."""
    here = path.resolve().parent
    while not here.exists():
        here = here.parent
    device = here.stat().st_dev
    while here != here.parent and here.parent.stat().st_dev == device:
        here = here.parent
    return here


def sequenced(message_encoding: str) -> bool:
    """Whether a topic's sample indices are counted for gaps: CDR (periodic) ones only."""
    return message_encoding == "cdr"


class RecordingWriter:
    """Writes bus payloads to one MCAP file as they arrive.

    Not thread-safe, by design: the recorder daemon feeds it from one thread. Call
    :meth:`start` once, then :meth:`write` per sample, :meth:`maybe_flush` when idle, and
    :meth:`close` (or use it as a context manager). Flushing is driven by the times passed
    in, never by a clock read here.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        profile: str = "lab",
        flush_interval_ns: int = NS_PER_S,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
    ) -> None:
        if profile not in PROFILES:
            raise RecordingError(f"MCAP profile must be one of {PROFILES}, got {profile!r}")
        if flush_interval_ns <= 0:
            raise RecordingError(f"flush_interval_ns must be > 0, got {flush_interval_ns}")
        try:
            kind = CompressionType[compression.upper() or "NONE"]
        except KeyError:
            raise RecordingError(
                f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}"
            ) from None
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror}") from None
        lock(self._file)  # while open, no recorder beside it takes the file for unfinished
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kind)
        self.failed: RecordingError | None = None  # the write that failed (a full disk)
        self._profile = profile
        self._interval = flush_interval_ns
        self._last_flush = 0
        self._started = self._closed = False
        self._schemas: dict[type[msgs.Message], int] = {}
        self._topics: dict[str, tuple[type[msgs.Message], int, TopicStats, bool]] = {}
        self.rejected: dict[str, int] = {}

    def start(
        self,
        run: Mapping[str, str],
        config_file: str | os.PathLike[str] | None = None,
        *,
        time_ns: int,
    ) -> None:
        """Write the header, the ``run`` metadata and the config file (an attachment), and flush.

        ``time_ns`` is the log time of the attachment and starts the flush clock.
        """
        if self._started:
            raise RuntimeError("RecordingWriter.start() called twice")
        bad = [k for k, v in run.items() if not (isinstance(k, str) and isinstance(v, str))]
        if bad:
            raise TypeError(f"run metadata must map str to str; bad keys: {bad}")
        if config_file is not None:
            path = Path(config_file)
            try:
                config, mtime = path.read_bytes(), path.stat().st_mtime_ns
            except OSError as exc:
                raise RecordingError(f"cannot read {path}: {exc.strerror}") from None
        with self._io():
            self._writer.start(self._profile, f"lab {lab.__version__}; mcap {mcap.__version__}")
            self._started = True
            self._writer.add_metadata("run", dict(run))
            if config_file is not None:
                self._writer.add_attachment(mtime, time_ns, path.name, "application/toml", config)
        self.flush(time_ns)

    def write(
        self,
        key: str,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> bool:
        """Record one payload received on ``key``; False if the key or payload was refused.

        ``publish_time_ns`` and ``sequence`` default to the payload's stamp and sample index.
        Unknown keys and malformed payloads are counted (see :attr:`stats`), never raised.
        """
        if self.failed is not None:
            raise self.failed
        if not self._started or self._closed:
            raise RuntimeError("RecordingWriter.write() outside start() .. close()")
        topic = self._topics.get(key)
        if topic is None:
            topic = self._register(key)
            if topic is None:
                return False
        cls, channel, stats, periodic = topic
        try:
            if publish_time_ns is None or sequence is None:
                stamp, sample = msgs.header(cls, payload)
                if publish_time_ns is None:
                    publish_time_ns = msgs.stamp_to_ns(stamp)
                if sequence is None:
                    sequence = sample
            else:
                msgs.check(cls, payload)
            if not (0 <= log_time_ns <= _U64 and 0 <= publish_time_ns <= _U64):
                raise MessageError(f"{key}: times {log_time_ns}, {publish_time_ns} outside uint64")
        except MessageError:
            stats.malformed += 1
            self.maybe_flush(log_time_ns)
            return False
        with self._io():
            self._writer.add_message(
                channel, log_time_ns, payload, publish_time_ns, sequence & _U32
            )
        self.maybe_flush(log_time_ns)
        stats.count += 1
        if periodic:
            stats.add(sequence)
        return True

    def _register(self, key: str) -> tuple[type[msgs.Message], int, TopicStats, bool] | None:
        try:
            _, cls = msgs.parse_key(key)
        except MessageError:
            known = key in self.rejected or len(self.rejected) < MAX_REJECTED_KEYS
            name = key if known else "<other>"
            self.rejected[name] = self.rejected.get(name, 0) + 1
            return None
        s = msgs.schema(cls)
        with self._io():
            if cls not in self._schemas:
                self._schemas[cls] = self._writer.register_schema(s.name, s.encoding, s.data)
            channel = self._writer.register_channel(key, s.message_encoding, self._schemas[cls])
        topic = self._topics[key] = (cls, channel, TopicStats(), sequenced(s.message_encoding))
        return topic

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record ``name`` (a window's, at its close)."""
        with self._io():
            self._writer.add_metadata(name, dict(data))

    def maybe_flush(self, now_ns: int) -> bool:
        """Flush if ``now_ns`` is ``flush_interval_ns`` or more from the last flush.

        Either way: a clock stepped back by that much also flushes, and restarts the count.
        """
        if abs(now_ns - self._last_flush) >= self._interval:
            self.flush(now_ns)
            return True
        return False

    def flush(self, now_ns: int) -> None:
        """Close the open chunk and hand everything to the OS (no fsync)."""
        with self._io():
            self._writer.flush()
        self._last_flush = now_ns

    @contextmanager
    def _io(self) -> Iterator[None]:
        """Writes to the file: an OSError (a full disk) becomes a RecordingError naming the
        file and its filesystem, and the file is closed as it stands (readable up to the
        last complete record); every later write raises the same error."""
        if self.failed is not None:
            raise self.failed
        try:
            yield
        except OSError as exc:
            self.failed = RecordingError(
                f"cannot write {self.path} on {mount_point(self.path)}: {exc.strerror}"
            )
            self._closed = True
            with suppress(OSError):
                self._file.close()
            raise self.failed from None

    @property
    def size(self) -> int:
        """Bytes handed to the file so far (the open chunk is not counted)."""
        return 0 if self._file.closed else self._file.tell()

    @property
    def stats(self) -> Summary:
        """Counters so far, per topic (the full key expression), and refused keys."""
        return Summary({k: t[2] for k, t in self._topics.items()}, dict(self.rejected))

    def close(self) -> Summary:
        """Write the ``summary`` metadata, the index and footer, and close the file."""
        if not self._closed:
            if not self._started:
                self.start({}, time_ns=0)
            with self._io():
                self._writer.add_metadata("summary", self.stats.to_metadata())
                self._writer.finish()
            self._closed = True
            self._file.close()
        return self.stats

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
