"""MCAP recordings as numpy arrays: every message of each of our topics, packed by topic,
read at the field offsets of ``lab.core.messages.dtype``.

:func:`scan_file` reads any file (finished, truncated, unindexed, damaged): two worker
threads decompress the chunks and split their records by channel (numba kernels, no GIL),
and each topic's fixed-size payloads stay packed as rows of bytes (:class:`Payloads`).
:func:`open_indexed` takes a finished, indexed file apart without copying its messages:
its MessageIndex records give every topic's rows in each chunk, so :meth:`Indexed.read`
hands each chunk's payloads to the caller while the chunk is hot. :func:`read_columns`
reads payloads into float64 columns, field by field. (Pulling each column out of a
``decode_many`` view instead moves far more memory: its fields are unaligned and 150
bytes apart.) Both walk the file with :class:`lab.recording.scan.Framing`; chunk CRCs are
not checked, as by default in mcap's reader; record lengths are.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import mmap
import os
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mcap.records as rec
import numpy as np

from lab.core import messages as msgs
from lab.recording import kernels, scan
from lab.recording.kernels import leaves, read_columns
from lab.recording.scan import AT_DATA, CORRUPT, RECORDS, Chunk, Framing
from lab.recording.writer import Summary

__all__ = [
    "Indexed",
    "Payloads",
    "Scan",
    "TopicArrays",
    "fresh",
    "join_scans",
    "leaves",
    "open_indexed",
    "parse_topic",
    "read_columns",
    "scan_file",
    "workers",
]

_Kept = tuple[int, int, bytes, bool]  # a record to read: opcode, offset, body, inside a chunk


def fresh(shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    """An array on its own anonymous mapping, zero-filled by the OS.

    numpy asks for transparent huge pages above 4 MB; where the kernel compacts memory to
    serve them (THP defrag "madvise", a common default) that makes first touch slower.
    """
    dtype = np.dtype(dtype)
    nbytes = math.prod(shape) * dtype.itemsize
    if not nbytes:
        return np.zeros(shape, dtype)
    flags = mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS
    return np.frombuffer(mmap.mmap(-1, nbytes, flags=flags), dtype).reshape(shape)


def workers() -> ThreadPoolExecutor:
    """The pool of (at most two) threads that chunks and topics are read in."""
    return ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1))


def learn(channels: Iterable[rec.Channel], schemas: Mapping[int, rec.Schema]) -> None:
    """Make the telemetry types of a file's channels known from their schemas (a controller
    need not be installed to read its recording: ``messages.learn``)."""
    for c in channels:
        schema = schemas.get(c.schema_id)
        if schema is not None:
            msgs.learn(c.topic, schema.data)


def parse_topic(topic: str) -> tuple[str | None, type[msgs.Message] | None]:
    """(rig, message class) of one of our topics, (None, None) for any other."""
    try:
        return msgs.parse_key(topic)
    except msgs.MessageError:
        return None, None


# ---- scanning a file: every intact message, packed by topic ------------------------------


@dataclass(frozen=True, slots=True)
class Payloads:
    """Fixed-size messages of one topic in blocks of rows, (n, skip + size) uint8 each,
    the CDR payload at column ``skip`` (a scan keeps the record body before it).
    """

    blocks: tuple[np.ndarray, ...]
    skip: int = 0

    def __len__(self) -> int:
        return sum(len(b) for b in self.blocks)

    @classmethod
    def of(cls, table: np.ndarray) -> Payloads:
        """A contiguous structured array of ``messages.dtype``, as rows of its bytes."""
        return cls((table.view(np.uint8).reshape(len(table), table.dtype.itemsize),))

    def payload_bytes(self) -> np.ndarray:
        """All payloads, one (n, size) uint8 array (a copy)."""
        if not self.blocks:
            return np.zeros((0, 0), np.uint8)
        return np.concatenate([b[:, self.skip :] for b in self.blocks])


@dataclass(frozen=True, slots=True)
class _Block:
    """The messages of one channel in one chunk: packed rows, or single bodies."""

    channel: int
    bodies: np.ndarray | list[bytes]  # (n, width) uint8 if every width agrees


def _unpack(seg: Chunk) -> tuple[list[_Block], list[_Kept]]:
    """Decompress one segment and split it by channel (runs in a worker thread)."""
    buf = scan.decompress(seg, crc=False)
    ok, ids, counts, widths, bases, packed, lengths, others = kernels.split(buf)
    if not ok:
        raise ValueError(scan.OVERRUN)
    records = [
        (int(o), seg.at, buf[a : a + n].tobytes(), True) for o, a, n in others if o in RECORDS
    ]
    blocks, r = [], 0
    for cid, count, width, base in zip(
        ids.tolist(), counts.tolist(), widths.tolist(), bases.tolist()
    ):
        bodies: np.ndarray | list[bytes]
        if width >= 0:
            bodies = packed[base : base + count * width].reshape(count, width)
        else:
            ends = base + np.cumsum(lengths[r : r + count])
            bodies = [
                packed[e - n : e].tobytes()
                for e, n in zip(ends.tolist(), lengths[r : r + count].tolist())
            ]
        blocks.append(_Block(cid, bodies))
        r += count
    return blocks, records


@dataclass(frozen=True, slots=True)
class TopicArrays:
    """Every intact, well-formed message of one of our topics, in file (receive) order."""

    topic: str
    cls: type[msgs.Message]
    rows: Payloads  # CDR types: record bodies, payload at column AT_DATA (JSON: no blocks)
    messages: tuple[msgs.Message, ...]  # JSON types: the decoded messages
    json_heads: np.ndarray  # JSON types: (n, 4) int64 as heads()

    def __len__(self) -> int:
        return len(self.messages) or len(self.rows)

    def heads(self) -> np.ndarray:
        """(n, 4) int64: MCAP sequence, log time and publish time (ns), sample index."""
        if self.cls.ENCODING == "json":
            return self.json_heads
        at = AT_DATA + leaves(self.cls, "sample")[0][0]
        return np.concatenate(
            [kernels.heads(b, at) for b in self.rows.blocks] or [np.zeros((0, 4), np.int64)]
        )

    def values(self) -> np.ndarray:
        """The CDR payloads decoded: a structured array of ``messages.dtype(cls)``."""
        return msgs.decode_many(self.cls, self.rows.payload_bytes())


@dataclass(slots=True)
class Scan:
    """What one pass over a recording found: metadata, our topics, and what it could not read."""

    path: Path
    size: int = 0  # bytes
    complete: bool = False  # the data section was read to its end
    problems: list[str] = dataclasses.field(default_factory=list)
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    attachments: list[str] = dataclasses.field(default_factory=list)
    topics: dict[str, TopicArrays] = dataclasses.field(default_factory=dict)
    foreign: dict[str, int] = dataclasses.field(default_factory=dict)  # other topics: counts
    parts: tuple[Path, ...] = ()  # the segments joined into this scan (empty: one file)
    windows: tuple[dict[str, str], ...] = ()  # each segment's ``window`` record (triggers)

    @property
    def message_count(self) -> int:
        return sum(map(len, self.topics.values())) + sum(self.foreign.values())


def scan_file(path: str | Path) -> Scan:
    """Every intact message of an MCAP file, finished or truncated, grouped by topic.

    Chunks are decompressed and split in two worker threads (zstd and the numba kernels
    release the GIL). Damage is listed in ``problems``, never raised; RecordingError if the
    file cannot be read or is not MCAP.
    """
    framing = Framing(path)
    segments, top = framing.segments()
    records: list[_Kept] = [(o, at, body, False) for o, at, body in top]
    blocks: list[_Block] = []
    with workers() as pool:
        for seg, job in [(s, pool.submit(_unpack, s)) for s in segments]:
            try:
                got, inner = job.result()
            except CORRUPT as exc:
                framing.problems.append(scan.corrupt(seg.opcode, seg.at, exc))
                continue
            blocks += got
            records += inner
    out = Scan(framing.path, framing.size, framing.complete, framing.problems)
    _assemble(out, records, blocks)
    out.windows = (out.metadata["window"],) if "window" in out.metadata else ()
    return out


def join_scans(scans: list[Scan]) -> Scan:
    """The segments of one recording as one scan: each topic's messages in segment order
    (a sample two segments hold appears twice; events once), the first segment's ``run``
    metadata, the segments' ``summary`` counters added up, and their problems by file."""
    if len(scans) == 1:
        return scans[0]
    out = Scan(scans[0].path, parts=tuple(s.path for s in scans))
    out.windows = tuple(w for s in scans for w in s.windows)
    out.size = sum(s.size for s in scans)
    out.complete = all(s.complete for s in scans)
    out.problems = [f"{s.path.name}: {p}" for s in scans for p in s.problems]
    for s in reversed(scans):
        out.metadata |= s.metadata
    summaries = []
    for s in scans:
        with contextlib.suppress(KeyError, ValueError, TypeError):  # none, or malformed
            summaries.append(Summary.from_metadata(s.metadata["summary"]))
    if summaries:
        out.metadata["summary"] = Summary.total(summaries).to_metadata()
    out.attachments = list(dict.fromkeys(a for s in scans for a in s.attachments))
    for s in scans:
        for topic, n in s.foreign.items():
            out.foreign[topic] = out.foreign.get(topic, 0) + n
    for topic in dict.fromkeys(t for s in scans for t in s.topics):
        parts = [s.topics[topic] for s in scans if topic in s.topics]
        heads = np.concatenate([p.json_heads for p in parts])
        messages = [m for p in parts for m in p.messages]
        _, once = np.unique(heads[:, 2], return_index=True)  # an event by its publish time
        once.sort()
        out.topics[topic] = TopicArrays(
            topic,
            parts[0].cls,
            Payloads(tuple(b for p in parts for b in p.rows.blocks), AT_DATA),
            tuple(messages[i] for i in once.tolist()),
            heads[once],
        )
    return out


