"""`lab snapshot`: the running rig's newest seconds, as its recorder holds them, in a file.

The recorder of the run (:mod:`lab.recorder`) holds the newest ``[record] ring_s`` seconds of
the bus and answers a request on ``lab/<rig>/recorder/snapshot`` with an MCAP file of the
newest S of them: the same messages a full recording has of those samples, with the run's
metadata and config. It works whatever the recorder writes (the whole run, segments or
trigger windows); a run started with ``--no-record`` has no recorder to ask.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from lab import bus
from lab.core import messages as msgs
from lab.errors import LabError
from lab.recording.options import SNAPSHOT, claim
from lab.recording.reader import Recording

__all__ = ["Snapshot", "snapshot"]

FIND_S = 3.0  # how long to look for the run's recorder
ANSWER_S = 30.0  # how long the recorder may take to write the file


class NoRecorder(LabError):
    """No recorder of the rig answers: no run, or one without a recorder."""

    exit_code = 1


@dataclass(frozen=True, slots=True)
class Snapshot:
    """What `lab snapshot` wrote: the file and the samples ``first`` .. ``last`` in it."""

    path: Path
    first: int
    last: int
    bytes: int


def snapshot(cfg: bus.BusConfig, seconds: float, out: Path, overwrite: bool = False) -> Snapshot:
    """Ask the recorder of ``cfg.rig`` for its newest ``seconds`` (up to what it holds) and
    write them to ``out``: refused, one line, if ``out`` exists (unless ``overwrite``) or its
    folder is not writable, before anything is asked."""
    if not seconds > 0:
        raise LabError(f"--seconds must be > 0, got {seconds:g}")
    claim(out, "--out", overwrite)
    with bus.open_session(cfg) as session, bus.Presence(session, cfg.rig) as presence:
        if presence.wait_alive(["recorder"], FIND_S):
            raise NoRecorder(
                f"no recorder of rig {cfg.rig!r} is alive (is a run going, and recorded? a run "
                "with --no-record has none; see --rig, --connect)"
            )
        key = msgs.rig_key(cfg.rig, SNAPSHOT)
        data = bus.ask(session, key, json.dumps({"seconds": seconds}).encode(), ANSWER_S)
    if data is None:
        raise NoRecorder(f"the recorder of rig {cfg.rig!r} did not answer within {ANSWER_S:g} s")
    out.write_bytes(data)
    span = Recording(out).metadata["snapshot"]
    return Snapshot(out, int(span["first_sample"]), int(span["last_sample"]), len(data))
