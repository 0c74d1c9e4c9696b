"""MCAP recordings: the recorder's writer, crash recovery, and the reader analysis uses.

No zenoh here. Payloads go into the file untouched (CDR or JSON, as on the bus), one
schema per message type and one channel per key expression (the channel topic).
A ``run`` metadata record and the config file (an attachment) are written at start, a
``summary`` metadata record with per-topic counts and sample-index gaps at close.
Times are integer nanoseconds; the MCAP ``sequence`` is the sample index (mod 2**32).

A recording killed mid-run loses at most the messages since its last flush; :func:`recover`
rebuilds an indexed file from what is left, and :class:`Recording` reads every intact
message of a truncated file with a :class:`TruncatedRecordingWarning`, never an exception.
"""

from __future__ import annotations

import io
import itertools
import json
import os
import struct
import warnings
import zlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import lz4.frame
import mcap
import mcap.records as rec
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import lab
from lab.core import messages as msgs
from lab.errors import LabError, MessageError

MAGIC = b"\x89MCAP0\r\n"
PROFILES = ("", "lab")
NS_PER_S = 1_000_000_000
MAX_REJECTED_KEYS = 64  # distinct unknown keys remembered; the rest count under "<other>"

_U32, _U64 = 2**32 - 1, 2**64 - 1
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CORRUPT = (McapError, struct.error, ValueError)  # what an unreadable record raises


class RecordingError(LabError, ValueError):
    """A recording cannot be opened, read or written."""


class TruncatedRecordingWarning(UserWarning):
    """A recording ended early or held unreadable records; the intact messages were read."""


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


def _sequenced(message_encoding: str) -> bool:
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
            raise RecordingError(f"compression must be zstd, lz4 or '': {compression!r}") from None
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kind)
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
        if not self._started or self._closed:
            raise RuntimeError("RecordingWriter.write() outside start() .. close()")
        topic = self._topics.get(key)
        if topic is None:
            topic = self._register(key)
            if topic is None:
                return False
        cls, channel, stats, sequenced = topic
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
        self._writer.add_message(channel, log_time_ns, payload, publish_time_ns, sequence & _U32)
        self.maybe_flush(log_time_ns)
        stats.count += 1
        if sequenced:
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
        if cls not in self._schemas:
            self._schemas[cls] = self._writer.register_schema(s.name, s.encoding, s.data)
        channel = self._writer.register_channel(key, s.message_encoding, self._schemas[cls])
        topic = self._topics[key] = (cls, channel, TopicStats(), _sequenced(s.message_encoding))
        return topic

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
        self._writer.flush()
        self._last_flush = now_ns

    @property
    def stats(self) -> Summary:
        """Counters so far, per topic (the full key expression), and refused keys."""
        return Summary({k: t[2] for k, t in self._topics.items()}, dict(self.rejected))

    def close(self) -> Summary:
        """Write the ``summary`` metadata, the index and footer, and close the file."""
        if not self._closed:
            if not self._started:
                self.start({}, time_ns=0)
            self._closed = True
            self._writer.add_metadata("summary", self.stats.to_metadata())
            self._writer.finish()
            self._file.close()
        return self.stats

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- reading ----------------------------------------------------------------------------