def _assemble(out: Scan, records: list[_Kept], blocks: list[_Block]) -> None:
    """Fill ``out`` from the kept records and the message blocks, both in file order."""
    channels: dict[int, rec.Channel] = {}
    schemas: dict[int, rec.Schema] = {}
    for opcode, at, body, chunked in records:
        try:
            item = scan.read_record(opcode, body)
        except CORRUPT as exc:
            out.problems.append(scan.corrupt(opcode, at, exc, chunked=chunked))
            continue
        if isinstance(item, rec.Channel):
            channels.setdefault(item.id, item)
        elif isinstance(item, rec.Schema):
            schemas.setdefault(item.id, item)
        elif isinstance(item, rec.Metadata):
            out.metadata[item.name] = item.metadata
        elif isinstance(item, rec.Attachment):
            out.attachments.append(item.name)
    learn(channels.values(), schemas)
    by_topic: dict[str, list[_Block]] = {}
    orphans = malformed = 0
    for b in blocks:
        if b.channel in channels:
            by_topic.setdefault(channels[b.channel].topic, []).append(b)
        else:
            orphans += len(b.bodies)
    for topic, group in by_topic.items():
        _, cls = parse_topic(topic)
        total = sum(len(b.bodies) for b in group)
        if (
            cls is None
            or channels[group[0].channel].message_encoding != msgs.schema(cls).message_encoding
        ):
            out.foreign[topic] = total
            continue
        data = _json(topic, cls, group) if cls.ENCODING == "json" else _cdr(topic, cls, group)
        malformed += total - len(data)
        out.topics[topic] = data
    if orphans:
        out.problems.append(scan.orphaned(orphans))
    if malformed:
        out.problems.append(f"skipped {malformed} malformed payloads")


