"""Every message on the bus, defined once.

Each type is a frozen dataclass whose fields carry their ROS type and SI unit (``wire``).
Everything else is derived from that one declaration: the key expression
``lab/<rig>/<SUFFIX>``, the payload codec, the MCAP schema and a numpy dtype.

CDR types have a fixed layout (``lab.core.codec``); :class:`Event` is JSON, described by a
JSON schema. Arrays are ``[boom, arm]`` tuples; :func:`decode` returns tuples of Python
numbers, so decoded messages compare with ``==``.

Bad bus input (wrong size, bad header, bad JSON, unknown key) raises :class:`MessageError`
with a one-line message naming the type, and nothing else.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, NamedTuple, Self, TypeVar

import numpy as np

from lab.core import JOINTS
from lab.core.codec import CDR_LE as CDR_LE
from lab.core.codec import (
    HEAD,
    STRUCTS,
    Cdr,
    Json,
    Payloads,
    Schema,
    Time,
    split,
    stamp_from_ns,
    wire,
)
from lab.core.codec import NS_PER_S as NS_PER_S
from lab.core.codec import stamp_to_ns as stamp_to_ns
from lab.core.control import Controller
from lab.errors import MessageError as MessageError

NAMESPACE = "lab"

Pair = tuple[float, float]
M = TypeVar("M", bound="Message")


@dataclass(frozen=True, slots=True)
class Message:
    """Fields every message starts with. ``SUFFIX`` is the key after ``lab/<rig>/``."""

    SUFFIX: ClassVar[str]
    NAME: ClassVar[str]
    ENCODING: ClassVar[str] = "cdr"

    stamp: Time = wire("builtin_interfaces/Time")
    sample: int = wire("uint64")


@dataclass(frozen=True, slots=True)
class RigState(Message):
    """Measured joint state of sample k, from the device."""

    SUFFIX: ClassVar[str] = "rig/state"
    NAME: ClassVar[str] = "RigState"

    sim_time: float = wire("float64", "s")
    angle: Pair = wire("float64[2]", "rad, encoder-measured")
    counts: tuple[int, int] = wire("int32[2]", "encoder counts")


@dataclass(frozen=True, slots=True)
class RigTruth(Message):
    """Simulator ground truth of sample k, before the step, from the device."""

    SUFFIX: ClassVar[str] = "rig/truth"
    NAME: ClassVar[str] = "RigTruth"

    angle: Pair = wire("float64[2]", "rad")
    rate: Pair = wire("float64[2]", "rad/s")
    stroke: Pair = wire("float64[2]", "m")
    pressure_a: Pair = wire("float64[2]", "Pa")
    pressure_b: Pair = wire("float64[2]", "Pa")
    motor_speed: Pair = wire("float64[2]", "rad/s")
    current: Pair = wire("float64[2]", "A")
    voltage: Pair = wire("float64[2]", "V")

    @classmethod
    def from_truth(cls, stamp: Time, sample: int, truth: np.ndarray) -> Self:
        """The message of the simulator's truth vector (``rig.truth``: float64[NTRUTH])."""
        return cls(stamp, sample, **_pick(TRUTH_VALUES, np.asarray(truth)))


@dataclass(frozen=True, slots=True)
class Reference(Message):
    """Reference of sample k, from the trajectory daemon."""

    SUFFIX: ClassVar[str] = "trajectory/reference"
    NAME: ClassVar[str] = "Reference"

    angle: Pair = wire("float64[2]", "rad")
    rate: Pair = wire("float64[2]", "rad/s")
    x: float = wire("float64", "m, end effector")
    y: float = wire("float64", "m, end effector")


@dataclass(frozen=True, slots=True)
class Command(Message):
    """PWM command of sample k, from the controller."""

    SUFFIX: ClassVar[str] = "controller/command"
    NAME: ClassVar[str] = "Command"

    duty: Pair = wire("float64[2]", "-1..1")


TELEMETRY = "controller/telemetry/"
"""The suffix of every controller's telemetry topic, before the controller's name."""


