"""Recordings and in-process runs as pandas DataFrames, and the metrics of a run.

``load(path)`` gives one row per sample index k, indexed by sim time t = k T in s (``t_s``),
one column per signal with its unit in the name, degrees where the paper uses degrees:

- ``sample``; rig/state: ``{j}_deg`` (encoder angle), ``{j}_counts``
- trajectory/reference: ``{j}_ref_deg``, ``{j}_ref_rate_deg_s``, ``ref_x_m``, ``ref_y_m``;
  with the state also ``{j}_err_deg`` = ref - encoder, and ``x_m``, ``y_m``: FK of the encoder
- rig/truth: ``{j}_true_deg``, ``{j}_rate_deg_s``, ``{j}_stroke_mm``, ``{j}_pressure_a_mpa``,
  ``{j}_pressure_b_mpa``, ``{j}_motor_rpm``, ``{j}_current_a``, ``{j}_voltage_v``
- controller/command: ``{j}_duty``; controller/telemetry: ``{j}_p_v``, ``{j}_i_v``,
  ``{j}_d_v``, ``{j}_fuzzy``, ``{j}_w1`` .. ``{j}_w3``, ``{j}_u_v``; ``controller``
  (categorical pid/fpid/fn, from the command, else telemetry)

with j in (boom, arm). A sample a topic lacks is NaN in its columns. ``df.attrs`` holds
``sample_time_s``. :func:`frame_from_sim` builds the same frame from a SimResult through the
same code (:func:`frame`), so reports and comparisons have one path.

Speed (bench/load_speed.py): a finished, indexed recording goes straight from its chunks
into the frame. Its MessageIndex records give every topic's rows in each chunk, so two
worker threads decompress the chunks and read each payload, at the field offsets of
``messages.dtype``, into the frame's one float64 block while the chunk is hot (numba
kernels, no GIL). Any other file (truncated, unindexed, damaged) takes :func:`scan_file`,
which packs each topic's messages first, then the same kernel. (Pulling each column out of
a ``decode_many`` view instead moves ~10x the memory: its fields are unaligned and 150
bytes apart.) Chunk CRCs are not checked, as by default in mcap's reader; record lengths are.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import mmap
import os
import struct
import threading
import tomllib
import warnings
from collections.abc import Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lz4.frame
import mcap.records as rec
import numba
import numpy as np
import pandas as pd
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode

from lab.core import JOINTS, rig
from lab.core import controllers as ctl
from lab.core import messages as msgs
from lab.core.kinematics import L1_M, L2_M, fk
from lab.core.loop import SimResult
from lab.core.metrics import tracking
from lab.errors import LabError
from lab.recording import MAGIC, RecordingError, Summary, TruncatedRecordingWarning

DEG = 180.0 / math.pi
RPM = 60.0 / (2.0 * math.pi)
CONTROLLERS = tuple(k.name.lower() for k in ctl.Kind)  # category i is Kind(i)
DEFAULT_SAMPLE_TIME_S = 1e-3  # the paper's T, for a recording that does not say
SETTLING_BAND = (0.02, 0.2)  # settled: within max(2 % of the step, 0.2 deg) of the target

_STATE, _TRUTH, _REF = msgs.RigState.SUFFIX, msgs.RigTruth.SUFFIX, msgs.Reference.SUFFIX
_CMD, _TEL = msgs.Command.SUFFIX, msgs.Telemetry.SUFFIX
FRAME_TOPICS = (_STATE, _REF, _TRUTH, _CMD, _TEL)
"""Topic suffixes :func:`load` joins (events stay in :func:`load_topics` and :func:`info`)."""

# (topic suffix, field, column ({j} joint, {i} 1-based index), scale, values per joint)
_COLUMNS: tuple[tuple[str, str, str, float, int], ...] = (
    (_STATE, "angle", "{j}_deg", DEG, 1),
    (_STATE, "counts", "{j}_counts", 1.0, 1),
    (_REF, "angle", "{j}_ref_deg", DEG, 1),
    (_REF, "rate", "{j}_ref_rate_deg_s", DEG, 1),
    (_REF, "x", "ref_x_m", 1.0, 0),
    (_REF, "y", "ref_y_m", 1.0, 0),
    (_TRUTH, "angle", "{j}_true_deg", DEG, 1),
    (_TRUTH, "rate", "{j}_rate_deg_s", DEG, 1),
    (_TRUTH, "stroke", "{j}_stroke_mm", 1e3, 1),
    (_TRUTH, "pressure_a", "{j}_pressure_a_mpa", 1e-6, 1),
    (_TRUTH, "pressure_b", "{j}_pressure_b_mpa", 1e-6, 1),
    (_TRUTH, "motor_speed", "{j}_motor_rpm", RPM, 1),
    (_TRUTH, "current", "{j}_current_a", 1.0, 1),
    (_TRUTH, "voltage", "{j}_voltage_v", 1.0, 1),
    (_CMD, "duty", "{j}_duty", 1.0, 1),
    (_TEL, "p", "{j}_p_v", 1.0, 1),
    (_TEL, "i", "{j}_i_v", 1.0, 1),
    (_TEL, "d", "{j}_d_v", 1.0, 1),
    (_TEL, "fuzzy", "{j}_fuzzy", 1.0, 1),
    (_TEL, "weights", "{j}_w{i}", 1.0, 3),
    (_TEL, "voltage", "{j}_u_v", 1.0, 1),
)
_DERIVED = ("boom_err_deg", "arm_err_deg", "x_m", "y_m")
_CODES = {"<f8": 0, "<i4": 1, "|u1": 2, "<u8": 3, "<u4": 4}  # how _columns reads a leaf
_TILE = 256  # payloads per cache block in _columns


class AnalysisError(LabError, ValueError):
    """A frame lacks what an analysis needs (columns, samples)."""


def _fresh(shape: tuple[int, ...], dtype: Any) -> np.ndarray:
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


# ---- kernels ----------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")
def _u64(b: np.ndarray, p: int) -> np.uint64:
    return (
        np.uint64(b[p]) | (np.uint64(b[p + 1]) << np.uint64(8))
        | (np.uint64(b[p + 2]) << np.uint64(16)) | (np.uint64(b[p + 3]) << np.uint64(24))
        | (np.uint64(b[p + 4]) << np.uint64(32)) | (np.uint64(b[p + 5]) << np.uint64(40))
        | (np.uint64(b[p + 6]) << np.uint64(48)) | (np.uint64(b[p + 7]) << np.uint64(56))
    )  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always")
def _u32(b: np.ndarray, p: int) -> np.uint64:
    return (
        np.uint64(b[p]) | (np.uint64(b[p + 1]) << np.uint64(8))
        | (np.uint64(b[p + 2]) << np.uint64(16)) | (np.uint64(b[p + 3]) << np.uint64(24))
    )  # fmt: skip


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
    counts, widths, sums = np.zeros(top, np.int64), np.full(top, -2, np.int64), np.zeros(top, np.int64)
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
    packed, lengths = np.empty(start[-1] + sums[-1], np.uint8), np.empty(row[-1] + counts[-1], np.int64)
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
    counts, first, bad = np.zeros(top, np.int64), np.full(top, -1, np.int64), np.zeros(top, np.int64)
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
# (a reader more than analysis; its home could be lab/recording.py, beside Recording)

_RECORDS = {Opcode.CHANNEL: rec.Channel, Opcode.METADATA: rec.Metadata, Opcode.ATTACHMENT: rec.Attachment}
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
    for cid, count, width, base in zip(ids.tolist(), counts.tolist(), widths.tolist(), bases.tolist()):
        bodies: np.ndarray | list[bytes]
        if width >= 0:
            bodies = packed[base : base + count * width].reshape(count, width)
        else:
            ends = base + np.cumsum(lengths[r : r + count])
            bodies = [packed[e - n : e].tobytes() for e, n in zip(ends.tolist(), lengths[r : r + count].tolist())]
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
        at = _BODY + _leaves(self.cls, "sample")[0][0]
        return np.concatenate([_heads(b, at) for b in self.rows.blocks] or [np.zeros((0, 4), np.int64)])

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
    with _pool() as pool:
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
            view = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if out.size else b"")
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
        _, cls = _parse(topic)
        total = sum(len(b.bodies) for b in group)
        if cls is None or channels[group[0].channel].message_encoding != msgs.schema(cls).message_encoding:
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
    return TopicArrays(topic, cls, Payloads((), _BODY), tuple(decoded), np.array(heads, np.int64).reshape(-1, 4))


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


# ---- the fast path of load(): straight from the chunks into the frame --------------------


class _Unfit(Exception):
    """The file does not fit the fast path (not indexed, damaged, odd): take the scan."""


def _load_indexed(path: str | Path, topics: Iterable[str] | None, rig_name: str | None) -> pd.DataFrame | None:
    """load() of a finished, indexed, intact recording, or None for any other.

    The MessageIndex records after each chunk give every topic's message count per chunk,
    so each chunk's payloads are read into their final rows of the frame while the chunk
    is hot, in two worker threads, with no copy of the messages in between.
    """
    out, view = _open(path)
    if out.size < 2 * len(MAGIC) or view[-len(MAGIC) :].tobytes() != MAGIC:
        return None
    segments, records = _walk(view, out)
    if out.problems or not out.complete or not any(seg.indexed for seg in segments):
        return None  # (a chunk without MessageIndex records is checked by its worker)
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
    run = _run(out)
    rig_name = _pick_rig(out.path, channels.values(), run, rig_name)
    try:
        dt = float(run["sample_time_s"])
    except (KeyError, ValueError):
        return None  # the scan infers T from the rig state
    if rig_name is None or not (dt > 0 and math.isfinite(dt)):
        return None
    suffixes = _chosen(set(channels.values()), rig_name, topics)
    chosen = {c: suffixes[t] for c, t in channels.items() if t in suffixes}  # channel: suffix
    if len(set(chosen.values())) < len(chosen):
        return None  # a topic on several channels
    totals = {s: sum(seg.indexed.get(c, 0) for seg in segments) for c, s in chosen.items()}
    plan = _plan(totals)
    block = _fresh((plan.rows, max(totals.values(), default=0)), np.float64)
    samples = {s: np.empty(n, np.int64) for s, n in totals.items()}
    targets, row = [], dict.fromkeys(totals, 0)
    for seg in segments:
        targets.append({c: (s, row[s], seg.indexed.get(c, 0)) for c, s in chosen.items()})
        for c, s in chosen.items():
            row[s] += seg.indexed.get(c, 0)

    def fill(seg: _Segment, where: dict[int, tuple[str, int, int]]) -> None:
        buf = _data(seg)
        ok, ids, counts, starts, sizes, uniform = _index(buf)
        if not ok:
            raise _Unfit
        r, found = 0, dict.fromkeys(where, 0)
        for cid, count, size, good in zip(ids.tolist(), counts.tolist(), sizes.tolist(), uniform.tolist()):
            if cid in where:
                suffix, r0, expected = where[cid]
                if count != expected or not good or size != msgs.dtype(msgs.REGISTRY[suffix]).itemsize:
                    raise _Unfit
                found[cid] = count
                rows = slice(r0, r0 + count)
                _read_into(plan, suffix, buf, starts[r : r + count], block[:, rows], samples[suffix][rows])
            r += count
        if any(found[c] != where[c][2] for c in where):
            raise _Unfit

    with _pool() as pool:
        jobs = [pool.submit(fill, seg, where) for seg, where in zip(segments, targets)]
        try:
            for job in jobs:
                job.result()
        except (_Unfit, *_CORRUPT):
            for job in jobs:
                job.cancel()
            return None
    return _finish(plan, block, samples, dt, _links(run))


# ---- reading ----------------------------------------------------------------------------


def _parse(topic: str) -> tuple[str | None, type[msgs.Message] | None]:
    try:
        return msgs.parse_key(topic)
    except msgs.MessageError:
        return None, None


def _read(path: str | Path, rig_name: str | None = None) -> tuple[Scan, str | None]:
    """Scan a recording, warning once about damage; and the rig whose topics to join."""
    scan = scan_file(path)
    if scan.problems:
        warnings.warn(
            f"{scan.path}: {'; '.join(scan.problems)}; read {scan.message_count} intact "
            "messages (`lab recover` rebuilds an indexed file)",
            TruncatedRecordingWarning,
            stacklevel=3,
        )
    return scan, _pick_rig(scan.path, scan.topics, _run(scan), rig_name)


def _pick_rig(path: Path, topics: Iterable[str], run: Mapping[str, str], rig_name: str | None) -> str | None:
    """The rig asked for, else the run metadata's, else the only one (None: no topic of ours)."""
    rigs = sorted({r for r, _ in map(_parse, topics) if r is not None})
    rig_name = rig_name or run.get("rig") or (rigs[0] if len(rigs) == 1 else None)
    if rig_name is None and rigs:
        raise RecordingError(f"{path} holds several rigs {rigs}: choose one with rig=")
    return rig_name


