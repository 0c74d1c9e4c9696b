"""The MCAP framing: one damage-tolerant walk over a file's records, one chunk decoder.

Both readers stand on it: the record reader (:class:`lab.recording.Recording`,
:func:`lab.recording.recover`) and the array reader (:mod:`lab.recording.arrays`). Every
record opens with the same prefix (:data:`RECORD`: opcode u8, body length u64); a
:class:`Framing` maps a file read-only and walks those prefixes, and notes what it could not
read in ``problems``, in the words :func:`warn_damaged` reports to the user. Chunks are parsed
by :func:`chunk` and decompressed by :func:`decompress` (zstd, lz4 or none; the CRC of the
records checked on request).
"""

from __future__ import annotations

import io
import mmap
import os
import struct
import threading
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import mcap.records as rec
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode

from lab.errors import LabError

MAGIC = b"\x89MCAP0\r\n"

# Opcodes as plain ints (numba kernels compile them in as constants).
OP_HEADER = int(Opcode.HEADER)
OP_FOOTER = int(Opcode.FOOTER)
OP_SCHEMA = int(Opcode.SCHEMA)
OP_CHANNEL = int(Opcode.CHANNEL)
OP_MESSAGE = int(Opcode.MESSAGE)
OP_CHUNK = int(Opcode.CHUNK)
OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
OP_ATTACHMENT = int(Opcode.ATTACHMENT)
OP_METADATA = int(Opcode.METADATA)
OP_DATA_END = int(Opcode.DATA_END)

# Record layout, fixed by the MCAP spec. Kernels compile these in: numba's cache would not
# see a change here, and none can come.
RECORD = struct.Struct("<BQ")  # the prefix of every record: opcode, body length
PREFIX = RECORD.size  # a record's body starts this many bytes after the record
AT_LENGTH = 1  # the body length, in the prefix
MESSAGE = struct.Struct("<HIQQ")  # message body: channel id, sequence, log time, publish time
AT_CHANNEL, AT_SEQUENCE, AT_LOG_TIME, AT_PUBLISH_TIME = 0, 2, 6, 14  # in a message body
AT_DATA = MESSAGE.size  # the payload, in a message body
CHUNK = struct.Struct("<QQQII")  # start, end (ns), uncompressed size, CRC, compression length
MESSAGE_INDEX = struct.Struct("<HI")  # channel id, bytes of (log time, offset) pairs
MAX_CHUNK = 1 << 30  # an uncompressed size above this marks a corrupt chunk header
OVERRUN = "a record overruns its chunk"  # what a chunk whose records do not add up raises

CORRUPT = (McapError, struct.error, ValueError, RuntimeError, zstandard.ZstdError)
"""What reading a damaged record raises."""

RECORDS: dict[int, type[rec.McapRecord]] = {
    OP_HEADER: rec.Header,
    OP_SCHEMA: rec.Schema,
    OP_CHANNEL: rec.Channel,
    OP_METADATA: rec.Metadata,
    OP_ATTACHMENT: rec.Attachment,
}
"""The records the readers keep besides messages, by opcode."""

_SCRATCH = threading.local()  # per thread: the buffer zstd chunks decompress into


class RecordingError(LabError, ValueError):
    """A recording cannot be opened, read or written."""


class TruncatedRecordingWarning(UserWarning):
    """A recording ended early or held unreadable records; the intact messages were read."""


def warn_damaged(path: Path, problems: list[str], read: int, *, stacklevel: int = 2) -> None:
    """Warn that ``path`` is damaged (``problems``, a walk's words) and ``read`` messages
    were read; ``stacklevel`` as for :func:`warnings.warn`, counted from the caller."""
    warnings.warn(
        f"{path}: {'; '.join(problems)}; read {read} intact messages "
        "(`lab recover` rebuilds an indexed file)",
        TruncatedRecordingWarning,
        stacklevel=stacklevel + 1,
    )


def opcode_name(opcode: int) -> str:
    """The spec's name of an opcode ("CHUNK"), or "opcode N" for an unknown one."""
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode {opcode}"