@functools.cache
def telemetry_type(controller: str, terms: tuple[tuple[str, str], ...]) -> type[Message]:
    """The telemetry message of a controller: ``lab/<rig>/controller/telemetry/<controller>``
    with the error of sample k (reference minus encoder, rad), then a [boom, arm] field per
    declared term ``(name, unit)``, in their order. Registered, so its key parses."""
    cls = dataclasses.make_dataclass(
        "Telemetry" + "".join(w.capitalize() for w in controller.split("_")),
        [("error", Pair, wire("float64[2]", "rad, reference - encoder"))]
        + [(name, Pair, wire("float64[2]", unit)) for name, unit in terms],
        bases=(Message,),
        frozen=True,
        slots=True,
        namespace={"__doc__": f"Telemetry of controller {controller} for sample k."},
    )
    cls.SUFFIX, cls.NAME, cls.__module__ = TELEMETRY + controller, cls.__name__, __name__
    register(cls)
    return cls


def telemetry_of(controller: type[Controller] | Controller) -> type[Message]:
    """The :func:`telemetry_type` of a controller (class or instance), by its declaration."""
    return telemetry_type(controller.name, tuple((t.name, t.unit) for t in controller.telemetry))


def telemetry_values(error_rad: np.ndarray, terms: np.ndarray) -> np.ndarray:
    """The body of a telemetry message, for :func:`encode_values`: the error [boom, arm]
    (rad), then each term's [boom, arm] (``terms``: a controller's, shape (2, n))."""
    return np.concatenate([np.asarray(error_rad, dtype=np.float64), np.asarray(terms).T.ravel()])


def learn(topic: str, schema: bytes) -> type[Message] | None:
    """The telemetry type of a recorded ``topic`` from its ros2msg ``schema`` text (as
    :func:`telemetry_type` wrote it), registered; None for any other topic or text."""
    ns, _, rest = str(topic).partition("/")
    suffix = rest.partition("/")[2]
    if ns != NAMESPACE or not suffix.startswith(TELEMETRY) or suffix in REGISTRY:
        return REGISTRY.get(suffix) if ns == NAMESPACE else None
    name = suffix[len(TELEMETRY) :]
    fields = []
    for line in schema.decode("utf-8", "replace").splitlines():
        if line.startswith("="):
            break
        decl, _, unit = line.partition("#")
        parts = decl.split()
        if len(parts) == 2 and parts[0] == "float64[2]":
            fields.append((parts[1], unit.strip()))
    if not name.isidentifier() or not fields or fields[0][0] != "error":
        return None
    try:
        return telemetry_type(name, tuple(fields[1:]))
    except (TypeError, ValueError):  # a name a dataclass cannot hold: not ours
        return None


class EventKind(enum.StrEnum):
    """What an :class:`Event` reports; on the wire, its string value."""

    READY = "ready"  # a daemon sees its peers and waits for the start
    START = "start"  # the run begins (from lab up)
    STOP = "stop"  # the run is to end now (Ctrl-C, anyone)
    FINISHED = "finished"  # the device ran its last sample; detail: loop statistics
    RECORDED = "recorded"  # the recorder closed its file; detail: path, drops, counts
    RECOVERED = "recovered"  # the recorder repaired an unfinished recording; detail: path
    SNAPSHOT = "snapshot"  # the recorder answered lab snapshot; sample: the newest it held;
    # detail: first, samples, bytes
    FAULT = "fault"  # a daemon failed; detail: error
    STOPPED = "stopped"  # a daemon ended on a stop
    EXITED = "exited"  # a daemon ended after its work
    WATCHDOG = "watchdog"  # the device zeroed the PWM after silence; detail: silent_ms
    WATCHDOG_CLEARED = "watchdog_cleared"  # commands came back
    LIMIT = "limit"  # the device zeroed a duty pressing into a soft limit; detail: joint,
    # angle_rad (encoder), limit_rad, duty (asked)
    ESTOP = "estop"  # stop the rig now, for the rest of the run (lab estop, anyone)
    ESTOPPED = "estopped"  # the device's PWM is zero from this sample on; detail: by
    SWITCH = "switch"  # a request to change the controller; detail: controller
    SWITCHED = "switched"  # the controller changed; detail: controller
    SWITCH_REFUSED = "switch_refused"  # a switch request named no controller; detail: error
    SET = "set"  # a request for parameter values; detail: tables {controller or "": {name: value}}
    PARAMS = "params"  # values taken at this sample; detail: changed {controller: {name: {old,
    # new}}}, or (the answer to get_params) values {controller: {name: value}}, active
    SET_REFUSED = "set_refused"  # a set the controller could not take; detail: error
    GET_PARAMS = "get_params"  # a request for the live parameter values
    FALLBACK = "fallback"  # the controller failed, the fallback runs from this sample on;
    # detail: controller, reason, fallback
    MALFORMED = "malformed"  # payloads a daemon refused; detail: {topic: {publisher: count}}
    PROGRESS = "progress"  # realtime, every 0.5 s: the device's loop so far; detail: samples,
    # late_commands, latency_p99_us (state->command, rounded up to 10 us; None before any)


