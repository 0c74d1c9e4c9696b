"""The MCAP recorder as a process on the bus.

It subscribes ``lab/<rig>/**`` losslessly (a :class:`lab.bus.Tap`: queued inside zenoh) and
every ``BATCH_S`` writes the payloads that came, untouched (``log_time`` = when it took them,
within ``BATCH_S`` of their arrival; ``publish_time`` = the publisher's HLC stamp;
``sequence`` = the sample index), flushing a chunk at least every second, so a kill loses at
most a second. Taking samples in batches rather than one callback each cut its CPU at 1 kHz
by half (BENCHMARKS.md). After the device's ``finished`` event it records until the loop
topics reach the last sample (the lossy ones get ``DRAIN_S`` more), then closes the file and
emits ``recorded`` with the gaps per topic.
Unfinished recordings it finds beside its output (a killed recorder's) are recovered first.
When to close is :class:`lab.core.drain.Drain`'s; this module is its bus, clock and file.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import sys
import time
from importlib import metadata
from pathlib import Path

from lab import bus
from lab.core import messages as msgs
from lab.core.drain import Drain
from lab.recording import RecordingWriter, recover_unfinished
from lab.runtime.daemon import COMMAND_LINE_ENV, Daemon

DRAIN_S = 1.0  # after the last loop sample or a stop, how long samples may still trickle in
BATCH_S = 0.01  # the recorder wakes this often and writes what came, not once per message
LOSSLESS = (msgs.RigState, msgs.Command, msgs.Reference)


def run_metadata(d: Daemon) -> dict[str, str]:
    """The ``run`` metadata record: what ran, with which configuration and versions."""
    plan = d.run.plan
    versions = {p: metadata.version(p) for p in ("lab", "eclipse-zenoh", "numpy", "numba", "mcap")}
    return {
        "controller": plan.kind.name.lower(),
        "trajectory": plan.trajectory,
        "model": plan.model,
        "mode": d.run.mode,
        "rig": d.rig,
        "sample_time_s": repr(plan.dt),
        "samples": str(len(plan.reference)),
        "command_line": os.environ.get(COMMAND_LINE_ENV, shlex.join(sys.argv)),
        "config_json": json.dumps(dataclasses.asdict(plan.config)),
        "versions": json.dumps(versions),
    }


def run(d: Daemon, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    for fixed in recover_unfinished(path.parent):
        d.emit(msgs.EventKind.RECOVERED, path=str(fixed))
    tap = bus.Tap(d.session, msgs.wildcard(d.rig))
    writer = RecordingWriter(path)
    events_key = msgs.key(msgs.Event, d.rig)
    drain = Drain(DRAIN_S, [msgs.key(c, d.rig) for c in LOSSLESS])

    def on_finished(event: msgs.Event) -> None:
        if event.daemon == "device":
            drain.finished(event.sample)

    def lasts() -> dict[str, int | None]:
        return {k: t.last for k, t in writer.stats.topics.items()}

    d.handlers[msgs.EventKind.FINISHED] = on_finished
    try:
        writer.start(run_metadata(d), d.run.plan.config_path, time_ns=time.time_ns())
        d.ready()
        while True:
            time.sleep(BATCH_S)
            batch = tap.take()
            for r in batch:
                writer.write(r.key, r.payload, r.received_ns, r.sent_ns, r.seq)
            writer.maybe_flush(time.time_ns())
            d.poll_events()
            now = time.monotonic_ns()
            drain.update(now, d.stop.is_set(), lasts)
            if drain.over(now, len(batch)):
                break
    finally:
        tap.close()
        summary = writer.close()
        d.emit(
            msgs.EventKind.RECORDED,
            path=str(path),
            drops={k: t.missing for k, t in summary.topics.items() if k != events_key},
            counts={k: t.count for k, t in summary.topics.items()},
        )
