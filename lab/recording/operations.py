"""A recording's operator events as those of a new run (``lab sim --events REC.mcap``)."""

from __future__ import annotations

from pathlib import Path

from lab.core import messages as msgs
from lab.core.operator import Operation, OperationError, operations
from lab.recording.reference import one_topic


def recorded_operations(path: Path, dt: float) -> list[Operation]:
    """The switches and sets the controller of the run recorded in ``path`` took, by sample,
    for a run of sample time ``dt`` (s). OperationError if the file is not a recording of
    one rig's events at that sample time, or holds an event the daemon could not have sent."""
    recording, topic = one_topic(path, msgs.Event, dt, OperationError)
    events = []
    for payload in recording.by_topic([topic])[topic].payloads:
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