def _bodies(b: _Block) -> list[bytes]:
    return [r.tobytes() for r in b.bodies] if isinstance(b.bodies, np.ndarray) else b.bodies


def _json(topic: str, cls: type[msgs.Message], group: list[_Block]) -> TopicArrays:
    decoded, heads = [], []
    for body in (x for b in group for x in _bodies(b)):
        try:
            decoded.append(msgs.decode(cls, body[AT_DATA:]))
        except msgs.MessageError:
            continue
        heads.append((*scan.MESSAGE.unpack_from(body)[1:], decoded[-1].sample))
    return TopicArrays(
        topic, cls, Payloads((), AT_DATA), tuple(decoded), np.array(heads, np.int64).reshape(-1, 4)
    )


def _cdr(topic: str, cls: type[msgs.Message], group: list[_Block]) -> TopicArrays:
    """The blocks of well-formed payloads: of the type's size, with the CDR_LE header."""
    width = AT_DATA + msgs.dtype(cls).itemsize
    blocks = []
    for b in group:
        rows = b.bodies
        if not isinstance(rows, np.ndarray):  # widths differ: keep the rows of this type's
            fit = [x for x in rows if len(x) == width]
            rows = np.frombuffer(b"".join(fit), np.uint8).reshape(len(fit), width)
        if rows.shape[1] != width:
            continue
        good = (rows[:, AT_DATA] == msgs.CDR_LE[0]) & (rows[:, AT_DATA + 1] == msgs.CDR_LE[1])
        blocks.append(rows if good.all() else rows[good])
    return TopicArrays(topic, cls, Payloads(tuple(blocks), AT_DATA), (), np.zeros((0, 4), np.int64))