class RawMessage(NamedTuple):
    """One message as recorded: the payload is the bus payload, untouched."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class ChannelInfo:
    """One channel: its topic (key expression), encodings and message type, if ours."""

    topic: str
    message_encoding: str
    schema_name: str
    type: type[msgs.Message] | None
    count: int  # messages in the file (the intact ones, if truncated)


@dataclass(frozen=True, slots=True)
class TopicData:
    """Every message of one topic, in file order: times and sequences as arrays."""

    log_time_ns: np.ndarray  # uint64
    publish_time_ns: np.ndarray  # uint64
    sequence: np.ndarray  # uint32
    payloads: list[bytes]  # for messages.decode_many


def is_unfinished(path: str | os.PathLike[str]) -> bool:
    """Whether the file lacks the closing magic (its writer was killed or is still writing)."""
    try:
        with open(path, "rb") as f:
            if f.seek(0, io.SEEK_END) < 2 * len(MAGIC):
                return True
            f.seek(-len(MAGIC), io.SEEK_END)
            return f.read() != MAGIC
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}") from None


# A scan's items: records, and messages as (channel id, log, publish, sequence, payload).
_Record = rec.Header | rec.Schema | rec.Channel | rec.Metadata | rec.Attachment
_RECORDS = {
    Opcode.HEADER: rec.Header,
    Opcode.SCHEMA: rec.Schema,
    Opcode.CHANNEL: rec.Channel,
    Opcode.METADATA: rec.Metadata,
    Opcode.ATTACHMENT: rec.Attachment,
}


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode {opcode}"


def _record(opcode: int, body: bytes) -> _Record | tuple | None:
    if opcode == Opcode.MESSAGE:
        channel, sequence, log_time, publish_time = _MESSAGE.unpack_from(body)
        return (channel, log_time, publish_time, sequence, body[_MESSAGE.size :])
    cls = _RECORDS.get(opcode)
    return None if cls is None else cls.read(ReadDataStream(io.BytesIO(body)))


def _decompress(chunk: rec.Chunk) -> bytes:
    try:
        if chunk.compression == "zstd":
            data = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise ValueError(f"unsupported compression {chunk.compression!r}")
    except (zstandard.ZstdError, RuntimeError) as exc:  # lz4 raises RuntimeError
        raise ValueError(f"{chunk.compression} decompression failed: {exc}") from None
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _chunk(body: bytes) -> list[_Record | tuple]:
    """The records of one chunk, all or nothing (ValueError if any is unreadable)."""
    data = _decompress(rec.Chunk.read(ReadDataStream(io.BytesIO(body))))
    items: list[_Record | tuple] = []
    pos = 0
    while pos < len(data):
        opcode, length = _RECORD.unpack_from(data, pos)
        start, pos = pos + _RECORD.size, pos + _RECORD.size + length
        if pos > len(data):
            raise ValueError("a record overruns its chunk")
        item = _record(opcode, data[start:pos])
        if item is not None:
            items.append(item)
    return items


class _Scan:
    """One pass over a file's data section, in file order, tolerant of damage.

    Index and summary records are skipped; a corrupt record or chunk is skipped whole and
    noted in ``problems``, as are messages on unknown channels; a truncated tail ends the
    scan with ``complete`` False.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.complete = False
        self.problems: list[str] = []

    def __iter__(self) -> Iterator[_Record | RawMessage]:
        topics: dict[int, str] = {}
        orphans = 0
        for item in self._items():
            if type(item) is tuple:
                topic = topics.get(item[0])
                if topic is None:
                    orphans += 1
                else:
                    yield RawMessage(topic, *item[1:])
            else:
                if isinstance(item, rec.Channel):
                    topics.setdefault(item.id, item.topic)
                yield item
        if orphans:
            self.problems.append(f"{orphans} messages on unknown channels")

    def _items(self) -> Iterator[_Record | tuple]:
        try:
            f = open(self.path, "rb")
        except OSError as exc:
            raise RecordingError(f"cannot read {self.path}: {exc.strerror}") from None
        with f:
            size = os.fstat(f.fileno()).st_size
            magic = f.read(len(MAGIC))
            if not MAGIC.startswith(magic):
                raise RecordingError(f"{self.path} is not an MCAP file")
            if magic != MAGIC:
                self.problems.append(f"ends at byte {len(magic)}, inside the leading magic")
                return
            pos = len(MAGIC)
            while not self.complete:
                head = f.read(_RECORD.size)
                if len(head) < _RECORD.size:
                    self.problems.append(f"ends at byte {pos} without a data-end record")
                    return
                opcode, length = _RECORD.unpack(head)
                name, end = _opcode_name(opcode), pos + _RECORD.size + length
                if end > size:
                    self.problems.append(f"truncated at byte {pos}, in a {name} record")
                    return
                if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                    self.complete = True
                elif opcode == Opcode.CHUNK or opcode == Opcode.MESSAGE or opcode in _RECORDS:
                    body = f.read(length)
                    try:
                        items = _chunk(body) if opcode == Opcode.CHUNK else [_record(opcode, body)]
                    except _CORRUPT as exc:
                        self.problems.append(f"skipped a corrupt {name} at byte {pos}: {exc}")
                        items = []
                    yield from (i for i in items if i is not None)
                else:
                    f.seek(length, io.SEEK_CUR)
                pos = end


