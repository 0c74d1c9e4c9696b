"""MCAP recordings: the recorder's writer, crash recovery, and the readers analysis uses.

Independent of the bus. :mod:`~lab.recording.writer` writes the bus payloads untouched;
:mod:`~lab.recording.scan` is the one walk over a file's records and the one chunk decoder,
tolerant of damage, that the record reader (:mod:`~lab.recording.reader`), recovery
(:mod:`~lab.recording.recover`) and the array reader (:mod:`~lab.recording.arrays`) stand on.
A truncated or damaged file reads every intact message with a
:class:`TruncatedRecordingWarning` (:func:`warn_damaged`), never an exception, and
:func:`recover` rebuilds an indexed file from it.
"""

from lab.recording.reader import ChannelInfo, RawMessage, Recording, TopicData
from lab.recording.recover import RecoveryReport, recover, recover_unfinished
from lab.recording.scan import (
    MAGIC,
    RecordingError,
    TruncatedRecordingWarning,
    is_unfinished,
    warn_damaged,
)
from lab.recording.writer import (
    MAX_REJECTED_KEYS,
    NS_PER_S,
    PROFILES,
    RecordingWriter,
    Summary,
    TopicStats,
)

__all__ = [
    "MAGIC",
    "MAX_REJECTED_KEYS",
    "NS_PER_S",
    "PROFILES",
    "ChannelInfo",
    "RawMessage",
    "Recording",
    "RecordingError",
    "RecordingWriter",
    "RecoveryReport",
    "Summary",
    "TopicData",
    "TopicStats",
    "TruncatedRecordingWarning",
    "is_unfinished",
    "recover",
    "recover_unfinished",
    "warn_damaged",
]
