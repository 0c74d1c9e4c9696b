"""Views of a running lab (`lab echo`, `lab status`) and operators' commands (`lab switch`,
`lab stop`, `lab estop`).

Viewers hold no credentials: they open read-only sessions on the hub's viewer endpoints
(``bus.watcher``: ``[bus] viewers``) plus any ``--connect``, fed one way by the hub's relay,
so they can never write to the bus. Operators' commands write one event each: they join the
hub itself (``bus.joiner``: ``[bus] listen``) plus any ``--connect``, authenticated with the
rig's credentials (``[bus] credentials``); a host without them is refused every link, and no
confirmation comes.

Values are printed as on the wire: SI units (angles in rad), arrays as ``[boom, arm]``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

from lab import bus
from lab.config import load_section
from lab.core import messages as msgs
from lab.core.control import NAME
from lab.core.units import name_suffix
from lab.errors import BusError, ConfigError, LabError, MessageError
from lab.plugins import available

POLL_S = 0.2  # how often echo wakes while no sample arrives (Ctrl-C is handled either way)
SETTLE_S = 0.5  # status: at most this long for the daemons' links before the rate window
WINDOW_S = 1.0  # status: how long the topics' rates are measured over
ALIVE_TIMEOUT_S = 0.5  # status: the liveliness query's timeout
FIND_S = 3.0  # switch, stop, estop: how long to look for the daemon asked (its links form in ms)
RECORDER_S = 1.0  # how long an operator's command waits for the run's recorder to link
CONFIRM_S = 5.0  # switch, stop, estop: how long the daemon asked has to confirm
ACTIVE_WAIT_S = 0.2  # switch: how long to wait for a command showing the active controller


class ViewerError(LabError, ValueError):
    """A viewer was asked for something that cannot be shown (bad key, --csv of many topics)."""


class NoSample(LabError):
    """A viewer that waited for its first sample in vain."""

    exit_code = 1


class NotConfirmed(LabError):
    """No controller confirmed a switch."""

    exit_code = 1


def joining_bus(
    rig: str | None, connect: Iterable[str], config: Path | None = None, *, viewer: bool = False
) -> bus.BusConfig:
    """The configured bus (``config`` merged over the defaults) joining its hub: as an
    operator, or as a ``viewer`` on the hub's viewer endpoints; ``connect`` (the command
    line's), when given, replaces the endpoints it would join; ``rig`` replaces
    ``[bus] rig``."""
    base = load_section("bus", bus.BusConfig, config)
    if rig is not None:
        try:
            base = bus.with_rig(base, rig)
        except ValueError as exc:
            raise ConfigError(f"--rig: {exc}") from None
    joining = bus.watcher(base) if viewer else bus.joiner(base)
    connect = tuple(connect)
    if connect:
        joining = dataclasses.replace(joining, connect=())
    return bus.override(joining, connect=connect)


def resolve_key(text: str, rig: str) -> tuple[str, tuple[type[msgs.Message], ...]]:
    """The key expression ``text`` stands for and the message types it can match.

    A key not starting with ``lab/`` is a suffix under ``lab/<rig>/`` (``rig/state``,
    ``controller/*``, ``**``). ViewerError unless it is valid and matches some topic.
    """
    full = text if text.startswith(msgs.NAMESPACE + "/") else msgs.rig_key(rig, text)
    try:
        expr = bus.key_expr(full)
    except BusError as exc:
        raise ViewerError(f"key {text!r}: {exc}") from None
    for found in available().values():  # the telemetry of every controller found by name
        msgs.telemetry_of(found.cls)
    every = tuple(msgs.REGISTRY.values())
    types = tuple(c for c in every if bus.intersects(expr, f"{msgs.NAMESPACE}/*/{c.SUFFIX}"))
    if not types:
        known = ", ".join(c.SUFFIX for c in every)
        raise ViewerError(f"key {text!r} ({expr}) matches no topic; topics are {known}")
    return expr, types


def _text(value: Any) -> str:
    """One value of a line: floats to 7 significant digits, arrays as ``[a, b]``."""
    if isinstance(value, float):
        return f"{value:.7g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return json.dumps(value, separators=(",", ":"))
    if isinstance(value, str):
        plain = value.isprintable() and " " not in value and value != ""
        return value if plain else json.dumps(value)
    return str(value)


def line(key: str, msg: msgs.Message) -> str:
    """``key field=value ...``: every field but the stamp, named with its unit when it has
    one (``angle_rad=``, ``sim_time_s=``)."""
    fields = [f for f in dataclasses.fields(msg) if f.name != "stamp"]
    return " ".join([key, *(f"{_named(f)}={_text(getattr(msg, f.name))}" for f in fields)])


def _named(f: dataclasses.Field[Any]) -> str:
    """A field's name with its SI unit as the frames name them (``rad/s``: ``_rad_s``)."""
    unit = f.metadata.get("unit", "").split(",")[0].strip()
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9/]*", unit):
        return f.name
    return f"{f.name}_{name_suffix(unit)}"