class Recording:
    """A recording opened for reading, finished or truncated.

    A finished file is described from its summary section, anything else by one scan.
    Damage (a truncated tail, a corrupt chunk) gives one :class:`TruncatedRecordingWarning`
    per Recording, and every intact message is still read. Messages come in file order,
    which is receive order for the recorder's files.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.finished = not is_unfinished(self.path)
        self.profile = self.library = ""
        self.channels: dict[str, ChannelInfo] = {}  # by topic
        self.metadata: dict[str, dict[str, str]] = {}  # by record name; the last one wins
        self.attachments: list[rec.Attachment] = []
        self._warned = False
        if not (self.finished and self._load_index()):
            self._load_scan()

    def _load_index(self) -> bool:
        try:
            with open(self.path, "rb") as f:
                reader = make_reader(f)
                header, summary = reader.get_header(), reader.get_summary()
                if summary is None:
                    return False
                by_id = summary.statistics.channel_message_counts if summary.statistics else {}
                counts: dict[str, int] = {}
                for c in summary.channels.values():
                    counts[c.topic] = counts.get(c.topic, 0) + by_id.get(c.id, 0)
                self._set_channels(summary.channels.values(), summary.schemas, counts)
                self.metadata = {m.name: m.metadata for m in reader.iter_metadata()}
                self.attachments = list(reader.iter_attachments())
        except _CORRUPT:
            return False
        self.profile, self.library = header.profile, header.library
        return True

    def _load_scan(self) -> None:
        schemas: dict[int, rec.Schema] = {}
        channels: dict[int, rec.Channel] = {}
        counts: dict[str, int] = {}
        for item in self._walk():
            if isinstance(item, RawMessage):
                counts[item.topic] = counts.get(item.topic, 0) + 1
            elif isinstance(item, rec.Header):
                self.profile, self.library = item.profile, item.library
            elif isinstance(item, rec.Schema):
                schemas.setdefault(item.id, item)
            elif isinstance(item, rec.Channel):
                channels.setdefault(item.id, item)
            elif isinstance(item, rec.Metadata):
                self.metadata[item.name] = item.metadata
            else:
                self.attachments.append(item)
        self._set_channels(channels.values(), schemas, counts)

    def _set_channels(
        self,
        channels: Iterable[rec.Channel],
        schemas: Mapping[int, rec.Schema],
        counts: Mapping[str, int],
    ) -> None:
        """One ChannelInfo per topic; ``counts`` are per topic (channels on one topic add up)."""
        for c in channels:
            schema = schemas.get(c.schema_id)
            self.channels[c.topic] = ChannelInfo(
                c.topic,
                c.message_encoding,
                schema.name if schema else "",
                _type_of(c.topic),
                counts.get(c.topic, 0),
            )

    def _walk(self) -> Iterator[_Record | RawMessage]:
        """A scan of the file that warns, once per Recording, about what it could not read."""
        scan = _Scan(self.path)
        read = 0
        for item in scan:
            read += isinstance(item, RawMessage)
            yield item
        problems = scan.problems or ([] if self.finished else ["no summary and footer"])
        if problems and not self._warned:
            self._warned = True
            warnings.warn(
                f"{self.path}: {'; '.join(problems)}; read {read} intact messages "
                "(`lab recover` rebuilds an indexed file)",
                TruncatedRecordingWarning,
                stacklevel=3,
            )

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Every intact message (of ``topics``, if given), in file order."""
        wanted = None if topics is None else set(topics)
        for item in self._walk():
            if isinstance(item, RawMessage) and (wanted is None or item.topic in wanted):
                yield item

    def by_topic(self, topics: Iterable[str] | None = None) -> dict[str, TopicData]:
        """Every intact message per topic, in one pass: ``decode_many(cls, d.payloads)``."""
        columns: dict[str, tuple[list[int], list[int], list[int], list[bytes]]] = {}
        for topic, log_time, publish_time, sequence, payload in self.messages(topics):
            cols = columns.get(topic) or columns.setdefault(topic, ([], [], [], []))
            cols[0].append(log_time)
            cols[1].append(publish_time)
            cols[2].append(sequence)
            cols[3].append(payload)
        return {
            t: TopicData(np.array(a, np.uint64), np.array(b, np.uint64), np.array(c, np.uint32), d)
            for t, (a, b, c, d) in columns.items()
        }

    @property
    def summary(self) -> Summary | None:
        """The writer's ``summary`` record, or None (a killed recorder writes none)."""
        data = self.metadata.get("summary")
        if data is None:
            return None
        try:
            return Summary.from_metadata(data)
        except (ValueError, TypeError) as exc:
            raise RecordingError(f"{self.path}: malformed summary metadata: {exc}") from None


