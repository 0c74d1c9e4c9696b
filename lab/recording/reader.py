"""The record reader: a recording's channels, metadata, attachments and messages.

A finished file is described from its summary section (mcap's seeking reader), anything
else by one walk of its data section (:class:`lab.recording.scan.Framing`), which reads
every intact message of a truncated or damaged file with a
:class:`TruncatedRecordingWarning`, never an exception. Chunk CRCs are checked.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mcap.records as rec
import numpy as np
from mcap.reader import make_reader

from lab.core import messages as msgs
from lab.errors import MessageError
from lab.recording.arrays import learn
from lab.recording.scan import (
    AT_DATA,
    CORRUPT,
    MESSAGE,
    OP_CHUNK,
    OP_MESSAGE,
    RECORDS,
    Chunk,
    Framing,
    RecordingError,
    chunk,
    chunk_records,
    corrupt,
    decompress,
    is_unfinished,
    orphaned,
    read_record,
    warn_damaged,
)
from lab.recording.writer import Summary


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


Record = rec.Header | rec.Schema | rec.Channel | rec.Metadata | rec.Attachment
_Message = tuple[int, int, int, int, bytes]  # channel id, log time, publish time, sequence, data


def _item(opcode: int, body: memoryview) -> Record | _Message | None:
    if opcode == OP_MESSAGE:
        channel, sequence, log_time, publish_time = MESSAGE.unpack_from(body)
        return (channel, log_time, publish_time, sequence, bytes(body[AT_DATA:]))
    return read_record(opcode, body) if opcode in RECORDS else None


def _chunk_items(c: Chunk) -> list[Record | _Message]:
    """The records of one chunk, all or nothing (one of CORRUPT if any is unreadable)."""
    data = memoryview(decompress(c, crc=True))
    return [i for opcode, body in chunk_records(data) if (i := _item(opcode, body)) is not None]


def walk(framing: Framing) -> Iterator[Record | RawMessage]:
    """Every intact record of :data:`~lab.recording.scan.RECORDS` and message of the data
    section, in file order.

    Index records are skipped; a corrupt record or chunk is skipped whole and noted in
    ``framing.problems``, as are messages on unknown channels.
    """
    topics: dict[int, str] = {}
    orphans = 0
    for opcode, at, body in framing.records():
        try:
            items = _chunk_items(chunk(at, body)) if opcode == OP_CHUNK else [_item(opcode, body)]
        except CORRUPT as exc:
            framing.problems.append(corrupt(opcode, at, exc))
            continue
        for item in items:
            if type(item) is tuple:
                topic = topics.get(item[0])
                if topic is None:
                    orphans += 1
                else:
                    yield RawMessage(topic, *item[1:])
            elif item is not None:
                if isinstance(item, rec.Channel):
                    topics.setdefault(item.id, item.topic)
                yield item
    if orphans:
        framing.problems.append(orphaned(orphans))


class Recording:
    """A recording opened for reading, finished or truncated.

    A finished file is described from its summary section, anything else by one walk.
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
        except CORRUPT:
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
        channels = list(channels)
        learn(channels, schemas)
        for c in channels:
            schema = schemas.get(c.schema_id)
            self.channels[c.topic] = ChannelInfo(
                c.topic,
                c.message_encoding,
                schema.name if schema else "",
                _type_of(c.topic),
                counts.get(c.topic, 0),
            )

    def _walk(self) -> Iterator[Record | RawMessage]:
        """A walk of the file that warns, once per Recording, about what it could not read."""
        framing = Framing(self.path)
        read = 0
        for item in walk(framing):
            read += isinstance(item, RawMessage)
            yield item
        problems = framing.problems or ([] if self.finished else ["no summary and footer"])
        if problems and not self._warned:
            self._warned = True
            warn_damaged(self.path, problems, read, stacklevel=3)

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