def columns(cls: type[msgs.Message]) -> list[str]:
    """CSV header of ``cls``: ``key``, then each field flattened (``messages.leaf_names``)."""
    return ["key", *msgs.leaf_names(cls)]


def row(key: str, msg: msgs.Message) -> list[Any]:
    """CSV row of ``msg``, in the order of :func:`columns` (floats at full precision)."""
    values: list[Any] = [key]
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        if isinstance(value, tuple):
            values.extend(value)
        else:
            values.append(
                json.dumps(value, separators=(",", ":")) if isinstance(value, dict) else value
            )
    return values


def echo(
    cfg: bus.BusConfig,
    text: str,
    *,
    as_csv: bool = False,
    count: int | None = None,
    wait_s: float = math.inf,
    out: TextIO | None = None,
    err: TextIO | None = None,
) -> int:
    """Print every sample of key ``text`` (see :func:`resolve_key`); return how many.

    One line per sample, or CSV rows after a header (``as_csv``: one topic only). A sample
    that does not decode gives one line naming the problem (on ``err`` with CSV). Says on
    ``err`` at once what it waits for; NoSample if the first sample has not come within
    ``wait_s`` (s, from the start). Ends after ``count`` samples, on Ctrl-C, or when ``out``
    is closed (a pipe to ``head``). ``out`` and ``err`` default to sys.stdout and sys.stderr.
    """
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    expr, types = resolve_key(text, cfg.rig)
    if as_csv and len(types) > 1:
        names = ", ".join(c.SUFFIX for c in types)
        raise ViewerError(f"--csv needs one topic, and {expr} matches {names}")
    writer = csv.writer(out, lineterminator="\n") if as_csv else None
    shown = 0
    where = ", ".join(cfg.connect)
    bound = "" if math.isinf(wait_s) else f", up to {wait_s:g} s (--follow: as long as it takes)"
    err.write(f"lab: waiting for {expr} of rig {cfg.rig!r} at {where}{bound}\n")
    err.flush()
    deadline = time.monotonic() + wait_s
    try:
        if writer is not None:
            writer.writerow(columns(types[0]))
        with (
            bus.open_session(cfg, read_only=True, wait_s=wait_s) as session,
            bus.Fifo(session, expr) as fifo,
        ):
            while count is None or shown < count:
                received = fifo.get(POLL_S)
                if received is None:
                    if not shown and time.monotonic() > deadline:
                        raise NoSample(
                            f"no sample of {expr} within {wait_s:g} s: the hub at {where}"
                            f" answers, but not for rig {cfg.rig!r} or not now (lab status"
                            " shows the run; --follow waits as long as it takes)"
                        )
                    continue
                _show(received, writer, out, err)
                shown += 1
                if fifo.backlog == 0:
                    out.flush()
            out.flush()
    except KeyboardInterrupt:
        pass
    except BrokenPipeError:  # the reader went away: stop quietly, also at interpreter exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), out.fileno())
    return shown


def _show(received: bus.Received, writer: Any, out: TextIO, err: TextIO) -> None:
    try:
        _, cls = msgs.parse_key(received.key)
        msg = msgs.decode(cls, received.payload)
    except MessageError as exc:
        problem = f"{received.key} not decoded ({len(received.payload)} bytes): {exc}\n"
        (err if writer is not None else out).write(problem)
        return
    if writer is not None:
        writer.writerow(row(received.key, msg))
    else:
        out.write(line(received.key, msg) + "\n")