def _chosen(topics: Iterable[str], rig_name: str | None, wanted: Iterable[str] | None) -> dict[str, str]:
    """The topics of the frame, ``{topic: suffix}``: the rig's, narrowed to ``wanted``
    (suffixes or full keys)."""
    keep = None if wanted is None else set(wanted)
    out = {}
    for topic in topics:
        r, cls = _parse(topic)
        if r == rig_name and cls is not None and cls.SUFFIX in FRAME_TOPICS:
            if keep is None or topic in keep or cls.SUFFIX in keep:
                out[topic] = cls.SUFFIX
    return out


def _run(scan: Scan) -> dict[str, str]:
    return dict(scan.metadata.get("run", {}))


def _config(run: Mapping[str, str]) -> dict[str, Any] | None:
    """The run's resolved configuration: its ``config_json`` (or ``config_toml``) record."""
    try:
        if "config_json" in run:
            config = json.loads(run["config_json"])
        else:
            config = tomllib.loads(run["config_toml"])
    except (KeyError, ValueError):
        return None
    return config if isinstance(config, dict) else None


def _links(run: Mapping[str, str]) -> tuple[float, float]:
    """Link lengths l1, l2 (m) from the run's configuration, else the paper's."""
    try:
        links = (_config(run) or {})["rig"]["links"]
        return float(links["boom_length_m"]), float(links["arm_length_m"])
    except (KeyError, TypeError, ValueError):
        return L1_M, L2_M