def _type_of(topic: str) -> type[msgs.Message] | None:
    try:
        return msgs.parse_key(topic)[1]
    except MessageError:
        return None


# ---- recovery ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RecoveryReport:
    """What :func:`recover` copied, and what it could not."""

    source: Path
    destination: Path
    complete: bool  # the source's data section was read to its end
    messages: int
    channels: int
    metadata: int
    attachments: int
    problems: tuple[str, ...]


def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> RecoveryReport:
    """Rebuild an indexed, finished MCAP file at ``dst`` from a (truncated) one at ``src``.

    Schemas, channels, messages (untouched, in file order), metadata and attachments are
    kept. A ``summary`` record is recomputed from the messages if the source has none, and
    a ``recovery`` record names the source and what was lost.
    """
    src, dst = Path(src), Path(dst)
    if dst.exists() and dst.resolve() == src.resolve():
        raise RecordingError(f"recover: source and destination are the same file: {src}")
    scan = _Scan(src)
    items = iter(scan)
    first = next(items, None)  # raises RecordingError now if src is unreadable
    header = first if isinstance(first, rec.Header) else rec.Header("", "")
    try:
        f = open(dst, "wb")
    except OSError as exc:
        raise RecordingError(f"cannot write {dst}: {exc.strerror}") from None
    schemas: dict[int, int] = {}
    channels: dict[str, tuple[int, TopicStats, bool]] = {}  # by topic
    metadata: list[str] = []
    attachments = 0
    with f:
        w = Writer(f)
        w.start(header.profile, header.library or f"lab {lab.__version__}")
        for item in itertools.chain(() if first is header else (first,), items):
            if isinstance(item, RawMessage):
                channel, stats, sequenced = channels[item.topic]
                w.add_message(
                    channel, item.log_time_ns, item.payload, item.publish_time_ns, item.sequence
                )
                stats.count += 1
                if sequenced:
                    stats.add(item.sequence)
            elif isinstance(item, rec.Schema) and item.id not in schemas:
                schemas[item.id] = w.register_schema(item.name, item.encoding, item.data)
            elif isinstance(item, rec.Channel) and item.topic not in channels:
                sid = schemas.get(item.schema_id, 0)
                channel = w.register_channel(item.topic, item.message_encoding, sid, item.metadata)
                channels[item.topic] = (channel, TopicStats(), _sequenced(item.message_encoding))
            elif isinstance(item, rec.Metadata):
                w.add_metadata(item.name, item.metadata)
                metadata.append(item.name)
            elif isinstance(item, rec.Attachment):
                a = item
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
                attachments += 1
        if "summary" not in metadata:
            stats = {topic: c[1] for topic, c in channels.items()}
            w.add_metadata("summary", Summary(stats, {}).to_metadata())
        w.add_metadata(
            "recovery",
            {
                "source": str(src),
                "complete": str(scan.complete).lower(),
                "problems": "; ".join(scan.problems),
            },
        )
        w.finish()
    return RecoveryReport(
        src,
        dst,
        scan.complete,
        sum(c[1].count for c in channels.values()),
        len(channels),
        len(metadata),
        attachments,
        tuple(scan.problems),
    )
