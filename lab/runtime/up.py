"""`lab up`: start the daemons of a run as processes, drive the run, stop them, summarise.

The process running `lab up` is the hub of the bus: the daemons it starts join it, and it
relays the bus one way to viewers on ``[bus] viewers`` (``lab.bus.relay``). It spawns
each daemon as a fresh interpreter (``python -m lab daemon NAME``: exec, never a fork of a
process with zenoh open), waits until every daemon of the run is ready, emits ``start``,
follows the measured state (progress, tracking error), and after the device's ``finished``
and the recorder's ``recorded`` it waits for its children and prints the summary. After the
device's ``estopped`` (``lab estop``) it emits ``stop`` and ends the same way, with exit code
``lab.outcome.ESTOP_EXIT``. Ctrl-C or SIGTERM emits ``stop``; children that do not exit in
time are terminated, then killed, by PID. The run goes step by step: the daemons of the run
(``--only``), the recording's place, driving it (``_drive``: hub, spawn, ready, start,
follow, reap), and its outcome (``_summarise``: a typed :class:`lab.outcome.UpOutcome`).

A daemon that dies fails the run, which stops: a child by its exit code, a daemon of the run
started elsewhere (``--only``) by its liveliness (:mod:`lab.runtime.supervise`). With
``[record] restart = ["recorder"]`` (or ``--restart recorder``) a dead recorder is replaced
by its standby (started beside it: :mod:`lab.recorder`), which writes the next segment, and
a new standby is started.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lab import bus
from lab.core import durations
from lab.core import messages as msgs
from lab.core.metrics import tracking
from lab.errors import ConfigError, LabError
from lab.outcome import UpOutcome, degraded
from lab.recording.options import RecordOptions, claim
from lab.recording.segments import segment_paths
from lab.runplan import RunOptions, RunPlan, summary
from lab.runtime import placement, supervise
from lab.runtime.daemon import READY_TIMEOUT_S, schemas

POLL_S = 0.05  # how often lab up takes the states that came, while the run goes
COMPILING_HINT_S = 3.0  # waiting this long for ready means kernels compile: say so
EXIT_WAIT_S = 10.0  # how long children get to exit after the run, before SIGTERM
LINK_GRACE_S = 10.0  # every daemon alive at the hub this long, yet one not ready: no mesh
VIEW_READY_S = 30.0  # at most this long the run waits for its `lab view` to subscribe
READY_ATTEMPTS = 3  # a run whose daemons did not all become ready starts them again, twice


class RunFailed(LabError):
    """A daemon failed or the run could not complete."""

    exit_code = 1


class NotReady(RunFailed):
    """The daemons of a run did not all become ready in time."""


class Terminated(LabError):
    """`lab up` got SIGTERM: it stopped the run and its daemons, as Ctrl-C does."""

    exit_code = 128 + signal.SIGTERM  # 143: what a shell reports for a process SIGTERM ended


def _on_sigterm(signum: int, frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: the stop and reaping that follow finish
    raise Terminated("terminated: the run was stopped")


@dataclass
class _Outcome:
    ready: dict[str, set[int]] = field(default_factory=dict)  # daemon: the pids that said so
    placement: dict[str, Any] = field(default_factory=dict)  # by process: what it applied
    finished: dict[str, Any] | None = None
    controller: dict[str, Any] = field(default_factory=dict)  # the controller's finished event
    recorded: dict[str, dict[str, Any]] = field(default_factory=dict)  # by path: each
    # recorder's ``recorded`` (a second recorder of the run, started elsewhere, has its own)
    estop: dict[str, Any] | None = None  # the device's first estopped event: sample, by
    faults: list[str] = field(default_factory=list)
    fallbacks: list[str] = field(default_factory=list)  # controllers that failed; the run went on
    said: set[str] = field(default_factory=set)  # daemons that sent their last event
    exits: dict[str, float] = field(default_factory=dict)  # daemon: first seen exited (monotonic)
    restarts: list[dict[str, Any]] = field(default_factory=list)  # daemons replaced, and why
    watchdogs: int = 0  # the device's watchdog events: PWM zeroed after silence


def default_record_path(plan: RunPlan) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = (
        Path(plan.trajectory).stem
        if plan.trajectory not in ("steps", "circle")
        else plan.trajectory
    )
    return Path("recordings") / f"{stamp}-{plan.controller.name}-{name}.mcap"


def up(
    opts: RunOptions,
    record: RecordOptions | None,
    only: tuple[str, ...] | None,
    progress: bool,
    view_port: int | None = None,
    overwrite: bool = False,
) -> UpOutcome:
    """Run one trajectory on the distributed lab (recorded as ``record`` says, if given) and
    say how it went. ``view_port``: also serve the run to Foxglove (`lab view`) on 127.0.0.1
    at that port; ``overwrite``: replace a recording already at ``record``'s path. SIGTERM
    stops it as Ctrl-C does, then raises Terminated."""
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        plan = opts.plan()
        expect, local = _daemons(record, only)
        _prepare_record(record, overwrite)
        driven = _drive(plan, opts, record, expect, local, progress, view_port)
        return _summarise(plan, opts.mode, record, driven)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _daemons(
    record: RecordOptions | None, only: tuple[str, ...] | None
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The daemons of the run, and those to start here (``--only``; ConfigError if unknown)."""
    expect = tuple(d for d in msgs.DAEMONS if d != "recorder" or record is not None)
    local = expect if only is None else only
    unknown = sorted(set(local) - set(expect))
    if unknown:
        raise ConfigError(
            f"--only: {', '.join(unknown)} is not a daemon of this run ({', '.join(expect)})"
        )
    return expect, local