LAST_EVENTS = frozenset({EventKind.EXITED, EventKind.STOPPED, EventKind.FAULT})
"""The kinds of a daemon's last event: after it, that daemon publishes nothing more."""


@dataclass(frozen=True, slots=True)
class Event(Message):
    """Something happened in a daemon: ready, finished, switched, watchdog, fault..."""

    SUFFIX: ClassVar[str] = "events"
    NAME: ClassVar[str] = "Event"
    ENCODING: ClassVar[str] = "json"

    daemon: str = wire("string")
    kind: str = wire("string", ", ".join(EventKind))
    detail: dict[str, Any] = wire("object")

    @classmethod
    def of(cls, daemon: str, kind: EventKind, sample: int, time_ns: int, **detail: Any) -> Self:
        """The event ``kind`` of ``daemon`` about ``sample``, stamped ``time_ns`` (ns, epoch)."""
        return cls(stamp_from_ns(time_ns), sample, daemon, str(kind), detail)


class Notice(NamedTuple):
    """An event as pure code reports it; the daemon that emits it adds its name and the time."""

    kind: EventKind
    sample: int = 0
    detail: Mapping[str, Any] = MappingProxyType({})


DAEMONS = ("device", "controller", "trajectory", "recorder")
"""The daemons of a run, as they name themselves in ``Event.daemon`` and liveliness."""

TYPES: tuple[type[Message], ...] = (RigState, RigTruth, Reference, Command, Event)
"""The types of fixed topics; each controller adds its own :func:`telemetry_type`."""
REGISTRY: dict[str, type[Message]] = {}
"""Every known type by its suffix: ``TYPES`` and the telemetry types made so far."""

TRUTH_VALUES: Mapping[str, slice] = MappingProxyType(
    {f.name: slice(2 * i, 2 * i + 2) for i, f in enumerate(dataclasses.fields(RigTruth)[2:])}
)
"""Each field of :class:`RigTruth` and its [boom, arm] in the simulator's truth vector: the
fields' order is the vector's."""


def _pick(where: Mapping[str, int | slice], values: np.ndarray) -> dict[str, tuple[Any, ...]]:
    """Field values taken from the last axis of ``values`` at ``where``, flattened."""
    return {name: tuple(values[..., at].ravel().tolist()) for name, at in where.items()}


_CODECS: dict[type[Message], Cdr | Json] = {}


def register(cls: type[Message]) -> None:
    """Make ``cls`` known: its key parses, its payloads encode and decode."""
    _CODECS[cls] = Json(cls) if cls.ENCODING == "json" else Cdr(cls)
    REGISTRY[cls.SUFFIX] = cls


for _cls in TYPES:
    register(_cls)


# ---- public interface -------------------------------------------------------------------


def encode(msg: Message) -> bytes:
    """The wire payload of ``msg`` (CDR or JSON, by its type)."""
    return _CODECS[type(msg)].encode(msg)


def encode_values(cls: type[Message], stamp: Time, sample: int, values: Any) -> bytes:
    """The payload of ``cls`` whose fields after stamp and sample are ``values``, flattened in
    field order (a :class:`RigTruth`'s is the truth vector, a telemetry's
    :func:`telemetry_values`), as :func:`encode` would give it; MessageError if they do not fit."""
    codec = _CODECS[cls]
    if not isinstance(codec, Cdr):
        raise MessageError(f"{cls.NAME}: JSON has no fixed layout")
    return codec.pack(stamp, sample, values)


def decode(cls: type[M], payload: bytes) -> M:
    """The message of type ``cls`` in ``payload``; MessageError if it is malformed."""
    return _CODECS[cls].decode(payload)  # type: ignore[return-value]


def check(cls: type[Message], payload: bytes) -> None:
    """Raise MessageError unless ``payload`` is well formed for ``cls``.

    Cheap for CDR types (size and header only); JSON types are parsed.
    """
    _CODECS[cls].check(payload)


