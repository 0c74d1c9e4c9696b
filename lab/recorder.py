"""The MCAP recorder as a process on the bus.

It subscribes ``lab/<rig>/**`` losslessly (a :class:`lab.bus.Tap`: queued inside zenoh) and
every ``BATCH_S`` writes the payloads that came, untouched (``log_time`` = when it took them,
within ``BATCH_S`` of their arrival; ``publish_time`` = the publisher's HLC stamp;
``sequence`` = the sample index), flushing a chunk at least every second, so a kill loses at
most a second. Taking samples in batches rather than one callback each cut its CPU at 1 kHz
by half (BENCHMARKS.md). After the device's ``finished`` event it records until the loop
topics reach the last sample (the lossy ones get ``DRAIN_S`` more, or ``SETTLE_S`` once every
other daemon's last event is recorded), then closes the file and emits ``recorded`` with the
gaps per topic.
Unfinished recordings it finds beside its output (a killed recorder's) are recovered first.
When to close is :class:`lab.core.drain.Drain`'s; this module is its bus, clock and file.

A segmented recording (a split size or duration, or restarts) goes into numbered segments
(:class:`lab.recording.segments.SegmentedWriter`). For restarts ``lab up`` keeps a standby
recorder: it holds the last ``STANDBY_SAMPLES`` samples of the bus in a ring inside zenoh (no
Python runs per sample) and, told on stdin that the recorder died, writes them and carries
on into the next segment, so the restart loses nothing the ring still holds. A write the
disk refuses ends the recorder with a ``fault`` naming the file and its filesystem.

With triggers (``lab up --trigger``) it writes only windows around them, a segment each
(:class:`lab.recording.capture.WindowedWriter`). Whatever it writes, it holds the newest
``[record] ring_s`` seconds of the bus and answers `lab snapshot` with the newest of them.
"""

from __future__ import annotations

import dataclasses
import json
import os
import select
import shlex
import sys
import time
import uuid
from importlib import metadata

from lab import bus
from lab.core import messages as msgs
from lab.core.drain import Drain
from lab.recording import recover_unfinished
from lab.recording.capture import Held, sample_of, write_snapshot
from lab.recording.options import SNAPSHOT, RecordOptions
from lab.runtime.daemon import COMMAND_LINE_ENV, GO, RUN_ID_ENV, Daemon, Stopped

DRAIN_S = 1.0  # after the last loop sample or a stop, how long samples may still trickle in
SETTLE_S = 0.1  # after every other daemon's last event: a lossy block may come a little later
BATCH_S = 0.01  # the recorder wakes this often and writes what came, not once per message
LOSSLESS = (msgs.RigState, msgs.Command, msgs.Reference)
STANDBY_SAMPLES = 1 << 16  # a standby's ring: the newest samples of the bus, ~10 s of a run
SNAPSHOT_WAIT_S = 0.5  # a snapshot waits this long at most for the loop's topics to catch up
STANDBY_POLL_S = 0.05  # how often a standby looks for its cue (or a stop)
_OWN_RUN_ID = uuid.uuid4().hex[:16]  # a recorder started alone: the run is its own


def run_metadata(d: Daemon) -> dict[str, str]:
    """The ``run`` metadata record: what ran, with which configuration and versions."""
    plan = d.run.plan
    versions = {p: metadata.version(p) for p in ("lab", "eclipse-zenoh", "numpy", "numba", "mcap")}
    return {
        "controller": plan.controller.name,
        "trajectory": plan.trajectory,
        "model": plan.model,
        "plant": plan.plant.name,
        "mode": d.run.mode,
        "rig": d.rig,
        "run_id": os.environ.get(RUN_ID_ENV) or _OWN_RUN_ID,
        "sample_time_s": repr(plan.dt),
        "samples": str(len(plan.reference)),
        "command_line": os.environ.get(COMMAND_LINE_ENV, shlex.join(sys.argv)),
        "config_json": json.dumps(dataclasses.asdict(plan.config)),
        "versions": json.dumps(versions),
    }


def _standby(d: Daemon) -> tuple[bus.Tap, list[bus.Received]]:
    """Wait for the cue, holding the newest samples in a ring; then the recorder's tap and
    the samples the ring held (the tap's first samples may be among them)."""
    ring = bus.Tap(d.session, msgs.wildcard(d.rig), STANDBY_SAMPLES, ring=True)
    try:
        while not select.select([sys.stdin], [], [], STANDBY_POLL_S)[0]:
            d.check_stop()
        if sys.stdin.buffer.readline() != GO:  # lab up went away
            raise Stopped(f"{d.name}: standby released")
        tap = bus.Tap(d.session, msgs.wildcard(d.rig))
        return tap, ring.take()
    finally:
        ring.close()


def _unseen(batch: list[bus.Received], seen: set[tuple[str, bytes]]) -> list[bus.Received]:
    """``batch`` without its leading samples that are ``seen``; ``seen`` is emptied once a
    sample is not (the tap and the ring overlap only at the tap's start)."""
    for i, r in enumerate(batch):
        if (r.key, r.payload) not in seen:
            seen.clear()
            return batch[i:]
    return []


