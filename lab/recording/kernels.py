"""Numba kernels of the array reader: the records of a chunk's data split by channel, and
payload fields read into float64 columns.

Buffers are uint8 arrays of uncompressed records, laid out as :mod:`lab.recording.scan`
names them. The kernels inline one another, so they live in this one module (numba's
cache is per file).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from lab.core import messages as msgs
from lab.recording.scan import (
    AT_CHANNEL,
    AT_DATA,
    AT_LENGTH,
    AT_LOG_TIME,
    AT_PUBLISH_TIME,
    AT_SEQUENCE,
    OP_MESSAGE,
    PREFIX,
)

CODES = {"<f8": 0, "<i4": 1, "|u1": 2, "<u8": 3, "<u4": 4}  # how a leaf is read, by dtype
_TILE = 256  # payloads per cache block in _columns
_CDR_0, _CDR_1 = msgs.CDR_LE[0], msgs.CDR_LE[1]  # the bytes of the header a payload opens with
_PAYLOAD = PREFIX + AT_DATA  # a message's payload, from the start of its record


def leaves(cls: type[msgs.Message], field: str) -> list[tuple[int, int]]:
    """(byte offset, read code) of each scalar of ``field`` in a payload of ``cls``."""
    sub, offset = msgs.dtype(cls).fields[field][:2]
    base = sub.base
    return [(offset + k * base.itemsize, CODES[base.str]) for k in range(math.prod(sub.shape))]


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
def _length(b: np.ndarray, p: int) -> np.int64:
    """The body length of the record at ``p``."""
    return np.int64(_u64(b, p + AT_LENGTH))


@numba.njit(cache=True, nogil=True, inline="always")
def _channel(b: np.ndarray, p: int) -> np.int64:
    """The channel id of the message record at ``p``."""
    q = p + PREFIX + AT_CHANNEL
    return np.int64(b[q]) | (np.int64(b[q + 1]) << 8)


@numba.njit(cache=True, nogil=True)
def _check(buf: np.ndarray) -> tuple[bool, int, int]:
    """Walk the records of a chunk's data: (ok, highest channel id + 1, other records).

    ok is False if a record overruns ``buf`` or a message record is too short. (A pass of
    its own, so the next passes size their arrays once: arrays regrown in a loop are
    reference-counted at every step.)
    """
    n, p, top, nother = buf.size, 0, 0, 0
    while p < n:
        length = _length(buf, p) if p + PREFIX <= n else np.int64(-1)
        message = buf[p] == OP_MESSAGE
        if length < 0 or length > n - p - PREFIX or (message and length < AT_DATA):
            return False, 0, 0
        if message:
            top = max(top, _channel(buf, p) + 1)
        else:
            nother += 1
        p += PREFIX + length
    return True, top, nother


@numba.njit(cache=True, nogil=True)
def split(buf: np.ndarray) -> tuple:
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
        length = _length(buf, p)
        if buf[p] == OP_MESSAGE:
            c = _channel(buf, p)
            counts[c] += 1
            sums[c] += length
            widths[c] = length if widths[c] == -2 or widths[c] == length else -1
        p += PREFIX + length
    row, start = np.zeros(counts.size, np.int64), np.zeros(counts.size, np.int64)
    for c in range(1, counts.size):
        row[c], start[c] = row[c - 1] + counts[c - 1], start[c - 1] + sums[c - 1]
    bases = start.copy()
    packed, lengths = np.empty(sums.sum(), np.uint8), np.empty(counts.sum(), np.int64)
    others = np.empty((nother, 3), np.int64)
    p, m = 0, 0
    while p < n:
        length = _length(buf, p)
        if buf[p] == OP_MESSAGE:
            c = _channel(buf, p)
            k, b = row[c], start[c]
            row[c], start[c] = k + 1, b + length
            if widths[c] < 0:
                lengths[k] = length
            dst, src = packed[b : b + length], buf[p + PREFIX : p + PREFIX + length]
            for q in range(length):  # (an element loop over views: numba vectorises it)
                dst[q] = src[q]
        else:
            others[m, 0], others[m, 1], others[m, 2] = buf[p], p + PREFIX, length
            m += 1
        p += PREFIX + length
    ids = np.flatnonzero(counts)
    return True, ids, counts[ids], widths[ids], bases[ids], packed, lengths, others


@numba.njit(cache=True, nogil=True)
def index(buf: np.ndarray) -> tuple:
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
        length = _length(buf, p)
        if buf[p] == OP_MESSAGE:
            c = _channel(buf, p)
            counts[c] += 1
            if first[c] < 0:
                first[c] = length
            if (
                length != first[c]
                or length < AT_DATA + 2
                or buf[p + _PAYLOAD] != _CDR_0
                or buf[p + _PAYLOAD + 1] != _CDR_1
            ):
                bad[c] += 1
        p += PREFIX + length
    row = np.zeros(counts.size, np.int64)
    for c in range(1, counts.size):
        row[c] = row[c - 1] + counts[c - 1]
    starts = np.empty(counts.sum(), np.int64)
    p = 0
    while p < n:
        length = _length(buf, p)
        if buf[p] == OP_MESSAGE:
            c = _channel(buf, p)
            starts[row[c]] = p + _PAYLOAD
            row[c] += 1
        p += PREFIX + length
    ids = np.flatnonzero(counts)
    return True, ids, counts[ids], starts, first[ids] - AT_DATA, bad[ids] == 0


@numba.njit(cache=True, nogil=True)
def heads(rows: np.ndarray, sample_at: int) -> np.ndarray:
    """(n, 4) int64 sequence, log time, publish time, sample of packed message bodies."""
    out = np.empty((rows.shape[0], 4), np.int64)
    for i in range(rows.shape[0]):
        r = rows[i]
        out[i, 0], out[i, 1] = _u32(r, AT_SEQUENCE), _u64(r, AT_LOG_TIME)
        out[i, 2], out[i, 3] = _u64(r, AT_PUBLISH_TIME), _u64(r, sample_at)
    return out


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