def header(cls: type[Message], payload: bytes) -> tuple[Time, int]:
    """``(stamp, sample)`` of a payload without decoding the rest; MessageError if malformed."""
    codec = _CODECS[cls]
    if isinstance(codec, Json):
        msg = codec.decode(payload)
        return msg.stamp, msg.sample
    codec.check(payload)
    _, sec, nanosec, sample = HEAD.unpack_from(payload)
    return Time(sec, nanosec), sample


def decode_many(cls: type[Message], payloads: Payloads) -> np.ndarray:
    """Decode many CDR payloads at once into a structured array of ``dtype(cls)``.

    ``payloads`` is one buffer of concatenated payloads (bytes-like or a uint8 array) or an
    iterable of single payloads. A buffer is viewed, not copied (the result is then read-only).
    """
    return _CODECS[cls].decode_many(payloads)


def dtype(cls: type[Message]) -> np.dtype:
    """Numpy structured dtype of one CDR payload of ``cls`` (the header is padding)."""
    codec = _CODECS[cls]
    if isinstance(codec, Json):
        raise MessageError(f"{cls.NAME}: JSON has no fixed layout, hence no dtype")
    return codec.dtype


def schema(cls: type[Message]) -> Schema:
    """MCAP schema and message encoding of ``cls``."""
    return _CODECS[cls].schema


def leaf_names(cls: type[Message]) -> list[str]:
    """A name per scalar of ``cls``, in wire order: ``stamp_sec``, ``stamp_nanosec``, ``sample``,
    ``angle_boom``, ``angle_arm``, ``weights_boom_1`` .. ``weights_arm_3``: the one flattening
    that CSV rows and per-topic frames share.
    """
    names = []
    for f in dataclasses.fields(cls):
        ros, count = split(f.metadata["ros"])
        if ros in STRUCTS:
            names += [f"{f.name}_{member}" for member, _ in STRUCTS[ros][1]]
        elif count == len(JOINTS):
            names += [f"{f.name}_{joint}" for joint in JOINTS]
        elif count:
            per = count // len(JOINTS)
            names += [f"{f.name}_{joint}_{i + 1}" for joint in JOINTS for i in range(per)]
        else:
            names.append(f.name)
    return names


def _check_rig(rig: str) -> None:
    if not rig or any(c in rig for c in "/*$?#"):
        raise MessageError(f"rig name {rig!r} must be non-empty, without / * $ ? #")


def rig_key(rig: str, suffix: str) -> str:
    """Key expression ``lab/<rig>/<suffix>``: every key of lab is one of these."""
    _check_rig(rig)
    return f"{NAMESPACE}/{rig}/{suffix}"


def key(cls: type[Message], rig: str) -> str:
    """Key expression of ``cls`` on ``rig``: ``rig_key(rig, cls.SUFFIX)``."""
    return rig_key(rig, cls.SUFFIX)


LOOP = "@loop"
"""The chunk of the loop's own link: ``lab/<rig>/@loop/<SUFFIX>`` carries each state and
command the moment it is made, from device to controller and back, and nothing else."""


def loop_key(cls: type[Message], rig: str) -> str:
    """Key of the loop's link for ``cls`` on ``rig``: ``lab/<rig>/@loop/<SUFFIX>``.

    A zenoh chunk that starts with ``@`` is verbatim: no wildcard matches it, so the
    recorder's, the relay's or a viewer's ``lab/<rig>/**`` adds no subscriber to the loop's
    path. They take the same samples in blocks on :func:`key` (``lab.bus.Publisher``)."""
    return rig_key(rig, f"{LOOP}/{cls.SUFFIX}")


def wildcard(rig: str) -> str:
    """Key expression matching every topic of ``rig``: ``lab/<rig>/**``."""
    return rig_key(rig, "**")


def parse_key(key_expr: str) -> tuple[str, type[Message]]:
    """``(rig, message type)`` of a received key; MessageError if it is not one of ours."""
    ns, _, rest = str(key_expr).partition("/")
    rig, _, suffix = rest.partition("/")
    if ns != NAMESPACE or not rig or any(c in rig for c in "*$?#"):
        raise MessageError(f"key {key_expr!r} is not {NAMESPACE}/<rig>/<topic>")
    cls = REGISTRY.get(suffix)
    if cls is None:
        raise MessageError(f"key {key_expr!r}: unknown topic {suffix!r}")
    return rig, cls