def _prepare_record(record: RecordOptions | None, overwrite: bool) -> None:
    """Before any process starts: the recording's place claimed (lab.recording.options.claim)."""
    if record is not None:
        claim(record.path, "--record", overwrite, segment_paths(record.path))


@dataclass
class _Driven:
    """What driving the run gave: the events, the angles measured, the wall time, the exit
    codes of the daemons (and of `lab view`, if it ran)."""

    outcome: _Outcome
    angles: np.ndarray  # [sample, joint], rad; NaN for samples no state was seen of
    wall_s: float
    codes: dict[str, int]
    view: dict[str, Any] | None


def _drive(
    plan: RunPlan,
    opts: RunOptions,
    record: RecordOptions | None,
    expect: tuple[str, ...],
    local: tuple[str, ...],
    progress: bool,
    view_port: int | None,
) -> _Driven:
    """Open the hub, start the daemons, wait until they are ready, start the run, follow it
    (states, events, restarts, faults) to its end, then stop and reap every child."""
    hub = opts.bus(plan.config)
    standby = record is not None and record.restart and "recorder" in local
    angles = np.full((len(plan.reference), 2), np.nan)
    outcome = _Outcome()
    children: dict[str, subprocess.Popen[bytes]] = {}
    spares: dict[str, subprocess.Popen[bytes]] = {}  # standbys, by the daemon they replace
    cpus = placement.allowed()  # before lab up places itself: its children place within these
    outcome.placement["up"] = placement.place("up", plan.config.run, cpus)
    wall, view_code = 0.0, None
    router = bus.Hub(hub, schemas())
    with (
        router as session,
        supervise.Elsewhere(session, hub.rig, set(expect) - set(local)) as elsewhere,
    ):
        events = bus.Fifo(session, msgs.key(msgs.Event, hub.rig))
        presence = bus.Presence(session, hub.rig)  # what the hub sees alive, kept current
        states = bus.Tap(session, msgs.key(msgs.RigState, hub.rig))
        start_pub = bus.Publisher(
            session, msgs.key(msgs.Event, hub.rig), bus.Flow.EVENT, "application/json"
        )
        view = None if view_port is None else _spawn_view(hub, view_port)
        try:
            for attempt in range(READY_ATTEMPTS):
                for name in local:
                    children[name] = supervise.spawn(name, opts, expect, record)
                if standby:
                    spares["recorder"] = supervise.spawn(
                        "recorder", opts, expect, record, standby=True
                    )
                try:
                    _wait_ready(presence, events, outcome, expect, children, elsewhere, progress)
                    break
                except NotReady as exc:
                    if attempt + 1 == READY_ATTEMPTS or set(local) != set(expect):
                        raise
                    print(f"lab: {exc}; starting the daemons again", file=sys.stderr)
                    start_pub.put(msgs.encode(_event(msgs.EventKind.STOP)))
                    supervise.reap(children, EXIT_WAIT_S)
                    supervise.reap(spares, EXIT_WAIT_S)
                    children.clear()
                    spares.clear()
                    outcome.ready.clear()
            if view is not None:  # its bridge subscribed: it shows the run from sample 0
                router.viewed(VIEW_READY_S)
            t0 = time.perf_counter()
            start_pub.put(msgs.encode(_event(msgs.EventKind.START)))
            stopping = False
            with _Progress(len(plan.reference), progress) as bar:
                while not _done(outcome, record, children):
                    _take_states(states, angles, bar)
                    _take_events(events, outcome)
                    supervise.restart(children, spares, outcome.restarts, opts, expect, record)
                    supervise.check(children, outcome.faults, outcome.said, outcome.exits)
                    elsewhere.check(outcome.said, outcome.faults)
                    if outcome.estop is not None and not stopping:  # end the run, record it all
                        start_pub.put(msgs.encode(_event(msgs.EventKind.STOP)))
                        stopping = True
            wall = time.perf_counter() - t0
            _take_states(states, angles, None)
        finally:  # the end, Ctrl-C or a failure: stop the run, then reap the children
            start_pub.put(msgs.encode(_event(msgs.EventKind.STOP)))
            for spare in spares.values():
                supervise.release(spare)
            codes = supervise.reap(children, EXIT_WAIT_S)
            supervise.reap(spares, EXIT_WAIT_S)
            _take_events(events, outcome)  # the last words of daemons that ended meanwhile
            if view is not None:
                view.terminate()  # its cue to stop serving
                view_code = supervise.reap({"view": view}, EXIT_WAIT_S)["view"]
            events.close()
            presence.close()
            states.close()
            start_pub.close()
    shown = None if view_port is None else {"port": view_port, "exit": view_code}
    return _Driven(outcome, angles, wall, codes, shown)


