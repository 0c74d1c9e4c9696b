"""A recording's operator events as those of a new run (``lab sim --events REC.mcap``)."""

from __future__ import annotations

from pathlib import Path

from lab.core import messages as msgs
from lab.core.operator import Operation, OperationError, operations
from lab.recording.reader import Recording


def recorded_operations(path: Path, dt: float) -> list[Operation]:
    """The switches and sets the controller of the run recorded in ``path`` took, by sample,
    for a run of sample time ``dt`` (s). OperationError if the file is not a recording of
    one rig's events at that sample time, or holds an event the daemon could not have sent."""
    if not path.is_file():
        raise OperationError(f"{path}: recording not found")
    recording = Recording(path)
    topics = [c.topic for c in recording.channels.values() if c.type is msgs.Event]
    if len(topics) != 1:
        found = "no" if not topics else f"{len(topics)} rigs'"
        raise OperationError(f"{path}: {found} {msgs.Event.SUFFIX} topic, need one")
    recorded_dt = recording.metadata.get("run", {}).get("sample_time_s")
    if recorded_dt is not None and float(recorded_dt) != dt:
        raise OperationError(
            f"{path}: recorded with sample time {float(recorded_dt)} s, this run's is {dt} s"
        )
    events = []
    for payload in recording.by_topic(topics)[topics[0]].payloads:
        try:
            e = msgs.decode(msgs.Event, payload)
        except msgs.MessageError:
            continue  # what the recorder took but no daemon sent is not the run's
        if e.daemon == "controller":
            events.append((e.sample, e.kind, e.detail))
    try:
        return operations(events)
    except OperationError as exc:
        raise OperationError(f"{path}: {exc}") from None