def _note_end(drain: Drain, r: bus.Received, now_ns: int) -> None:
    """Tell ``drain`` of a daemon's last event, if ``r`` (recorded) is one."""
    try:
        event = msgs.decode(msgs.Event, r.payload)
    except msgs.MessageError:
        return  # recorded as it came; the daemon's own poll counts it as malformed
    if event.kind in msgs.LAST_EVENTS:
        drain.ended(event.daemon, now_ns)


def run(d: Daemon, options: RecordOptions, *, standby: bool = False) -> None:
    path = options.path
    path.parent.mkdir(parents=True, exist_ok=True)
    tap, held = _standby(d) if standby else (bus.Tap(d.session, msgs.wildcard(d.rig)), [])
    seen = {(r.key, r.payload) for r in held}
    for fixed in recover_unfinished(path.parent):
        d.emit(msgs.EventKind.RECOVERED, path=str(fixed))
    plan = d.run.plan
    writer = options.writer(plan)
    events_key = msgs.key(msgs.Event, d.rig)
    loop_keys = [msgs.key(c, d.rig) for c in LOSSLESS]
    others = set(d.run.expect) - {d.name}
    drain = Drain(DRAIN_S, loop_keys, others, SETTLE_S)
    ring = Held(round(plan.config.record.ring_s / plan.dt), msgs.key(msgs.RigState, d.rig))
    snapshots = _Snapshots(d, options, ring, loop_keys)

    def on_finished(event: msgs.Event) -> None:
        if event.daemon == "device":
            drain.finished(event.sample)

    d.handlers[msgs.EventKind.FINISHED] = on_finished
    try:
        writer.start(run_metadata(d), plan.config_path, time_ns=time.time_ns())
        d.ready()
        while True:
            if held:
                batch, held = held, []
            else:
                time.sleep(BATCH_S)
                batch = _unseen(tap.take(), seen) if seen else tap.take()
            now = time.monotonic_ns()
            for r in batch:
                writer.write(r.key, r.payload, r.received_ns, r.sent_ns, r.seq)
                ring.add(r, sample_of(r.key, r.payload, r.seq))
                if r.key == events_key:
                    _note_end(drain, r, now)
            ring.trim()
            writer.maybe_flush(time.time_ns())
            snapshots.serve()
            d.poll_events()
            now = time.monotonic_ns()
            drain.update(now, d.stop.is_set(), lambda: ring.newest)
            if drain.over(now, len(batch)):
                break
    finally:
        tap.close()
        snapshots.close()
        summary = writer.close()  # after a failed write: the counters, nothing written
        d.emit(
            msgs.EventKind.RECORDED,
            path=str(path),
            segments=[str(p) for p in getattr(writer, "paths", [path])],
            drops={k: t.missing for k, t in summary.topics.items() if k != events_key},
            counts={k: t.count for k, t in summary.topics.items()},
            **({"windows": len(writer.paths)} if options.triggers else {}),
        )


class _Snapshots:
    """`lab snapshot` requests: each asks for the newest S seconds (JSON ``{"seconds": S}``)
    up to the newest state when it came, answered once the loop's other topics have reached
    that sample too (or ``SNAPSHOT_WAIT_S`` later), as an MCAP file; a ``snapshot`` event
    says which samples."""

    def __init__(self, d: Daemon, options: RecordOptions, ring: Held, loop_keys: list[str]) -> None:
        self.d, self.options, self.ring, self.loop_keys = d, options, ring, loop_keys
        self.requests = bus.Requests(d.session, msgs.rig_key(d.rig, SNAPSHOT))
        self.waiting: list[tuple[bus.Request, int, int, float]] = []  # request, n, top, until

    def serve(self) -> None:
        """Take new requests; answer those whose samples have all come."""
        for request in self.requests.take():
            try:
                seconds = float(json.loads(request.payload)["seconds"])
                if not seconds > 0:
                    raise ValueError
            except (ValueError, KeyError, TypeError):
                request.fail('a snapshot request is JSON {"seconds": S}, S > 0')
                continue
            top = self.ring.newest.get(self.ring.clock)
            if top is None:
                request.fail(f"the recorder of rig {self.d.rig!r} holds no samples yet")
                continue
            n = round(seconds / self.d.run.plan.dt)
            self.waiting.append((request, n, top, time.monotonic() + SNAPSHOT_WAIT_S))
        now, newest = time.monotonic(), self.ring.newest
        for item in list(self.waiting):
            request, n, top, until = item
            if now > until or all(newest.get(k, -1) >= top for k in self.loop_keys):
                self.waiting.remove(item)
                self._answer(request, n, top)

    def _answer(self, request: bus.Request, n: int, top: int) -> None:
        span, messages = self.ring.last(n, top)
        plan = self.d.run.plan
        meta = run_metadata(self.d)
        data = write_snapshot(span, messages, meta, plan.config_path, self.options.compression)
        request.reply(data)
        self.d.emit(
            msgs.EventKind.SNAPSHOT, top, first=span.start, samples=len(span), bytes=len(data)
        )

    def close(self) -> None:
        self.requests.close()