def _summarise(
    plan: RunPlan, mode: str, record: RecordOptions | None, driven: _Driven
) -> UpOutcome:
    """The run's outcome: tracking over the samples seen, the loop's figures, the recording,
    and what failed it (faults, daemons' exit codes, fallbacks, `lab view`)."""
    outcome, angles = driven.outcome, driven.angles
    done = ~np.isnan(angles[:, 0])
    error = np.degrees(plan.reference.angle[done] - angles[done])
    run = summary(plan, mode, tracking(error, plan.dt) if done.any() else {}, driven.wall_s)
    loop = durations.loop(outcome.finished or {}, outcome.controller)
    if loop["samples"] is None:
        loop["samples"] = int(done.sum())
    recorded = {} if record is None else outcome.recorded.get(str(record.path), {})
    failed = outcome.faults or [
        f"{name} exited with {code}" for name, code in driven.codes.items() if code != 0
    ]
    failed = [*failed, *outcome.fallbacks]
    view = driven.view
    if view is not None and view["exit"] not in (0, -signal.SIGTERM):  # SIGTERM before it
        failed = [*failed, f"view exited with {view['exit']}"]  # took the signal over: ok
    return UpOutcome(
        run=run,
        record=None if record is None else str(record.path),
        segments=[]
        if record is None
        else recorded.get("segments") or ([] if record.triggers else [str(record.path)]),
        drops=recorded.get("drops", {}),
        loop=loop,
        daemons=driven.codes,
        placement=outcome.placement,
        restarts=outcome.restarts,
        faults=failed,
        estop=outcome.estop,
        view=view,
        degraded=degraded(mode, loop, outcome.watchdogs, plan.config.run),
        windows=recorded.get("windows") if record is not None and record.triggers else None,
    )


def _event(kind: msgs.EventKind) -> msgs.Event:
    return msgs.Event.of("up", kind, 0, time.time_ns())


def _spawn_view(hub: bus.BusConfig, port: int) -> subprocess.Popen[bytes]:
    """`lab view` of the run's rig, a client of this hub, on 127.0.0.1:``port``."""
    args = [sys.executable, "-m", "lab", "view", "--rig", hub.rig, "--port", str(port)]
    for endpoint in bus.watcher(hub).connect:  # a viewer: the relay, no credentials
        args += ["--connect", endpoint]
    return subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=sys.stderr)