def status(cfg: bus.BusConfig, window_s: float = WINDOW_S) -> dict[str, Any]:
    """The daemons of ``cfg.rig`` alive, and each topic's rate over ``window_s`` of listening.

    Returns ``{"rig", "alive": [names], "window_s", "topics": {key: {"samples", "rate_hz",
    "gaps"}}, "malformed": {daemon: {key: {publisher: count}}}, "loop": {...} or None}``;
    ``gaps`` counts sample indices skipped within the window, ``malformed`` the payloads each
    daemon refused so far (from its latest ``malformed`` event in the window), ``loop`` the
    device's realtime loop so far (its latest ``progress`` event in the window: samples,
    late_commands, latency_p99_us).
    """
    events_key = msgs.key(msgs.Event, cfg.rig)
    malformed: dict[str, Any] = {}
    loop: dict[str, Any] = {}
    with (
        bus.open_session(cfg, read_only=True) as session,
        bus.Presence(session, cfg.rig) as presence,
        bus.Fifo(session, msgs.wildcard(cfg.rig)) as fifo,
    ):
        presence.wait_alive(msgs.DAEMONS, SETTLE_S)  # the links to each daemon form in this time
        start = time.time_ns()
        end = start + int(window_s * 1e9)
        samples: dict[str, int] = {}
        gaps: dict[str, int] = {}
        last: dict[str, int] = {}
        while (received := fifo.get(max((end - time.time_ns()) / 1e9, 0.0))) is not None:
            if received.received_ns >= end:  # arrival order: the rest came later still
                break
            if received.received_ns < start:
                continue
            k = received.key
            samples[k] = samples.get(k, 0) + 1
            if k == events_key:
                _note_event(received.payload, malformed, loop)
            if received.seq is not None:
                if k in last and received.seq > last[k] + 1:
                    gaps[k] = gaps.get(k, 0) + received.seq - last[k] - 1
                last[k] = max(received.seq, last.get(k, received.seq))
        alive = presence.alive | bus.alive(session, cfg.rig, ALIVE_TIMEOUT_S)
    return {
        "rig": cfg.rig,
        "alive": sorted(alive),
        "window_s": window_s,
        "topics": {
            k: {"samples": n, "rate_hz": n / window_s, "gaps": gaps.get(k, 0)}
            for k, n in sorted(samples.items())
        },
        "malformed": malformed,
        "loop": loop or None,
    }


def _note_event(payload: bytes, malformed: dict[str, Any], loop: dict[str, Any]) -> None:
    """Keep the counts of a ``malformed`` event, by the daemon that emitted it, and the
    device's latest ``progress``."""
    try:
        event = msgs.decode(msgs.Event, payload)
    except MessageError:
        return
    if event.kind == msgs.EventKind.MALFORMED:
        malformed[event.daemon] = event.detail
    elif event.kind == msgs.EventKind.PROGRESS and event.daemon == "device":
        loop.clear()
        loop.update(event.detail)


@contextlib.contextmanager
def _reaching(cfg: bus.BusConfig, daemon: str) -> Iterator[tuple[Any, bus.Fifo, bus.Publisher]]:
    """A writing session on ``cfg.rig`` once ``daemon`` is alive and hears events: the session,
    the events from then on and their publisher. NotConfirmed if ``daemon`` is not alive."""
    events_key = msgs.key(msgs.Event, cfg.rig)
    with (
        bus.open_session(cfg) as session,
        bus.Presence(session, cfg.rig) as presence,
        bus.Fifo(session, events_key) as events,
        bus.Publisher(session, events_key, bus.Flow.EVENT, "application/json") as publisher,
    ):
        if presence.wait_alive([daemon], FIND_S):
            raise NotConfirmed(
                f"no {daemon} of rig {cfg.rig!r} is alive (is a run going? see --rig, "
                "--connect; another host needs the rig's credentials: [bus] credentials)"
            )
        # the recorder's token too, if the run has one: seen, it is linked to this session
        # and has its events subscriber, so the operator's event is recorded
        presence.wait_alive(["recorder"], RECORDER_S)
        publisher.wait_matched(FIND_S)
        yield session, events, publisher