def corrupt(opcode: int, at: int, exc: BaseException, *, chunked: bool = False) -> str:
    """The problem of an unreadable record at file offset ``at`` (``chunked``: a record
    inside the chunk at ``at``)."""
    where = f"in the CHUNK at byte {at}" if chunked else f"at byte {at}"
    return f"skipped a corrupt {opcode_name(opcode)} record {where}: {exc}"


def orphaned(count: int) -> str:
    """The problem of ``count`` messages on channels no intact record declares."""
    return f"{count} messages on unknown channels"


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


class Framing:
    """An MCAP file mapped read-only, walked record by record.

    RecordingError if the file cannot be read or does not open with (a prefix of) the
    magic. A walk notes damage in ``problems`` and never raises: a truncated file ends it;
    ``complete`` tells whether it reached the data-end record (or the footer).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            with open(self.path, "rb") as f:
                self.size = os.fstat(f.fileno()).st_size
                mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if self.size else b""
        except OSError as exc:
            raise RecordingError(f"cannot read {self.path}: {exc.strerror}") from None
        self.view = memoryview(mapped)
        if not MAGIC.startswith(self.view[: len(MAGIC)].tobytes()):
            raise RecordingError(f"{self.path} is not an MCAP file")
        self.complete = False
        self.problems: list[str] = []

    def records(self, *, summary: bool = False) -> Iterator[tuple[int, int, memoryview]]:
        """(opcode, file offset, body) of each record after the leading magic, in file order,
        to the data-end record; with ``summary``, on through the summary section. The footer
        is not given; damage past the data-end record is not a problem.
        """
        if self.size < len(MAGIC):
            self.problems.append(f"ends at byte {self.size}, inside the leading magic")
            return
        pos, ended = len(MAGIC), False
        while True:
            if pos + PREFIX > self.size:
                if not ended:
                    self.problems.append(f"ends at byte {pos} without a data-end record")
                return
            opcode, length = RECORD.unpack_from(self.view, pos)
            end = pos + PREFIX + length
            if end > self.size:
                if not ended:
                    self.problems.append(
                        f"truncated at byte {pos}, in a {opcode_name(opcode)} record"
                    )
                return
            if opcode == OP_FOOTER:
                self.complete = True
                return
            yield opcode, pos, self.view[pos + PREFIX : end]
            if opcode == OP_DATA_END:
                self.complete = ended = True
                if not summary:
                    return
            pos = end

    def segments(self) -> tuple[list[Chunk], list[tuple[int, int, bytes]]]:
        """One walk: the data section's chunks and runs of top-level messages (each a
        :class:`Chunk`, in file order), and the (opcode, offset, body) of the other records
        of :data:`RECORDS`, with the summary section's schemas and channels after them. A
        chunk whose header is corrupt is a problem, left out.
        """
        segments: list[Chunk] = []
        records: list[tuple[int, int, bytes]] = []
        loose, end, ended = -1, 0, False  # loose: the offset of a run of top-level messages
        for opcode, at, body in self.records(summary=True):
            if ended:
                if opcode in (OP_SCHEMA, OP_CHANNEL):
                    records.append((opcode, at, body.tobytes()))
                continue
            if opcode == OP_MESSAGE:
                loose, end = at if loose < 0 else loose, at + PREFIX + len(body)
                continue
            if loose >= 0:
                segments.append(Chunk.run(loose, self.view[loose:at]))
                loose = -1
            if opcode == OP_CHUNK:
                try:
                    segments.append(chunk(at, body))
                except CORRUPT as exc:
                    self.problems.append(corrupt(opcode, at, exc))
            elif opcode == OP_MESSAGE_INDEX and segments and len(body) >= MESSAGE_INDEX.size:
                channel, size = MESSAGE_INDEX.unpack_from(body)
                segments[-1].indexed[channel] = size // 16
            elif opcode == OP_DATA_END:
                ended = True
            elif opcode in RECORDS:
                records.append((opcode, at, body.tobytes()))
        if loose >= 0:
            segments.append(Chunk.run(loose, self.view[loose:end]))
        return segments, records


@dataclass(frozen=True, slots=True)
class Chunk:
    """Records to decompress: a chunk, or a run of top-level message records."""

    opcode: int  # OP_CHUNK, or OP_MESSAGE for a run of top-level messages
    at: int  # file offset of its (first) record
    size: int  # bytes of records, uncompressed
    crc: int  # CRC-32 of the uncompressed records (0: none recorded)
    compression: str  # "zstd", "lz4" or ""
    data: memoryview
    indexed: dict[int, int] = field(default_factory=dict)  # channel: messages, from the
    # MessageIndex records after a chunk (empty: none)

    @classmethod
    def run(cls, at: int, data: memoryview) -> Chunk:
        return cls(OP_MESSAGE, at, len(data), 0, "", data)


def chunk(at: int, body: memoryview) -> Chunk:
    """The chunk whose record body is ``body``; ValueError if its header is corrupt."""
    _, _, size, crc, name_len = CHUNK.unpack_from(body)
    compression = body[CHUNK.size : CHUNK.size + name_len].tobytes().decode()
    (data_len,) = struct.unpack_from("<Q", body, CHUNK.size + name_len)
    data = body[CHUNK.size + name_len + 8 :]
    if data_len > len(data) or size > MAX_CHUNK or (compression == "" and size != data_len):
        raise ValueError(f"bad chunk header (size {size}, data {data_len} bytes)")
    if compression not in ("zstd", "lz4", ""):
        raise ValueError(f"unsupported compression {compression!r}")
    return Chunk(OP_CHUNK, at, size, crc, compression, data[:data_len])


def decompress(c: Chunk, *, crc: bool) -> np.ndarray:
    """The uncompressed records of ``c``, uint8; ValueError if they are not ``c.size``
    bytes or, with ``crc``, fail the chunk's CRC. A zstd chunk lands in this thread's
    reused buffer: the array is valid until the thread's next call.
    """
    try:
        if c.compression == "zstd":
            scratch = getattr(_SCRATCH, "buf", None)
            if scratch is None or scratch.size < c.size:
                scratch = _SCRATCH.buf = np.empty(max(c.size, 1 << 20), np.uint8)
            buf = scratch[: c.size]
            reader, view, got = (
                zstandard.ZstdDecompressor().stream_reader(c.data),
                memoryview(buf),
                0,
            )
            while got < c.size and (step := reader.readinto(view[got:])):
                got += step
            if got != c.size or reader.read(1):
                raise ValueError(f"zstd data is not {c.size} bytes")
        elif c.compression == "lz4":
            buf = np.frombuffer(lz4.frame.decompress(c.data), np.uint8)
            if buf.size != c.size:
                raise ValueError(f"lz4 data is {buf.size} bytes, not {c.size}")
        else:
            buf = np.frombuffer(c.data, np.uint8)
    except (zstandard.ZstdError, RuntimeError) as exc:  # lz4 raises RuntimeError
        raise ValueError(f"{c.compression} decompression failed: {exc}") from None
    if crc and c.crc and zlib.crc32(buf) != c.crc:
        raise ValueError("chunk CRC mismatch")
    return buf


def chunk_records(data: memoryview) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of each record in a chunk's uncompressed ``data``; ValueError if one
    overruns it."""
    pos, n = 0, len(data)
    while pos < n:
        opcode, length = RECORD.unpack_from(data, pos)
        start, pos = pos + PREFIX, pos + PREFIX + length
        if pos > n:
            raise ValueError(OVERRUN)
        yield opcode, data[start:pos]


def read_record(opcode: int, body: bytes | memoryview) -> rec.McapRecord:
    """The record of :data:`RECORDS` with that opcode and body (one of CORRUPT if damaged)."""
    return RECORDS[opcode].read(ReadDataStream(io.BytesIO(body)))