def _wait_ready(
    presence: bus.Presence,
    events: bus.Fifo,
    outcome: _Outcome,
    expect: tuple[str, ...],
    children: dict[str, Any],
    elsewhere: supervise.Elsewhere,
    progress: bool,
) -> None:
    begun = time.monotonic()
    deadline, told = begun + READY_TIMEOUT_S, not progress
    all_alive = None  # since when the hub has seen every daemon's token
    while not set(expect) <= (ready := _ready(outcome, children)):  # each: warm, alive, linked
        if not told and time.monotonic() - begun > COMPILING_HINT_S:
            told = True
            waiting = ", ".join(sorted(set(expect) - ready))
            print(
                f"lab: compiling kernels, first run only (waiting for {waiting})", file=sys.stderr
            )
        _take_events(events, outcome, 0.1)
        if hung := supervise.rejoining(children):
            raise NotReady(f"zenoh hung in {', '.join(hung)} as it joined the run")
        supervise.check(children, outcome.faults, outcome.said, outcome.exits)
        elsewhere.check(outcome.said, outcome.faults)
        if outcome.faults:
            raise RunFailed("; ".join(outcome.faults))
        now = time.monotonic()
        alive = set(expect) <= presence.alive  # warm and alive, yet unlinked: no mesh formed
        all_alive = (all_alive or now) if alive else None
        linkless = all_alive is not None and now - all_alive > LINK_GRACE_S
        if now > deadline or linkless:
            missing = ", ".join(sorted(set(expect) - ready))
            seen = ", ".join(sorted(presence.alive)) or "none"
            raise NotReady(
                f"not ready after {now - begun:.0f} s: {missing} (alive at the hub: {seen};"
                " an alive daemon waits for a link to each of its peers)"
            )


def _ready(outcome: _Outcome, children: dict[str, subprocess.Popen[bytes]]) -> set[str]:
    """The daemons of the run that are ready: one started here only once that process says
    so (another of its name elsewhere, a second recorder, does not stand in for it)."""
    return {
        name
        for name, pids in outcome.ready.items()
        if name not in children or children[name].pid in pids
    }


def _take_events(events: bus.Fifo, outcome: _Outcome, timeout: float = 0) -> None:
    while (received := events.get(timeout)) is not None:
        timeout = 0
        try:
            event = msgs.decode(msgs.Event, received.payload)
        except msgs.MessageError:
            continue
        if event.kind in msgs.LAST_EVENTS:
            outcome.said.add(event.daemon)
        if event.kind == msgs.EventKind.READY:
            outcome.ready.setdefault(event.daemon, set()).add(event.detail.get("pid", -1))
            if "cpus" in event.detail:
                outcome.placement[event.daemon] = event.detail
        elif event.kind == msgs.EventKind.FINISHED and event.daemon == "device":
            outcome.finished = event.detail
        elif event.kind == msgs.EventKind.FINISHED and event.daemon == "controller":
            outcome.controller = event.detail
        elif event.kind == msgs.EventKind.RECORDED:
            outcome.recorded[str(event.detail.get("path"))] = event.detail
        elif event.kind == msgs.EventKind.WATCHDOG:
            outcome.watchdogs += 1
        elif event.kind == msgs.EventKind.ESTOPPED and outcome.estop is None:
            outcome.estop = {"sample": event.sample, **event.detail}
        elif event.kind == msgs.EventKind.FAULT:
            outcome.faults.append(f"{event.daemon}: {event.detail.get('error', 'fault')}")
        elif event.kind == msgs.EventKind.FALLBACK:
            d = event.detail
            outcome.fallbacks.append(
                f"controller {d.get('controller')} {d.get('reason')} at sample {event.sample}:"
                f" {d.get('fallback')} ran from then on"
            )


def _take_states(states: bus.Tap, angles: np.ndarray, bar: _Progress | None) -> None:
    """Note the angles of the states that came (after a pause of POLL_S while the run goes)."""
    if bar is not None:
        time.sleep(POLL_S)
    payloads = [r.payload for r in states.take()]
    try:
        table = msgs.decode_many(msgs.RigState, payloads)
    except msgs.MessageError:  # some payload is malformed: keep the others
        table = msgs.decode_many(msgs.RigState, [p for p in payloads if _is_state(p)])
    k = table["sample"].astype(np.int64)
    inside = (k >= 0) & (k < len(angles))
    angles[k[inside]] = table["angle"][inside]
    if bar is not None and inside.any():
        bar.update(int(k[inside].max()) + 1)


def _is_state(payload: bytes) -> bool:
    try:
        msgs.check(msgs.RigState, payload)
    except msgs.MessageError:
        return False
    return True


def _done(
    outcome: _Outcome, record: RecordOptions | None, children: dict[str, subprocess.Popen[bytes]]
) -> bool:
    if outcome.faults:
        return True
    finished = outcome.finished is not None and (
        record is None or str(record.path) in outcome.recorded
    )
    return finished or (
        bool(children) and all(child.poll() is not None for child in children.values())
    )


class _Progress:
    """A progress bar on stderr while the run goes (nothing when disabled)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._total, self._enabled = total, enabled
        self._progress: Any = None

    def __enter__(self) -> _Progress:
        if self._enabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                TextColumn("samples"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self._progress.start()
            self._task = self._progress.add_task("run", total=self._total)
        return self

    def update(self, completed: int) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=completed)

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()