def _reply(
    events: bus.Fifo, timeout_s: float, confirms: Callable[[msgs.Event], str | None]
) -> str | None:
    """The first line ``confirms`` makes of an event within ``timeout_s``; None if none."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        received = events.get(left)
        if received is None:
            break
        try:
            event = msgs.decode(msgs.Event, received.payload)
        except MessageError:
            continue
        line = confirms(event)
        if line is not None:
            return line
    return None


def switch(cfg: bus.BusConfig, controller: str, timeout_s: float = CONFIRM_S) -> str:
    """Ask the controller of ``cfg.rig`` to switch to ``controller`` (any name its run knows).

    Looks for the controller (up to FIND_S), emits a ``switch`` event and waits up to
    ``timeout_s`` for the controller's ``switched`` event; returns the line that confirms it.
    NotConfirmed if no controller is alive, none confirms in time, or it refuses.
    """
    if not NAME.match(controller):
        raise ViewerError(f"controller {controller!r}: a name is lowercase letters, digits, _")
    name = controller

    def confirms(reply: msgs.Event) -> str | None:
        if reply.kind == msgs.EventKind.SWITCHED and reply.detail.get("controller") == name:
            return f"switched to {name} at sample {reply.sample}"
        if reply.kind == msgs.EventKind.SWITCH_REFUSED and reply.daemon == "controller":
            raise NotConfirmed(f"switch refused: {reply.detail.get('error', '')}")
        return None

    running = msgs.rig_key(cfg.rig, msgs.TELEMETRY + name)  # telemetry comes from the active one
    with (
        _reaching(cfg, "controller") as (session, events, publisher),
        bus.Latest(session, running) as telemetry,
    ):
        current = telemetry.get(ACTIVE_WAIT_S)
        if current is not None:
            return f"controller already {name} (sample {current.seq})"
        event = msgs.Event.of("switch", msgs.EventKind.SWITCH, 0, time.time_ns(), controller=name)
        publisher.put(msgs.encode(event))
        confirmed = _reply(events, timeout_s, confirms)
    if confirmed is None:
        raise NotConfirmed(f"no controller confirmed the switch to {name} within {timeout_s:g} s")
    return confirmed


def estop(cfg: bus.BusConfig, timeout_s: float = CONFIRM_S) -> str:
    """Stop the rig of ``cfg.rig`` now: emit an ``estop`` event, which the device latches for
    the rest of the run (0 V on both joints within one sample), and wait up to ``timeout_s``
    for its ``estopped`` event; return the line that confirms it. NotConfirmed if no device is
    alive or none confirms in time."""

    def confirms(reply: msgs.Event) -> str | None:
        if reply.kind == msgs.EventKind.ESTOPPED and reply.daemon == "device":
            return f"e-stop: both joints at 0 V from sample {reply.sample}"
        return None

    return _ask_device(
        cfg, msgs.EventKind.ESTOP, confirms, timeout_s, "no device confirmed the e-stop"
    )


def stop(cfg: bus.BusConfig, timeout_s: float = CONFIRM_S) -> str:
    """End the run of ``cfg.rig``: emit a ``stop`` event and wait up to ``timeout_s`` for the
    device to end its loop (its ``finished`` event, or ``stopped`` before the start); return
    the line that confirms it. NotConfirmed if no device is alive or none ends in time."""

    def confirms(reply: msgs.Event) -> str | None:
        if reply.daemon == "device" and reply.kind == msgs.EventKind.FINISHED:
            return f"the device stopped at sample {reply.sample}"
        if reply.daemon == "device" and reply.kind == msgs.EventKind.STOPPED:
            return "the device stopped before the run started"
        return None

    return _ask_device(
        cfg, msgs.EventKind.STOP, confirms, timeout_s, "the device did not confirm the stop"
    )


def _ask_device(
    cfg: bus.BusConfig,
    kind: msgs.EventKind,
    confirms: Callable[[msgs.Event], Any],
    timeout_s: float,
    unconfirmed: str,
    daemon: str = "device",
    **detail: Any,
) -> Any:
    """Emit an operator's event of ``kind`` (named after it, with ``detail``) to ``daemon``
    of ``cfg.rig`` and return what ``confirms`` makes of its reply; NotConfirmed with
    ``unconfirmed`` if none comes within ``timeout_s``."""
    with _reaching(cfg, daemon) as (_, events, publisher):
        event = msgs.Event.of(kind.value, kind, 0, time.time_ns(), **detail)
        publisher.put(msgs.encode(event))
        confirmed = _reply(events, timeout_s, confirms)
    if confirmed is None:
        raise NotConfirmed(f"{unconfirmed} within {timeout_s:g} s")
    return confirmed


class Refused(LabError):
    """The controller refused a set: nothing changed."""


def set_params(
    cfg: bus.BusConfig, tables: dict[str, dict[str, Any]], timeout_s: float = CONFIRM_S
) -> dict[str, Any]:
    """Ask the controller of ``cfg.rig`` to take ``tables`` ({controller or "": {parameter:
    value}}, "" the one that runs) at its next sample; return its ``params`` event's detail
    and sample (``changed``: old and new by controller). Refused (exit 2) with its reason if
    it refuses; NotConfirmed if no controller answers."""

    def confirms(reply: msgs.Event) -> dict[str, Any] | None:
        if reply.daemon != "controller":
            return None
        if reply.kind == msgs.EventKind.SET_REFUSED:
            raise Refused(f"set refused: {reply.detail.get('error', '')}")
        if reply.kind == msgs.EventKind.PARAMS and "changed" in reply.detail:
            return {"sample": reply.sample, **reply.detail}
        return None

    return _ask_device(
        cfg,
        msgs.EventKind.SET,
        confirms,
        timeout_s,
        "no controller confirmed the set",
        daemon="controller",
        tables=tables,
    )


def live_params(cfg: bus.BusConfig, timeout_s: float = CONFIRM_S) -> dict[str, Any]:
    """The live parameter values of every controller of ``cfg.rig``'s run, as the controller
    answers: ``active`` (the one that runs), ``values`` {controller: {parameter: value}} and
    ``sample`` (those stepped so far)."""

    def confirms(reply: msgs.Event) -> dict[str, Any] | None:
        answer = reply.daemon == "controller" and reply.kind == msgs.EventKind.PARAMS
        return (
            {"sample": reply.sample, **reply.detail}
            if answer and "values" in reply.detail
            else None
        )

    return _ask_device(
        cfg,
        msgs.EventKind.GET_PARAMS,
        confirms,
        timeout_s,
        "no controller answered",
        daemon="controller",
    )