# ---- a finished, indexed file: each chunk's payloads where they lie ---------------------


class _Unfit(Exception):
    """A chunk does not match its MessageIndex records, or a payload is not of its type."""


@dataclass(frozen=True, slots=True)
class Indexed:
    """A finished, indexed, intact recording taken apart: metadata, channels and chunks."""

    path: Path
    metadata: dict[str, dict[str, str]]
    channels: dict[int, str]  # channel id: topic
    segments: list[Chunk]

    def count(self, channel: int) -> int:
        """The messages on ``channel``, from the MessageIndex records."""
        return sum(seg.indexed.get(channel, 0) for seg in self.segments)

    def read(
        self,
        chosen: Mapping[int, type[msgs.Message]],
        read: Callable[[int, np.ndarray, np.ndarray, slice], None],
    ) -> bool:
        """Hand every payload of the ``chosen`` channels (of those types) to
        ``read(channel, buf, starts, rows)``, chunk by chunk in two worker threads: ``buf``
        the chunk's uncompressed records (uint8), ``starts`` the offsets of the channel's
        payloads in it, ``rows`` their place among the channel's messages in file order.

        False, the reads abandoned, if a chunk is corrupt or does not match its index, or a
        payload is not of its type's size with the CDR little-endian header.
        """
        targets, row = [], dict.fromkeys(chosen, 0)
        for seg in self.segments:
            targets.append({c: (row[c], seg.indexed.get(c, 0)) for c in chosen})
            for c in chosen:
                row[c] += seg.indexed.get(c, 0)

        def fill(seg: Chunk, where: dict[int, tuple[int, int]]) -> None:
            buf = scan.decompress(seg, crc=False)
            ok, ids, counts, starts, sizes, uniform = kernels.index(buf)
            if not ok:
                raise _Unfit
            r, found = 0, dict.fromkeys(where, 0)
            for cid, count, size, good in zip(
                ids.tolist(), counts.tolist(), sizes.tolist(), uniform.tolist()
            ):
                if cid in where:
                    r0, expected = where[cid]
                    if count != expected or not good or size != msgs.dtype(chosen[cid]).itemsize:
                        raise _Unfit
                    found[cid] = count
                    read(cid, buf, starts[r : r + count], slice(r0, r0 + count))
                r += count
            if any(found[c] != where[c][1] for c in where):
                raise _Unfit

        with workers() as pool:
            jobs = [pool.submit(fill, seg, where) for seg, where in zip(self.segments, targets)]
            try:
                for job in jobs:
                    job.result()
            except (_Unfit, *CORRUPT):
                for job in jobs:
                    job.cancel()
                return False
        return True


def open_indexed(path: str | Path) -> Indexed | None:
    """The recording at ``path`` if it is finished, indexed and intact, else None (a chunk
    without MessageIndex records is checked by :meth:`Indexed.read`). RecordingError if the
    file cannot be read or is not MCAP.
    """
    framing = Framing(path)
    if scan.is_unfinished(framing.path):
        return None
    segments, records = framing.segments()
    if framing.problems or not framing.complete or not any(seg.indexed for seg in segments):
        return None
    channels: dict[int, rec.Channel] = {}
    schemas: dict[int, rec.Schema] = {}
    metadata: dict[str, dict[str, str]] = {}
    for opcode, _, body in records:
        try:
            item = scan.read_record(opcode, body)
        except CORRUPT:
            return None
        if isinstance(item, rec.Channel):
            channels.setdefault(item.id, item)
        elif isinstance(item, rec.Schema):
            schemas.setdefault(item.id, item)
        elif isinstance(item, rec.Metadata):
            metadata[item.name] = item.metadata
    learn(channels.values(), schemas)
    topics = {i: c.topic for i, c in channels.items()}
    return Indexed(framing.path, metadata, topics, segments)