def _sample_time(run: Mapping[str, str], state: TopicArrays | None) -> float:
    """T in s: the run metadata's, else from the rig state's sim time, else the paper's 1 ms."""
    try:
        dt = float(run["sample_time_s"])
        if dt > 0 and math.isfinite(dt):
            return dt
    except (KeyError, ValueError):
        pass
    if state is not None and len(state) > 1:
        ends = msgs.decode_many(msgs.RigState, np.concatenate(
            [state.rows.blocks[0][:1, _BODY:], state.rows.blocks[-1][-1:, _BODY:]]))
        span = float(ends["sample"][1]) - float(ends["sample"][0])
        if span > 0:
            return float(ends["sim_time"][1] - ends["sim_time"][0]) / span
    return DEFAULT_SAMPLE_TIME_S


def _frame_of(scan: Scan, rig_name: str | None, topics: Iterable[str] | None = None) -> pd.DataFrame:
    chosen = {s: scan.topics[t] for t, s in _chosen(scan.topics, rig_name, topics).items()}
    run = _run(scan)
    tables = {s: d.rows for s, d in chosen.items()}
    return frame(tables, _sample_time(run, chosen.get(_STATE)), _links(run))


def load(path: str | Path, topics: Iterable[str] | None = None, rig: str | None = None) -> pd.DataFrame:
    """The recording at ``path`` as one frame: a row per sample index, index ``t_s`` (s).

    ``topics`` limits the joined topics (suffixes such as ``"rig/state"``, or full keys);
    ``rig`` picks the rig of a multi-rig file (default: the run metadata's, or the only one).
    A truncated or damaged file gives every intact message and a TruncatedRecordingWarning.
    """
    fast = _load_indexed(path, topics, rig)
    if fast is not None:
        return fast
    scan, rig_name = _read(path, rig)
    return _frame_of(scan, rig_name, topics)


