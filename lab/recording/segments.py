"""Recordings in numbered segments: their names, the writer that rotates them, and sources.

A segmented recording ``DIR/NAME.mcap`` is the files ``DIR/NAME-000.mcap``,
``DIR/NAME-001.mcap``, ... each a complete MCAP file of its own (header, ``run`` metadata,
config attachment, ``summary``), so any one of them reads alone. :class:`SegmentedWriter`
rotates into the next one at the first flush past a size (bytes) or a span of log time (ns);
a recorder restarted on the same name continues at the next free number. :func:`sources`
turns what a user names (a file, a glob, a segmented name, or a list of them) into files.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

from lab.recording.scan import RecordingError
from lab.recording.writer import RecordingWriter, Summary

Source = str | os.PathLike[str]
Sources = Source | Iterable[Source]
_GLOB = re.compile(r"[*?\[]")
SEGMENT = re.compile(r"-\d{3,}$")
"""The segment number at the end of a segment's stem."""


def segment_path(base: Path, n: int) -> Path:
    """Segment ``n`` (0, 1, ...) of the segmented recording ``base`` (``NAME.mcap``)."""
    return base.with_name(f"{base.stem}-{n:03d}{base.suffix}")


def segment_paths(base: Path) -> list[Path]:
    """The segments of ``base`` that exist, in segment order."""
    pattern = re.compile(re.escape(base.stem) + r"-(\d{3,})" + re.escape(base.suffix))
    found = []
    for path in base.parent.glob(f"{glob.escape(base.stem)}-*{base.suffix}"):
        match = pattern.fullmatch(path.name)
        if match:
            found.append((int(match[1]), path))
    return [p for _, p in sorted(found)]


def next_segment(base: Path) -> int:
    """The number of the next segment of ``base``: one past the highest that exists."""
    last = segment_paths(base)
    return int(last[-1].stem.rsplit("-", 1)[1]) + 1 if last else 0


def sources(names: Sources) -> list[Path]:
    """The files ``names`` stand for, in order: each a file, a glob pattern (matches sorted)
    or a segmented recording's name (its segments); RecordingError if one names nothing."""
    items = [names] if isinstance(names, str | os.PathLike) else list(names)
    out: list[Path] = []
    for item in items:
        text = os.fspath(item)
        if _GLOB.search(text) and not Path(text).exists():
            matched = sorted(Path(p) for p in glob.glob(text))
            if not matched:
                raise RecordingError(f"no recording matches {text}")
            out += matched
        elif not Path(text).exists() and (parts := segment_paths(Path(text))):
            out += parts
        else:
            out.append(Path(text))
    if not out:
        raise RecordingError("no recording given")
    return list(dict.fromkeys(out))


class SegmentedWriter:
    """A :class:`RecordingWriter` that rotates into numbered segments.

    Rotation happens at a flush: once the segment's file holds ``split_bytes`` or more, or
    its log times span ``split_ns`` or more (None: no limit). Every segment starts with the
    same ``run`` metadata and config attachment. ``make(path)`` opens each segment's writer.
    """

    def __init__(
        self,
        base: Path,
        make: Callable[[Path], RecordingWriter],
        *,
        split_bytes: int | None = None,
        split_ns: int | None = None,
    ) -> None:
        for name, value in (("split size", split_bytes), ("split duration", split_ns)):
            if value is not None and value <= 0:
                raise RecordingError(f"{name} must be > 0, got {value}")
        self.base, self._make = base, make
        self._split_bytes, self._split_ns = split_bytes, split_ns
        self._number = next_segment(base)
        self.paths: list[Path] = []
        self.summaries: list[Summary] = []
        self.writer = self._open()
        self._run: Mapping[str, str] = {}
        self._config: Source | None = None
        self._began = 0

    def _open(self) -> RecordingWriter:
        path = segment_path(self.base, self._number)
        self._number += 1
        self.paths.append(path)
        return self._make(path)

    def start(
        self, run: Mapping[str, str], config_file: Source | None = None, *, time_ns: int
    ) -> None:
        """As :meth:`RecordingWriter.start`, for this and every later segment."""
        self._run, self._config, self._began = dict(run), config_file, time_ns
        self.writer.start(self._run, config_file, time_ns=time_ns)

    def write(
        self,
        key: str,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> bool:
        """As :meth:`RecordingWriter.write`; may rotate after it."""
        ok = self.writer.write(key, payload, log_time_ns, publish_time_ns, sequence)
        self._rotate_if_due(log_time_ns)
        return ok

    def maybe_flush(self, now_ns: int) -> bool:
        """As :meth:`RecordingWriter.maybe_flush`; may rotate after it."""
        flushed = self.writer.maybe_flush(now_ns)
        self._rotate_if_due(now_ns)
        return flushed

    def _rotate_if_due(self, now_ns: int) -> None:
        full = self._split_bytes is not None and self.writer.size >= self._split_bytes
        long = self._split_ns is not None and now_ns - self._began >= self._split_ns
        if full or long:
            self.summaries.append(self.writer.close())
            self.writer = self._open()
            self._began = now_ns
            self.writer.start(self._run, self._config, time_ns=now_ns)

    @property
    def stats(self) -> Summary:
        """The counters of every segment so far, added up."""
        return Summary.total([*self.summaries, self.writer.stats])

    def close(self) -> Summary:
        """Close the open segment; the counters of every segment, added up."""
        self.summaries.append(self.writer.close())
        return Summary.total(self.summaries)
