"""Crash recovery: an indexed, finished file rebuilt from what a killed recorder left.

A recording killed mid-run loses at most the messages since its last flush; :func:`recover`
copies every intact record of the rest, and :func:`recover_unfinished` does so in place for
the lab recordings of a folder.
"""

from __future__ import annotations

import itertools
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import mcap.records as rec
from mcap.writer import Writer

import lab
from lab.recording.reader import RawMessage, Record, Recording, walk
from lab.recording.scan import Framing, RecordingError, TruncatedRecordingWarning, is_unfinished
from lab.recording.writer import Summary, TopicStats, in_use, sequenced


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
    framing = Framing(src)  # raises RecordingError now if src is unreadable
    items = walk(framing)
    first = next(items, None)
    header = first if isinstance(first, rec.Header) else rec.Header("", "")
    try:
        with open(dst, "wb") as f:
            copy = _Copy(Writer(f), header)
            for item in itertools.chain(() if first is header else (first,), items):
                copy.add(item)
            copy.finish(
                {
                    "source": str(src),
                    "complete": str(framing.complete).lower(),
                    "problems": "; ".join(framing.problems),
                }
            )
    except OSError as exc:
        raise RecordingError(f"cannot write {dst}: {exc.strerror}") from None
    return RecoveryReport(
        src,
        dst,
        framing.complete,
        sum(c[1].count for c in copy.channels.values()),
        len(copy.channels),
        len(copy.metadata),
        copy.attachments,
        tuple(framing.problems),
    )


class _Copy:
    """The records and messages of a walk, written to a new file as they come."""

    def __init__(self, w: Writer, header: rec.Header) -> None:
        self.w = w
        self.schemas: dict[int, int] = {}
        self.channels: dict[str, tuple[int, TopicStats, bool]] = {}  # by topic
        self.metadata: list[str] = []
        self.attachments = 0
        w.start(header.profile, header.library or f"lab {lab.__version__}")

    def add(self, item: Record | RawMessage | None) -> None:
        w = self.w
        if isinstance(item, RawMessage):
            channel, stats, periodic = self.channels[item.topic]
            w.add_message(
                channel, item.log_time_ns, item.payload, item.publish_time_ns, item.sequence
            )
            stats.count += 1
            if periodic:
                stats.add(item.sequence)
        elif isinstance(item, rec.Schema) and item.id not in self.schemas:
            self.schemas[item.id] = w.register_schema(item.name, item.encoding, item.data)
        elif isinstance(item, rec.Channel) and item.topic not in self.channels:
            sid = self.schemas.get(item.schema_id, 0)
            channel = w.register_channel(item.topic, item.message_encoding, sid, item.metadata)
            self.channels[item.topic] = (channel, TopicStats(), sequenced(item.message_encoding))
        elif isinstance(item, rec.Metadata):
            w.add_metadata(item.name, item.metadata)
            self.metadata.append(item.name)
        elif isinstance(item, rec.Attachment):
            a = item
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
            self.attachments += 1

    def finish(self, recovery: dict[str, str]) -> None:
        """Add a ``summary`` (if the source had none) and the ``recovery`` record; close."""
        if "summary" not in self.metadata:
            stats = {topic: c[1] for topic, c in self.channels.items()}
            self.w.add_metadata("summary", Summary(stats, {}).to_metadata())
        self.w.add_metadata("recovery", recovery)
        self.w.finish()


def _ours(path: Path) -> bool:
    """Whether ``path`` was written by a lab recorder (MCAP profile "lab")."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedRecordingWarning)
            return Recording(path).profile == "lab"
    except RecordingError:
        return False


def recover_unfinished(folder: Path) -> list[Path]:
    """Recover every unfinished lab recording in ``folder`` in place, keeping the original
    beside it as ``.mcap.truncated``; other MCAP files, and those a live recorder is writing
    (a second recorder of the run, another rig's), are left alone."""
    recovered = []
    for path in sorted(folder.glob("*.mcap")):
        if is_unfinished(path) and _ours(path) and not in_use(path):
            fixed = path.with_suffix(".recovering")
            recover(path, fixed)
            path.rename(path.with_suffix(".mcap.truncated"))
            fixed.rename(path)
            recovered.append(path)
    return recovered
