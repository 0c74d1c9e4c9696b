"""MCAP recordings as numpy arrays: every message of each of our topics, packed by topic,
read at the field offsets of ``lab.core.messages.dtype``.

:func:`scan_file` reads any file (finished, truncated, unindexed, damaged): two worker
threads decompress the chunks and split their records by channel (numba kernels, no GIL),
and each topic's fixed-size payloads stay packed as rows of bytes (:class:`Payloads`).
:func:`open_indexed` takes a finished, indexed file apart without copying its messages:
its MessageIndex records give every topic's rows in each chunk, so :meth:`Indexed.read`
hands each chunk's payloads to the caller while the chunk is hot. :func:`read_columns`
reads payloads into float64 columns, field by field. (Pulling each column out of a
``decode_many`` view instead moves ~10x the memory: its fields are unaligned and 150
bytes apart.) Chunk CRCs are not checked, as by default in mcap's reader; record lengths are.
"""

from __future__ import annotations

import dataclasses
import io
import math
import mmap
import os
import struct
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lz4.frame
import mcap.records as rec
import numba
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode

from lab.core import messages as msgs
from lab.recording import MAGIC, RecordingError

_CODES = {"<f8": 0, "<i4": 1, "|u1": 2, "<u8": 3, "<u4": 4}  # how _columns reads a leaf
_TILE = 256  # payloads per cache block in _columns


