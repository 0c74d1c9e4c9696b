"""The MCAP recorder as a process on the bus.

It subscribes ``lab/<rig>/**`` losslessly and writes each payload untouched as it arrives
(``log_time`` = receive time, ``publish_time`` = the publisher's HLC stamp, ``sequence`` =
the sample index), flushing a chunk at least every second, so a kill loses at most a second.
After the device's
``finished`` event it records until the loop topics reach the last sample (the lossy ones
get ``DRAIN_S`` more), then closes the file and emits ``recorded`` with the gaps per topic.
Unfinished recordings it finds beside its output (a killed recorder's) are recovered first.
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
from lab.recording import RecordingWriter, recover_unfinished
from lab.runtime.daemon import COMMAND_LINE_ENV, Daemon

DRAIN_S = 1.0  # after the last loop sample or a stop, how long samples may still trickle in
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
        d.emit("recovered", path=str(fixed))
    tap = bus.Fifo(d.session, msgs.wildcard(d.rig))
    writer = RecordingWriter(path)
    events_key = msgs.key(msgs.Event, d.rig)
    loop_keys = [msgs.key(c, d.rig) for c in LOSSLESS]
    final: int | None = None
    drain_until = float("inf")

    def on_finished(event: msgs.Event) -> None:
        nonlocal final
        if event.daemon == "device":
            final = event.sample

    d.handlers["finished"] = on_finished
    try:
        writer.start(run_metadata(d), d.run.plan.config_path, time_ns=time.time_ns())
        d.ready()
        while True:
            received = tap.get(0.1)
            now = time.time_ns()
            if received is not None:
                writer.write(
                    received.key,
                    received.payload,
                    received.received_ns,
                    received.sent_ns,
                    received.seq,
                )
            writer.maybe_flush(now)
            d.poll_events()
            if final is not None and drain_until == float("inf"):
                topics = writer.stats.topics
                if all(k in topics and (topics[k].last or 0) >= final for k in loop_keys):
                    drain_until = time.monotonic() + DRAIN_S
            if d.stop.is_set() and drain_until == float("inf"):
                drain_until = time.monotonic() + DRAIN_S  # record what is still in flight
            if time.monotonic() > drain_until and tap.backlog == 0:
                break
    finally:
        tap.close()
        summary = writer.close()
        d.emit(
            "recorded",
            path=str(path),
            drops={k: t.missing for k, t in summary.topics.items() if k != events_key},
            counts={k: t.count for k, t in summary.topics.items()},
        )
