"""What every daemon shares: its run, session, events, presence, and the start/stop handshake.

The handshake of a run (all of it on ``lab/<rig>/events`` and liveliness, so it is recorded):

1. each daemon declares its subscribers, then its token ``lab/<rig>/alive/<name>``;
2. it waits until it sees the tokens of every daemon of the run (``--expect``): tokens are
   not forwarded between peers, so seeing one means a direct link to that peer carrying its
   subscriptions; then it emits ``ready``;
3. ``lab up`` (or whoever drives the run) emits ``start`` once every daemon is ready;
4. the device emits ``finished`` after its last sample, with its loop statistics; anyone may
   emit ``stop`` (Ctrl-C); SIGTERM and SIGINT stop a daemon too. SIGINT only if it was not
   ignored when the daemon started (a background job of a shell without job control): then
   Ctrl-C leaves the whole run alone, `lab up` included, as it leaves any such process.

Payloads a daemon cannot decode move nothing; :meth:`Daemon.refuse` counts them per topic
and publisher (the zenoh id of the session that put them). While any are counted the daemon
emits them as a ``malformed`` event every ``MALFORMED_EVERY_S`` (what ``lab status`` shows),
and its ``finished`` event carries them (so the recording does).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import FrameType, TracebackType
from typing import Any, NoReturn, Self

import numba.core.event

from lab import bus
from lab.core import messages as msgs
from lab.errors import BusError, LabError
from lab.runplan import RunPlan
from lab.runtime import placement

COMMAND_LINE_ENV = "LAB_COMMAND_LINE"  # the command that started the run, for the recording
GO = b"go\n"  # the line on a standby recorder's stdin that makes it the recorder
RUN_ID_ENV = "LAB_RUN_ID"  # the run's id, one for every daemon (and segment) of a lab up
READY_TIMEOUT_S = 120.0  # a cold numba cache takes tens of seconds to compile on 2 cores
MALFORMED_EVERY_S = 0.5  # how often a daemon that refused payloads says how many
WAITED_LONG_S = 10.0  # stopped after waiting this long for its peers, a daemon says for whom
JOIN_S = 20.0  # a zenoh call that joins the run (open, declare) and has not returned: it hung
REJOIN_EXIT = 75  # the exit code of a daemon whose zenoh hung as it joined (EX_TEMPFAIL)


def schemas() -> dict[str, Any]:
    """What every daemon answers on ``lab/<rig>/schema/**``, so a viewer can decode without
    lab: every type known here (a run's plan makes its controllers' telemetry types)."""
    return {suffix: msgs.schema(cls) for suffix, cls in msgs.REGISTRY.items()}


class Stopped(LabError):
    """The run was stopped (stop event, SIGTERM or SIGINT) before it finished."""


@dataclass(frozen=True, slots=True)
class Run:
    """A daemon's view of the run: the plan, where to meet, and who takes part."""

    plan: RunPlan
    bus: bus.BusConfig
    mode: str  # "lockstep" or "realtime"
    expect: tuple[str, ...]  # the daemons of this run


class _Compiles(numba.core.event.Listener):
    """Counts the kernels numba compiles in this process (a first call without its cache)."""

    def __init__(self) -> None:
        self.count = 0

    def on_start(self, event: numba.core.event.Event) -> None:
        self.count += 1

    def on_end(self, event: numba.core.event.Event) -> None:
        pass


class Daemon:
    """A daemon's zenoh session with its event channel; use as a context manager.

    Its ``exited`` (or ``stopped``) event says how many kernels compiled after ``ready``:
    a daemon warms every kernel it calls before it is ready, so that is 0.
    """

    def __init__(self, name: str, run: Run, placed: dict[str, Any] | None = None) -> None:
        self.name = name
        self.placed = placed or {}  # where it runs (lab.runtime.placement), told in ``ready``
        self.run = run
        self.rig = run.bus.rig
        self.stop = threading.Event()
        self.handlers: dict[str, Callable[[msgs.Event], None]] = {}
        with joining(f"lab {name}: its zenoh session did not open"):
            self.session = bus.open_session(run.bus)
            self._events = bus.Fifo(self.session, msgs.key(msgs.Event, self.rig))
            self._event_pub = bus.Publisher(
                self.session, msgs.key(msgs.Event, self.rig), bus.Flow.EVENT, "application/json"
            )
            self._presence = bus.Presence(self.session, self.rig)
            self._schemas = bus.serve_schemas(self.session, self.rig, schemas())
        self._started = threading.Event()
        self._token: Any = None
        self._previous: dict[int, Any] = {}
        self._compiles = _Compiles()
        self._compiled_at_ready: int | None = None
        self.malformed: dict[str, dict[str, int]] = {}  # topic: publisher: payloads refused
        self._malformed_told = 0.0  # time.monotonic() of the last malformed event

    def __enter__(self) -> Self:
        numba.core.event.register("numba:compile", self._compiles)
        for sig in (signal.SIGTERM, signal.SIGINT):
            if sig == signal.SIGTERM or signal.getsignal(sig) is not signal.SIG_IGN:
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        numba.core.event.unregister("numba:compile", self._compiles)
        self._presence.close()
        self._schemas.undeclare()
        self._events.close()
        self._event_pub.close()
        self.session.close()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.stop.set()

    def publisher(
        self, cls: type[msgs.Message], flow: bus.Flow, block: int = 1, *, loop: bool = False
    ) -> bus.Publisher:
        """A publisher of ``cls`` on this rig, ``block`` samples a message; with ``loop``,
        each sample also at once on the loop's link (``msgs.loop_key``)."""
        encoding = "application/json" if cls.ENCODING == "json" else "application/cdr"
        link = msgs.loop_key(cls, self.rig) if loop else None
        return bus.Publisher(self.session, msgs.key(cls, self.rig), flow, encoding, block, link)

    def emit(self, kind: msgs.EventKind, sample: int = 0, **detail: Any) -> None:
        """Publish an event of this daemon, stamped now."""
        event = msgs.Event.of(self.name, kind, sample, time.time_ns(), **detail)
        self._event_pub.put(msgs.encode(event))

    def report(self, *notices: msgs.Notice | None) -> None:
        """Emit the events pure code reported (None: nothing to report); a ``finished``
        event carries the payloads refused, if any."""
        for notice in notices:
            if notice is not None:
                extra = {}
                if notice.kind == msgs.EventKind.FINISHED and self.malformed:
                    extra = {"malformed": self.malformed}
                self.emit(notice.kind, notice.sample, **notice.detail, **extra)

    def refuse(self, received: bus.Received) -> None:
        """Count a payload that did not decode, by topic and publisher."""
        by_publisher = self.malformed.setdefault(received.key, {})
        by_publisher[received.publisher] = by_publisher.get(received.publisher, 0) + 1

    def poll_events(self, timeout: float | None = 0) -> None:
        """Handle the events that arrived (waiting up to ``timeout`` s for the first one)."""
        # a loop asks every sample, mostly with nothing queued: then no (costlier) empty get
        while (timeout != 0 or self._events.backlog) and (
            received := self._events.get(timeout)
        ) is not None:
            timeout = 0
            try:
                event = msgs.decode(msgs.Event, received.payload)
            except msgs.MessageError:
                self.refuse(received)  # malformed input on the bus is not ours to act on
                continue
            if event.kind == msgs.EventKind.STOP:
                self.stop.set()
            elif event.kind == msgs.EventKind.START:
                self._started.set()
            handler = self.handlers.get(event.kind)
            if handler is not None:
                handler(event)
        if self.malformed and time.monotonic() - self._malformed_told >= MALFORMED_EVERY_S:
            self._malformed_told = time.monotonic()
            self.emit(msgs.EventKind.MALFORMED, **self.malformed)

    def ready(self) -> None:
        """Announce this daemon, wait for its peers, emit ``ready``; raise Stopped or BusError."""
        self._compiled_at_ready = self._compiles.count
        with joining(f"lab {self.name}: its liveliness token was not declared"):
            self._token = bus.declare_alive(self.session, self.rig, self.name)
        begun = time.monotonic()
        deadline = begun + READY_TIMEOUT_S
        while missing := self._presence.wait_alive(self.run.expect, 0.1):
            try:
                self.check_stop()
            except Stopped:  # after a long wait, lab up gave up: say what this daemon lacked
                if time.monotonic() - begun > WAITED_LONG_S:
                    lacked = ", ".join(sorted(missing))
                    print(
                        f"lab {self.name}: stopped before ready, no sign of {lacked}",
                        file=sys.stderr,
                    )
                raise
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(self._presence.wait_alive(self.run.expect, 0)))
                raise BusError(
                    f"{self.name}: no sign of {missing} after {READY_TIMEOUT_S:.0f} s "
                    "(on another host? it needs the rig's credentials: [bus] credentials)"
                )
        self.emit(msgs.EventKind.READY, pid=os.getpid(), **self.placed)

    @property
    def compiled_after_ready(self) -> int | None:
        """Kernels compiled since ``ready`` (None before it)."""
        at = self._compiled_at_ready
        return None if at is None else self._compiles.count - at

    def wait_start(self) -> None:
        """Block until the run's ``start`` event (or raise Stopped)."""
        while not self._started.is_set():
            self.poll_events(0.1)
            self.check_stop()

    def check_stop(self) -> None:
        """Handle pending events; raise Stopped if the run was stopped."""
        self.poll_events()
        if self.stop.is_set():
            raise Stopped(f"{self.name}: stopped")


@contextlib.contextmanager
def joining(
    stuck: str, seconds: float = JOIN_S, on_stuck: Callable[[str], object] | None = None
) -> Iterator[None]:
    """Run the block, zenoh calls that join the run; if it has not ended after ``seconds``,
    ``on_stuck`` gets the line that says so (``stuck`` within ``seconds``) from another
    thread. By default it prints the line and ends the process with REJOIN_EXIT, on which
    ``lab up`` starts the run's daemons again: a blocking zenoh call, rarely, never returns
    when several sessions join at once (BENCHMARKS.md)."""
    line = f"{stuck} within {seconds:g} s (zenoh hung); exiting to be started again"
    timer = threading.Timer(seconds, on_stuck or _rejoin, (line,))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def _rejoin(line: str) -> None:
    print(line, file=sys.stderr)
    leave(REJOIN_EXIT)


def leave(code: int) -> NoReturn:
    """End this daemon's process with ``code`` once ``serve`` returned: its session and files
    are closed, so stdout and stderr are flushed and the interpreter's teardown (numba's
    LLVM finalizers, about 0.4 s) skipped, and ``lab up`` reaps it at once."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def serve(name: str, run: Run, body: Callable[[Daemon], None]) -> int:
    """Run a daemon's body in its session; map the outcome to an exit code and an event."""
    placed = placement.place(name, run.plan.config.run, placement.allowed())  # before zenoh
    try:
        with Daemon(name, run, placed) as daemon:
            try:
                body(daemon)
            except Stopped:
                ended = msgs.EventKind.STOPPED
            except LabError as exc:
                daemon.emit(msgs.EventKind.FAULT, error=str(exc))
                raise
            else:
                ended = msgs.EventKind.EXITED
            daemon.emit(ended, compiled_after_ready=daemon.compiled_after_ready)
            return 0
    except LabError as exc:
        print(f"lab {name}: {exc}", file=sys.stderr, flush=True)
        return 1