def fresh(shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    """An array on its own anonymous mapping, zero-filled by the OS.

    numpy asks for transparent huge pages above 4 MB; where the kernel compacts memory to
    serve them (THP defrag "madvise", a common default) that makes first touch ~3x slower.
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


def leaves(cls: type[msgs.Message], field: str) -> list[tuple[int, int]]:
    """(byte offset, read code) of each scalar of ``field`` in a payload of ``cls``."""
    sub, offset = msgs.dtype(cls).fields[field][:2]
    base = sub.base
    return [(offset + k * base.itemsize, _CODES[base.str]) for k in range(math.prod(sub.shape))]


def parse_topic(topic: str) -> tuple[str | None, type[msgs.Message] | None]:
    """(rig, message class) of one of our topics, (None, None) for any other."""
    try:
        return msgs.parse_key(topic)
    except msgs.MessageError:
        return None, None


# ---- kernels ----------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")
def _u64(b: np.ndarray, p: int) -> np.uint64:
    return (
        np.uint64(b[p])
        | (np.uint64(b[p + 1]) << np.uint64(8))
        | (np.uint64(b[p + 2]) << np.uint64(16))
        | (np.uint64(b[p + 3]) << np.uint64(24))
        | (np.uint64(b[p + 4]) << np.uint64(32))
        | (np.uint64(b[p + 5]) << np.uint64(40))
        | (np.uint64(b[p + 6]) << np.uint64(48))
        | (np.uint64(b[p + 7]) << np.uint64(56))
    )


@numba.njit(cache=True, nogil=True, inline="always")
def _u32(b: np.ndarray, p: int) -> np.uint64:
    return (
        np.uint64(b[p])
        | (np.uint64(b[p + 1]) << np.uint64(8))
        | (np.uint64(b[p + 2]) << np.uint64(16))
        | (np.uint64(b[p + 3]) << np.uint64(24))
    )


@numba.njit(cache=True, nogil=True, inline="always")
def _channel(b: np.ndarray, p: int) -> np.int64:
    return np.int64(b[p + 9]) | (np.int64(b[p + 10]) << 8)


@numba.njit(cache=True, nogil=True)
def _check(buf: np.ndarray) -> tuple[bool, int, int]:
    """Walk the records of a chunk's data: (ok, highest channel id + 1, other records).

    ok is False if a record overruns ``buf`` or a message record is too short. (A pass of
    its own, so the next passes size their arrays once: arrays regrown in a loop are
    reference-counted at every step, 5x slower.)
    """
    n, p, top, nother = buf.size, 0, 0, 0
    while p < n:
        length = np.int64(_u64(buf, p + 1)) if p + 9 <= n else np.int64(-1)
        if length < 0 or length > n - p - 9 or (buf[p] == 5 and length < 22):
            return False, 0, 0
        if buf[p] == 5:
            top = max(top, _channel(buf, p) + 1)
        else:
            nother += 1
        p += 9 + length
    return True, top, nother


@numba.njit(cache=True, nogil=True)
def _split(buf: np.ndarray) -> tuple:
    """Split the records of one chunk's data; message bodies are packed by channel.

    Returns (ok, ids, counts, widths, bases, packed, lengths, others): per channel present
    (ascending id) its message count, body width (-1 if they differ) and first byte in
    ``packed``, which holds the message bodies (channel u16, sequence u32, log time u64,
    publish time u64, payload) channel after channel, each in record order; ``lengths``
    the body lengths, in that order, set for the channels of differing widths only;
    others (m, 3): opcode, body start, body length in buf of every other record.
    ok is False, arrays empty, if a record overruns ``buf``.
    """
    ok, top, nother = _check(buf)
    e = np.zeros(0, np.int64)
    if not ok:
        return False, e, e, e, e, np.zeros(0, np.uint8), e, np.zeros((0, 3), np.int64)
    n, p = buf.size, 0
    counts, widths, sums = (
        np.zeros(top, np.int64),
        np.full(top, -2, np.int64),
        np.zeros(top, np.int64),
    )
    while p < n:
        length = np.int64(_u64(buf, p + 1))
        if buf[p] == 5:
            c = _channel(buf, p)
            counts[c] += 1
            sums[c] += length
            widths[c] = length if widths[c] == -2 or widths[c] == length else -1
        p += 9 + length
    row, start = np.zeros(counts.size, np.int64), np.zeros(counts.size, np.int64)
    for c in range(1, counts.size):
        row[c], start[c] = row[c - 1] + counts[c - 1], start[c - 1] + sums[c - 1]
    bases = start.copy()
    packed, lengths = (
        np.empty(start[-1] + sums[-1], np.uint8),
        np.empty(row[-1] + counts[-1], np.int64),
    )
    others = np.empty((nother, 3), np.int64)
    p, m = 0, 0
    while p < n:
        length = np.int64(_u64(buf, p + 1))
        if buf[p] == 5:
            c = _channel(buf, p)
            k, b = row[c], start[c]
            row[c], start[c] = k + 1, b + length
            if widths[c] < 0:
                lengths[k] = length
            dst, src = packed[b : b + length], buf[p + 9 : p + 9 + length]
            for q in range(length):  # (an element loop over views: numba vectorises it)
                dst[q] = src[q]
        else:
            others[m, 0], others[m, 1], others[m, 2] = buf[p], p + 9, length
            m += 1
        p += 9 + length
    ids = np.flatnonzero(counts)
    return True, ids, counts[ids], widths[ids], bases[ids], packed, lengths, others


@numba.njit(cache=True, nogil=True)
def _index(buf: np.ndarray) -> tuple:
    """The messages of one chunk's data by channel, without copying them.

    Returns (ok, ids, counts, starts, sizes, uniform): per channel present (ascending id)
    its message count; the payload starts (offsets in buf), channel after channel, each in
    record order; per channel its first payload's size, and whether every payload has that
    size and opens with the CDR little-endian header. ok False if a record overruns buf.
    """
    ok, top, _ = _check(buf)
    if not ok:
        e = np.zeros(0, np.int64)
        return False, e, e, e, e, np.zeros(0, np.bool_)
    n, p = buf.size, 0
    counts, first, bad = (
        np.zeros(top, np.int64),
        np.full(top, -1, np.int64),
        np.zeros(top, np.int64),
    )
    while p < n:
        length = np.int64(_u64(buf, p + 1))
        if buf[p] == 5:
            c = _channel(buf, p)
            counts[c] += 1
            if first[c] < 0:
                first[c] = length
            if length != first[c] or length < 24 or buf[p + 31] != 0 or buf[p + 32] != 1:
                bad[c] += 1
        p += 9 + length
    row = np.zeros(counts.size, np.int64)
    for c in range(1, counts.size):
        row[c] = row[c - 1] + counts[c - 1]
    starts = np.empty(row[-1] + counts[-1], np.int64)
    p = 0
    while p < n:
        length = np.int64(_u64(buf, p + 1))
        if buf[p] == 5:
            c = _channel(buf, p)
            starts[row[c]] = p + 31
            row[c] += 1
        p += 9 + length
    ids = np.flatnonzero(counts)
    return True, ids, counts[ids], starts, first[ids] - 22, bad[ids] == 0


@numba.njit(cache=True, nogil=True)
def _columns(
    buf: np.ndarray,
    starts: np.ndarray,
    offsets: np.ndarray,
    codes: np.ndarray,
    dest: np.ndarray,
    sample_offset: int,
    out: np.ndarray,
    bits: np.ndarray,
    samples: np.ndarray,
) -> None:
    """``out[dest[f], i]`` = leaf f of the payload at ``buf[starts[i]:]``, and ``samples[i]``
    its uint64 sample index at payload byte ``sample_offset``.

    Leaf f is read little-endian at payload byte ``offsets[f]`` as ``codes[f]``: 0 float64
    (copied as its bits into ``bits``, a uint64 view of ``out``), 1 int32, 2 uint8,
    3 uint64, 4 uint32. Payloads go in blocks of _TILE, field by field.
    """
    for t0 in range(0, starts.size, _TILE):
        t1 = min(starts.size, t0 + _TILE)
        for i in range(t0, t1):
            samples[i] = _u64(buf, starts[i] + sample_offset)
        for f in range(offsets.size):
            o, code, d = offsets[f], codes[f], dest[f]
            if code == 0:
                for i in range(t0, t1):
                    bits[d, i] = _u64(buf, starts[i] + o)
                continue
            for i in range(t0, t1):
                p = starts[i] + o
                if code == 1:
                    out[d, i] = float(np.int32(np.uint32(_u32(buf, p))))
                elif code == 2:
                    out[d, i] = float(buf[p])
                elif code == 3:
                    out[d, i] = float(_u64(buf, p))
                else:
                    out[d, i] = float(_u32(buf, p))


def read_columns(
    buf: np.ndarray,
    starts: np.ndarray,
    offsets: np.ndarray,
    codes: np.ndarray,
    dest: np.ndarray,
    sample_offset: int,
    out: np.ndarray,
    samples: np.ndarray,
) -> None:
    """``out[dest[f], i]`` = leaf f (at ``offsets[f]``, read as ``codes[f]``: see :func:`leaves`)
    of the payload at ``buf[starts[i]:]``, and ``samples[i]`` its sample index, the uint64 at
    payload byte ``sample_offset``. ``out``: float64 rows; ``buf``: uint8.
    """
    _columns(buf, starts, offsets, codes, dest, sample_offset, out, out.view(np.uint64), samples)


@numba.njit(cache=True, nogil=True)
def _heads(rows: np.ndarray, sample_at: int) -> np.ndarray:
    """(n, 4) int64 sequence, log time, publish time, sample of packed message bodies."""
    out = np.empty((rows.shape[0], 4), np.int64)
    for i in range(rows.shape[0]):
        r = rows[i]
        out[i, 0], out[i, 1], out[i, 2] = _u32(r, 2), _u64(r, 6), _u64(r, 14)
        out[i, 3] = _u64(r, sample_at)
    return out


# ---- scanning a file: every intact message, packed by topic ------------------------------

_RECORDS = {
    Opcode.CHANNEL: rec.Channel,
    Opcode.METADATA: rec.Metadata,
    Opcode.ATTACHMENT: rec.Attachment,
}
_RECORD = struct.Struct("<BQ")  # opcode, length
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, CRC, compression name length
_BODY = 22  # message record body before the payload: channel, sequence, log and publish time
_MAX_CHUNK = 1 << 30  # an uncompressed size above this marks a corrupt chunk header
_CORRUPT = (McapError, struct.error, ValueError, RuntimeError, zstandard.ZstdError)
_SCRATCH = threading.local()  # per worker thread: the buffer chunks decompress into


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


@dataclass(frozen=True, slots=True)
class _Segment:
    """One piece of the data section: a chunk, or a run of top-level message records."""

    at: int  # file offset of its first record
    size: int  # uncompressed size
    compression: str  # "zstd", "lz4", "" (also for top-level records)
    data: memoryview
    indexed: dict[int, int] = dataclasses.field(default_factory=dict)  # channel: messages,
    # from the MessageIndex records after a chunk (empty: none)


def _data(seg: _Segment) -> np.ndarray:
    """The uncompressed records of a segment (zstd: in this thread's reused buffer)."""
    if seg.compression == "zstd":
        scratch = getattr(_SCRATCH, "buf", None)
        if scratch is None or scratch.size < seg.size:
            scratch = _SCRATCH.buf = np.empty(max(seg.size, 1 << 20), np.uint8)
        buf = scratch[: seg.size]
        reader, view, got = zstandard.ZstdDecompressor().stream_reader(seg.data), memoryview(buf), 0
        while got < seg.size and (step := reader.readinto(view[got:])):
            got += step
        if got != seg.size or reader.read(1):
            raise ValueError(f"zstd data is not {seg.size} bytes")
    elif seg.compression == "lz4":
        buf = np.frombuffer(lz4.frame.decompress(seg.data), np.uint8)
        if buf.size != seg.size:
            raise ValueError(f"lz4 data is {buf.size} bytes, not {seg.size}")
    else:
        buf = np.frombuffer(seg.data, np.uint8)
    return buf


def _unpack(seg: _Segment) -> tuple[list[_Block], list[tuple[int, bytes]]]:
    """Decompress one segment and split it by channel (runs in a worker thread)."""
    buf = _data(seg)
    ok, ids, counts, widths, bases, packed, lengths, others = _split(buf)
    if not ok:
        raise ValueError("a record overruns its chunk")
    records = [(int(o), buf[a : a + n].tobytes()) for o, a, n in others if o in _RECORDS]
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
    rows: Payloads  # CDR types: record bodies, payload at column 22 (JSON: no blocks)
    messages: tuple[msgs.Message, ...]  # JSON types: the decoded messages
    json_heads: np.ndarray  # JSON types: (n, 4) int64 as heads()

    def __len__(self) -> int:
        return len(self.messages) or len(self.rows)

    def heads(self) -> np.ndarray:
        """(n, 4) int64: MCAP sequence, log time and publish time (ns), sample index."""
        if self.cls.ENCODING == "json":
            return self.json_heads
        at = _BODY + leaves(self.cls, "sample")[0][0]
        return np.concatenate(
            [_heads(b, at) for b in self.rows.blocks] or [np.zeros((0, 4), np.int64)]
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

    @property
    def message_count(self) -> int:
        return sum(map(len, self.topics.values())) + sum(self.foreign.values())


def scan_file(path: str | Path) -> Scan:
    """Every intact message of an MCAP file, finished or truncated, grouped by topic.

    Chunks are decompressed and split in two worker threads (zstd and the numba kernels
    release the GIL). Damage is listed in ``problems``, never raised; RecordingError if the
    file cannot be read or is not MCAP.
    """
    out, view = _open(path)
    if out.size < len(MAGIC):
        out.problems.append(f"ends at byte {out.size}, inside the leading magic")
        return out
    segments, records = _walk(view, out)
    blocks: list[_Block] = []
    with workers() as pool:
        for seg, job in [(s, pool.submit(_unpack, s)) for s in segments]:
            try:
                got, inner = job.result()
            except _CORRUPT as exc:
                out.problems.append(f"skipped a corrupt chunk at byte {seg.at}: {exc}")
                continue
            blocks += got
            records += inner
    _assemble(out, records, blocks)
    return out


def _open(path: str | Path) -> tuple[Scan, memoryview]:
    """An empty Scan of the file and the file mapped; RecordingError unless it may be MCAP."""
    out = Scan(Path(path))
    try:
        with open(out.path, "rb") as f:
            out.size = os.fstat(f.fileno()).st_size
            view = memoryview(
                mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if out.size else b""
            )
    except OSError as exc:
        raise RecordingError(f"cannot read {out.path}: {exc.strerror}") from None
    if not MAGIC.startswith(view[: len(MAGIC)].tobytes()):
        raise RecordingError(f"{out.path} is not an MCAP file")
    return out, view


def _walk(view: memoryview, out: Scan) -> tuple[list[_Segment], list[tuple[int, bytes]]]:
    """The data section's chunks (and runs of top-level messages) and its kept records;
    then the Channel records of the summary section, if the file has one."""
    segments: list[_Segment] = []
    records: list[tuple[int, bytes]] = []
    pos, loose, ended = len(MAGIC), -1, False  # loose: start of a run of top-level messages
    while True:
        if pos + _RECORD.size > out.size:
            if not ended:
                out.problems.append(f"ends at byte {pos} without a data-end record")
            break
        opcode, length = _RECORD.unpack_from(view, pos)
        body, end = pos + _RECORD.size, pos + _RECORD.size + length
        if end > out.size:
            if not ended:
                out.problems.append(f"truncated at byte {pos}, in a {_name(opcode)} record")
            break
        if opcode == Opcode.FOOTER:
            out.complete = True
            break
        if ended:  # the summary section
            if opcode == Opcode.CHANNEL:
                records.append((opcode, view[body:end].tobytes()))
        elif opcode == Opcode.MESSAGE:
            loose = pos if loose < 0 else loose
        else:
            if loose >= 0:
                segments.append(_Segment(loose, pos - loose, "", view[loose:pos]))
                loose = -1
            if opcode == Opcode.DATA_END:
                out.complete = ended = True
            elif opcode == Opcode.CHUNK:
                try:
                    segments.append(_chunk_segment(pos, view[body:end]))
                except _CORRUPT as exc:
                    out.problems.append(f"skipped a corrupt chunk at byte {pos}: {exc}")
            elif opcode == Opcode.MESSAGE_INDEX and segments and length >= 6:
                channel, size = struct.unpack_from("<HI", view, body)
                segments[-1].indexed[channel] = size // 16
            elif opcode in _RECORDS:
                records.append((opcode, view[body:end].tobytes()))
        pos = end
    if loose >= 0:
        segments.append(_Segment(loose, pos - loose, "", view[loose:pos]))
    return segments, records


def _chunk_segment(at: int, body: memoryview) -> _Segment:
    _, _, size, _, name_len = _CHUNK.unpack_from(body)
    compression = body[_CHUNK.size : _CHUNK.size + name_len].tobytes().decode()
    (data_len,) = struct.unpack_from("<Q", body, _CHUNK.size + name_len)
    data = body[_CHUNK.size + name_len + 8 :]
    if data_len > len(data) or size > _MAX_CHUNK or (compression == "" and size != data_len):
        raise ValueError(f"bad chunk header (size {size}, data {data_len} bytes)")
    if compression not in ("zstd", "lz4", ""):
        raise ValueError(f"unsupported compression {compression!r}")
    return _Segment(at, size, compression, data[:data_len])


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode {opcode}"


def _assemble(out: Scan, records: list[tuple[int, bytes]], blocks: list[_Block]) -> None:
    """Fill ``out`` from the kept records and the message blocks, both in file order."""
    channels: dict[int, rec.Channel] = {}
    for opcode, body in records:
        try:
            item = _RECORDS[opcode].read(ReadDataStream(io.BytesIO(body)))
        except _CORRUPT as exc:
            out.problems.append(f"skipped a corrupt {_name(opcode)} record: {exc}")
            continue
        if isinstance(item, rec.Channel):
            channels.setdefault(item.id, item)
        elif isinstance(item, rec.Metadata):
            out.metadata[item.name] = item.metadata
        else:
            out.attachments.append(item.name)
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
        out.problems.append(f"{orphans} messages on unknown channels")
    if malformed:
        out.problems.append(f"skipped {malformed} malformed payloads")


def _bodies(b: _Block) -> list[bytes]:
    return [r.tobytes() for r in b.bodies] if isinstance(b.bodies, np.ndarray) else b.bodies


def _json(topic: str, cls: type[msgs.Message], group: list[_Block]) -> TopicArrays:
    decoded, heads = [], []
    for body in (x for b in group for x in _bodies(b)):
        try:
            decoded.append(msgs.decode(cls, body[_BODY:]))
        except msgs.MessageError:
            continue
        heads.append((*struct.unpack_from("<HIQQ", body)[1:], decoded[-1].sample))
    return TopicArrays(
        topic, cls, Payloads((), _BODY), tuple(decoded), np.array(heads, np.int64).reshape(-1, 4)
    )


def _cdr(topic: str, cls: type[msgs.Message], group: list[_Block]) -> TopicArrays:
    """The blocks of well-formed payloads: of the type's size, with the CDR_LE header."""
    width = _BODY + msgs.dtype(cls).itemsize
    blocks = []
    for b in group:
        rows = b.bodies
        if not isinstance(rows, np.ndarray):  # widths differ: keep the rows of this type's
            fit = [x for x in rows if len(x) == width]
            rows = np.frombuffer(b"".join(fit), np.uint8).reshape(len(fit), width)
        if rows.shape[1] != width:
            continue
        good = (rows[:, _BODY] == msgs.CDR_LE[0]) & (rows[:, _BODY + 1] == msgs.CDR_LE[1])
        blocks.append(rows if good.all() else rows[good])
    return TopicArrays(topic, cls, Payloads(tuple(blocks), _BODY), (), np.zeros((0, 4), np.int64))


# ---- a finished, indexed file: each chunk's payloads where they lie ---------------------


class _Unfit(Exception):
    """A chunk does not match its MessageIndex records, or a payload is not of its type."""


@dataclass(frozen=True, slots=True)
class Indexed:
    """A finished, indexed, intact recording taken apart: metadata, channels and chunks."""

    path: Path
    metadata: dict[str, dict[str, str]]
    channels: dict[int, str]  # channel id: topic
    segments: list[_Segment]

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

        def fill(seg: _Segment, where: dict[int, tuple[int, int]]) -> None:
            buf = _data(seg)
            ok, ids, counts, starts, sizes, uniform = _index(buf)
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
            except (_Unfit, *_CORRUPT):
                for job in jobs:
                    job.cancel()
                return False
        return True


def open_indexed(path: str | Path) -> Indexed | None:
    """The recording at ``path`` if it is finished, indexed and intact, else None (a chunk
    without MessageIndex records is checked by :meth:`Indexed.read`). RecordingError if the
    file cannot be read or is not MCAP.
    """
    out, view = _open(path)
    if out.size < 2 * len(MAGIC) or view[-len(MAGIC) :].tobytes() != MAGIC:
        return None
    segments, records = _walk(view, out)
    if out.problems or not out.complete or not any(seg.indexed for seg in segments):
        return None
    channels: dict[int, str] = {}
    for opcode, body in records:
        try:
            item = _RECORDS[opcode].read(ReadDataStream(io.BytesIO(body)))
        except _CORRUPT:
            return None
        if isinstance(item, rec.Channel):
            channels.setdefault(item.id, item.topic)
        elif isinstance(item, rec.Metadata):
            out.metadata[item.name] = item.metadata
    return Indexed(out.path, out.metadata, channels, segments)