_UNITS = {"rad": "rad", "rad/s": "rad_s", "m": "m", "s": "s", "Pa": "pa", "A": "a", "V": "v"}


def load_topics(path: str | Path) -> dict[str, pd.DataFrame]:
    """Every topic apart, by channel topic (the full key): ``log_time``, ``publish_time``
    (int64 ns, receive time and message stamp), ``sequence``, ``stamp_ns``, then the message
    fields with SI units in the names: ``angle_boom_rad``, ``weights_arm_2``, ``kind``...
    """
    scan, _ = _read(path)
    frames = {}
    for topic, data in scan.topics.items():
        heads = data.heads()
        cols: dict[str, Any] = {"log_time": heads[:, 1], "publish_time": heads[:, 2], "sequence": heads[:, 0]}
        if data.messages:
            cols["stamp_ns"] = [msgs.stamp_to_ns(m.stamp) for m in data.messages]
            for f in dataclasses.fields(data.cls)[1:]:
                cols[f.name] = [getattr(m, f.name) for m in data.messages]
        elif len(data):
            cols |= _flatten(data.cls, data.values())
        frames[topic] = pd.DataFrame(cols)
    return frames


def _flatten(cls: type[msgs.Message], values: np.ndarray) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(cls):
        unit = _UNITS.get(f.metadata["unit"].split(",")[0].strip())
        tail = f"_{unit}" if unit else ""
        col = values[f.name]
        if f.name == "stamp":
            out["stamp_ns"] = col["sec"].astype(np.int64) * msgs.NS_PER_S + col["nanosec"]
        elif col.ndim == 1:
            out[f.name + tail] = col.astype(np.int64 if col.dtype.kind in "iu" else np.float64)
        else:
            per = col.shape[1] // len(JOINTS)
            for k in range(col.shape[1]):
                tag = JOINTS[k // per] + (f"_{k % per + 1}" if per > 1 else "")
                out[f"{f.name}_{tag}{tail}"] = np.ascontiguousarray(col[:, k])
    return out


# ---- the frame --------------------------------------------------------------------------

def _leaves(cls: type[msgs.Message], field: str) -> list[tuple[int, int]]:
    """(byte offset, read code) of each scalar of ``field`` in a payload of ``cls``."""
    sub, offset = msgs.dtype(cls).fields[field][:2]
    base = sub.base
    return [(offset + k * base.itemsize, _CODES[base.str]) for k in range(math.prod(sub.shape))]


def _join(samples: Mapping[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """The sorted union of the topics' sample indices, and each topic's rows in it (None
    where every topic has the same increasing samples: row i is message i).
    """
    first = next(iter(samples.values()), np.zeros(0, np.int64))
    if all(np.array_equal(first, s) for s in samples.values()) and bool(np.all(first[1:] > first[:-1])):
        return first, None
    union = np.unique(np.concatenate(list(samples.values())))
    return union, {s: np.searchsorted(union, v) for s, v in samples.items()}


@dataclass(frozen=True, slots=True)
class _Plan:
    """How the frame's float64 block is filled: its columns, and per topic the leaves read
    into which rows (a last row, out of the frame, holds the controller code)."""

    names: tuple[str, ...]
    leaves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # suffix: offsets, codes, rows
    scales: dict[str, tuple[np.ndarray, np.ndarray]]  # suffix: rows, their unit factor (not 1)
    source: str | None  # the topic the controller code comes from

    @property
    def rows(self) -> int:
        return len(self.names) + (self.source is not None)


def _plan(suffixes: Iterable[str]) -> _Plan:
    present = [s for s in FRAME_TOPICS if s in set(suffixes)]
    names: list[str] = []
    leaves: dict[str, list[tuple[int, int, float, int]]] = {s: [] for s in present}
    for suffix, field, name, scale, per in _COLUMNS:
        if suffix in leaves:
            for k, (offset, code) in enumerate(_leaves(msgs.REGISTRY[suffix], field)):
                j, i = divmod(k, per) if per else (0, 0)
                leaves[suffix].append((offset, code, scale, len(names)))
                names.append(name.format(j=JOINTS[j], i=i + 1))
    names += [c for c in _DERIVED if _STATE in leaves and (_REF in leaves or c[0] in "xy")]
    source = next((s for s in (_CMD, _TEL) if s in leaves), None)
    if source is not None:
        leaves[source].append((_leaves(msgs.REGISTRY[source], "controller")[0][0], _CODES["|u1"], 1.0, len(names)))
    arrays = {s: [np.array(v) for v in zip(*rows)] for s, rows in leaves.items()}
    return _Plan(
        tuple(names),
        {s: (o, c, d) for s, (o, c, _, d) in arrays.items()},
        {s: (d[k != 1.0], k[k != 1.0]) for s, (_, _, k, d) in arrays.items()},
        source,
    )


def _read_into(plan: _Plan, suffix: str, buf: np.ndarray, starts: np.ndarray, block: np.ndarray,
          samples: np.ndarray) -> None:  # fmt: skip
    """Read the payloads of ``suffix`` at ``starts`` into the columns of ``block``."""
    _columns(buf, starts, *plan.leaves[suffix], _sample_at(suffix), block, block.view(np.uint64), samples)


def _sample_at(suffix: str) -> int:
    return _leaves(msgs.REGISTRY[suffix], "sample")[0][0]


def _finish(plan: _Plan, block: np.ndarray, samples: Mapping[str, np.ndarray], dt: float,
            links: tuple[float, float]) -> pd.DataFrame:  # fmt: skip
    """The frame from the filled block: units scaled, topics joined by sample, derived
    columns added."""
    for dest, factor in plan.scales.values():
        for r, k in zip(dest, factor):
            block[r] *= k
    sample, rows = _join(samples)
    if rows is not None:  # topics with other samples: place each topic's rows in the union
        joined = _fresh((plan.rows, len(sample)), np.float64)
        joined[:] = np.nan
        for suffix, r in rows.items():
            dest = plan.leaves[suffix][2]
            joined[dest[:, None], r[None, :]] = block[dest, : len(r)]
        block = joined
    col = dict(zip(plan.names, block))
    if "boom_err_deg" in col:
        for joint in JOINTS:
            np.subtract(col[f"{joint}_ref_deg"], col[f"{joint}_deg"], out=col[f"{joint}_err_deg"])
    if "x_m" in col:
        col["x_m"][:], col["y_m"][:] = fk(np.radians(col["boom_deg"]), np.radians(col["arm_deg"]), *links)
    df = pd.DataFrame(block[: len(plan.names)].T, pd.Index(sample * dt, name="t_s"), list(plan.names), copy=False)
    df.insert(0, "sample", sample)
    if plan.source is not None:
        code = block[len(plan.names)]
        codes = np.where(np.isnan(code) | (code >= len(CONTROLLERS)), -1, np.nan_to_num(code)).astype(np.int64)
        df["controller"] = pd.Categorical.from_codes(codes, CONTROLLERS)
    df.attrs["sample_time_s"] = dt
    return df


def _pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1))


def frame(tables: Mapping[str, Payloads], dt: float, links: tuple[float, float]) -> pd.DataFrame:
    """The joined frame (see the module docstring) of the payloads of each topic, by suffix.

    ``dt``: sample time (s); ``links``: (l1, l2) link lengths (m) for the FK columns.
    A sample index repeated within a topic keeps its last message.
    """
    plan = _plan(tables)
    block = _fresh((plan.rows, max((len(tables[s]) for s in plan.leaves), default=0)), np.float64)
    samples = {s: np.empty(len(tables[s]), np.int64) for s in plan.leaves}

    def fill(suffix: str) -> None:
        start, rows = 0, tables[suffix]
        for b in rows.blocks:
            end = start + len(b)
            starts = np.arange(len(b), dtype=np.int64) * b.shape[1] + rows.skip
            _read_into(plan, suffix, b.reshape(-1), starts, block[:, start:end], samples[suffix][start:end])
            start = end

    with _pool() as pool:
        list(pool.map(fill, sorted(plan.leaves, key=lambda s: -len(plan.leaves[s][0]))))
    return _finish(plan, block, samples, dt, links)


def sim_tables(result: SimResult) -> dict[str, np.ndarray]:
    """The messages of an in-process run as structured arrays of ``messages.dtype``, by topic
    suffix; each row is a valid CDR payload (``row.tobytes()``) with its stamp left zero.
    """
    n = len(result.measured)
    tables = {s: np.zeros(n, msgs.dtype(msgs.REGISTRY[s])) for s in FRAME_TOPICS}
    for t in tables.values():
        t.view(np.uint8).reshape(n, -1)[:, : len(msgs.CDR_LE)] = np.frombuffer(msgs.CDR_LE, np.uint8)
        t["sample"] = np.arange(n)
    ref = result.reference
    state, truth, r = tables[_STATE], tables[_TRUTH], tables[_REF]
    state["sim_time"], state["angle"], state["counts"] = ref.t, result.measured, result.counts
    for f, name in enumerate(rig.TRUTH_FIELDS):
        truth[name] = result.truth[:, 2 * f : 2 * f + 2]
    r["angle"], r["rate"], r["x"], r["y"] = ref.angle, ref.rate, ref.x, ref.y
    tables[_CMD]["duty"], tables[_CMD]["controller"] = result.duty, int(result.kind)
    tel, terms = tables[_TEL], result.terms
    tel["controller"], tel["error"] = int(result.kind), terms[:, :, ctl.T_ERR]
    for name, k in (("p", ctl.T_P), ("i", ctl.T_I), ("d", ctl.T_D), ("fuzzy", ctl.T_FUZZY),
                    ("voltage", ctl.T_VOLT)):  # fmt: skip
        tel[name] = terms[:, :, k]
    tel["weights"] = terms[:, :, ctl.T_W : ctl.T_W + 3].reshape(n, 6)
    return tables


def frame_from_sim(result: SimResult, l1_m: float = L1_M, l2_m: float = L2_M) -> pd.DataFrame:
    """The frame of an in-process run, as :func:`load` gives it for the run's recording.

    ``l1_m``, ``l2_m``: link lengths (m) for the FK of the encoder angles (x_m, y_m).
    """
    tables = {s: Payloads.of(t) for s, t in sim_tables(result).items()}
    return frame(tables, result.dt, (l1_m, l2_m))


# ---- metrics ----------------------------------------------------------------------------


def _errors(df: pd.DataFrame) -> np.ndarray:
    """(n, 2) boom and arm errors in deg, rows where either is NaN left out."""
    cols = [f"{j}_err_deg" for j in JOINTS]
    missing = [c for c in cols if c not in df]
    if missing:
        raise AnalysisError(f"no {', '.join(missing)}: the frame needs rig/state and trajectory/reference")
    err = df[cols].to_numpy()
    err = err[~np.isnan(err).any(axis=1)]
    if not len(err):
        raise AnalysisError("no sample has both a reference and an encoder angle")
    return err


def sample_time(df: pd.DataFrame) -> float:
    """T in s: ``df.attrs["sample_time_s"]``, else the median step of the time index."""
    dt = df.attrs.get("sample_time_s")
    if dt:
        return float(dt)
    if len(df) < 2:
        return DEFAULT_SAMPLE_TIME_S
    return float(np.median(np.diff(df.index.to_numpy(np.float64))))


def metrics(df: pd.DataFrame) -> pd.DataFrame:
    """Tracking metrics per joint (rows boom, arm), as ``lab sim`` and ``lab up`` print them:
    max_abs_error_deg, rms_error_deg, iae_deg_s (sum |e| T) and p2p_error_deg, from
    lab.core.metrics.tracking over the rows that have both a reference and an encoder angle.
    """
    result = tracking(_errors(df), sample_time(df))
    return pd.DataFrame([result[j].as_dict() for j in JOINTS], pd.Index(JOINTS, name="joint"))


STEP_COLUMNS = ("t_s", "from_deg", "to_deg", "rise_time_s", "overshoot_deg", "overshoot_pct",
                "settling_time_s", "final_error_deg")  # fmt: skip


def is_stepwise(df: pd.DataFrame) -> bool:
    """Whether the reference is piecewise constant: it changes on at most 1 % of the samples
    (a step table), not on nearly every one (a circle, ramps)."""
    if any(f"{j}_ref_deg" not in df for j in JOINTS):
        return False
    ref = df[[f"{j}_ref_deg" for j in JOINTS]].dropna().to_numpy()
    changes = int(np.count_nonzero(np.any(ref[1:] != ref[:-1], axis=1)))
    return 0 < changes <= 0.01 * len(ref)


def step_metrics(df: pd.DataFrame) -> pd.DataFrame:
    """Response to each step of a stepwise reference, per joint (index joint, step 1..).

    A step starts at a sample whose reference differs from the one before (the first row
    is the initial hold, not a step) and lasts until the joint's next step or the end. With
    y0 the encoder angle at its start, r the new reference and A = r - y0:

    - rise_time_s: 10-90 %: from the first sample with (y - y0)/A >= 0.1 to the first with
      >= 0.9 (NaN if it never gets there)
    - overshoot_deg: max(0, max over the step of (y - r) sign A); overshoot_pct: of |A|
    - settling_time_s: from the step to the first sample after which |y - r| stays within
      max(2 % of |A|, 0.2 deg) until the step ends (NaN if the last sample is outside)
    - final_error_deg: r - y at the step's last sample

    Empty (with these columns) when the reference is not stepwise (:func:`is_stepwise`).
    """
    index = pd.MultiIndex.from_arrays([[], []], names=["joint", "step"])
    if not is_stepwise(df):
        return pd.DataFrame(columns=list(STEP_COLUMNS), index=index, dtype=float)
    rows: list[tuple[float, ...]] = []
    keys: list[tuple[str, int]] = []
    for joint in JOINTS:
        part = df[[f"{joint}_ref_deg", f"{joint}_deg"]].dropna()
        t, r, y = part.index.to_numpy(np.float64), *part.to_numpy().T
        starts = np.flatnonzero(r[1:] != r[:-1]) + 1
        for k, (k0, k1) in enumerate(zip(starts, [*starts[1:], len(r)]), 1):
            keys.append((joint, k))
            rows.append((t[k0], r[k0 - 1], r[k0], *_step(t[k0:k1] - t[k0], r[k0], y[k0:k1])))
    return pd.DataFrame(rows, pd.MultiIndex.from_tuples(keys, names=["joint", "step"]),
                        list(STEP_COLUMNS))  # fmt: skip


def _step(t: np.ndarray, target: float, y: np.ndarray) -> tuple[float, ...]:
    """rise time, overshoot (deg, %), settling time and final error of one step response."""
    amplitude = target - y[0]
    size = abs(amplitude)
    rise = overshoot = pct = math.nan
    if size > 0:
        progress = (y - y[0]) / amplitude
        reach = [np.flatnonzero(progress >= level) for level in (0.1, 0.9)]
        if all(len(x) for x in reach):
            rise = float(t[reach[1][0]] - t[reach[0][0]])
        overshoot = max(0.0, float(np.max((y - target) * np.sign(amplitude))))
        pct = 100.0 * overshoot / size
    outside = np.flatnonzero(np.abs(y - target) > max(SETTLING_BAND[0] * size, SETTLING_BAND[1]))
    if not len(outside):
        settling = 0.0
    elif outside[-1] == len(y) - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    return rise, overshoot, pct, settling, float(target - y[-1])


# ---- info -------------------------------------------------------------------------------


def _number(v: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, NaN and infinities as None."""
    v = v.item() if isinstance(v, np.generic) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _topic_info(data: TopicArrays, heads: np.ndarray, dt: float) -> dict[str, Any]:
    n = len(heads)
    span_s = float(heads[:, 1].max() - heads[:, 1].min()) / 1e9 if n else 0.0
    out: dict[str, Any] = {
        "type": data.cls.NAME, "count": n,
        "rate_hz": (n - 1) / span_s if n > 1 and span_s > 0 else None,
    }  # fmt: skip
    if data.cls.ENCODING == "cdr" and n:
        s = heads[:, 3]
        d = np.diff(s)
        out |= {
            "first_sample": int(s[0]), "last_sample": int(s[-1]),
            "sim_rate_hz": (n - 1) / ((s[-1] - s[0]) * dt) if s[-1] > s[0] else None,
            "gaps": int(np.count_nonzero(d > 1)), "missing": int(np.sum(d[d > 1] - 1)),
            "backwards": int(np.count_nonzero(d <= 0)),
        }  # fmt: skip
    return out


def info(path: str | Path) -> dict[str, Any]:
    """What ``lab info`` prints, JSON-ready: file, duration, topics with counts, rates and
    sample-index gaps, events, the run and recorder metadata, and the tracking metrics.

    Durations and rates: ``duration_s`` is sim time, first to last sample, ``wall_duration_s``
    and ``rate_hz`` come from the receive (log) times. Metrics and steps need rig/state and
    trajectory/reference, else they are None.
    """
    return load_with_info(path)[1]


def load_with_info(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """:func:`load` and :func:`info` of one recording, from one pass over the file."""
    scan, rig_name = _read(path)
    df = _frame_of(scan, rig_name)
    return df, _describe(scan, rig_name, df)


def _describe(scan: Scan, rig_name: str | None, df: pd.DataFrame) -> dict[str, Any]:
    run = _run(scan)
    dt = sample_time(df)
    heads = {t: d.heads() for t, d in scan.topics.items()}
    topics: dict[str, Any] = {t: _topic_info(d, heads[t], dt) for t, d in scan.topics.items()}
    topics |= {t: {"type": None, "count": c} for t, c in scan.foreign.items()}
    logs = [h[:, 1] for h in heads.values() if len(h)]
    wall = (max(x.max() for x in logs) - min(x.min() for x in logs)) / 1e9 if logs else 0.0
    events = [
        {"t_s": m.sample * dt, "daemon": m.daemon, "kind": m.kind, "detail": m.detail}
        for d in scan.topics.values() for m in d.messages
    ]  # fmt: skip
    summary = scan.metadata.get("summary")
    try:
        recorder = Summary.from_metadata(summary) if summary else None
    except (ValueError, TypeError):
        recorder = None
    result: dict[str, Any] = {
        "path": str(scan.path), "size_bytes": scan.size, "complete": scan.complete,
        "problems": scan.problems, "rig": rig_name, "samples": len(df),
        "sample_time_s": dt, "duration_s": len(df) and float(df.index[-1] - df.index[0]),
        "wall_duration_s": float(wall), "topics": topics, "events": events,
        "run": {k: _json_or_text(v) for k, v in run.items() if k not in ("config_json", "config_toml")},
        "config": _config(run), "attachments": scan.attachments,
        "recorder": None if recorder is None else {
            "rejected": recorder.rejected,
            "malformed": {t: s.malformed for t, s in recorder.topics.items() if s.malformed},
        },
        "metrics": None, "steps": None,
    }  # fmt: skip
    try:
        result["metrics"] = metrics(df).to_dict("index")
    except AnalysisError:
        return _clean(result)
    steps = step_metrics(df)
    if len(steps):
        result["steps"] = [{"joint": j, "step": k, **row} for (j, k), row in steps.iterrows()]
    return _clean(result)


def _json_or_text(text: str) -> Any:
    """A metadata value: decoded if it holds a JSON object or array (``versions``), else as is."""
    if text[:1] in "{[":
        try:
            return json.loads(text)
        except ValueError:
            pass
    return text


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return _number(v)
