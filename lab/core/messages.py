"""Every message on the bus, defined once.

Each type is a frozen dataclass whose fields carry their ROS type and SI unit (``wire``).
Everything else is derived from that one declaration: the key expression
``lab/<rig>/<SUFFIX>``, the payload codec, the MCAP schema and a numpy dtype.

CDR types use little-endian XCDR1 with a fixed layout: the 4-byte encapsulation header
``00 01 00 00``, then each field aligned to its element size counted from the end of the
header, ``builtin_interfaces/Time stamp`` first, then ``uint64 sample``; no end padding.
:class:`Event` is JSON, described by a JSON schema. Arrays are ``[boom, arm]`` tuples;
:func:`decode` returns tuples of Python numbers, so decoded messages compare with ``==``.

Bad bus input (wrong size, bad header, bad JSON, unknown key) raises :class:`MessageError`
with a one-line message naming the type, and nothing else.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, NamedTuple, Self, TypeVar

import numpy as np

from lab.core import JOINTS
from lab.core import controllers as ctl
from lab.errors import MessageError

NAMESPACE = "lab"
NS_PER_S = 1_000_000_000
CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: representation CDR_LE, options 0

Pair = tuple[float, float]
Payloads = bytes | bytearray | memoryview | np.ndarray | Iterable[bytes]  # for decode_many
M = TypeVar("M", bound="Message")


class Time(NamedTuple):
    """``builtin_interfaces/Time``: seconds and nanoseconds (0..1e9) since the epoch."""

    sec: int
    nanosec: int


def stamp_from_ns(ns: int) -> Time:
    """Split integer nanoseconds into a :class:`Time` (nanosec always in [0, 1e9))."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec, nanosec)


def stamp_to_ns(stamp: tuple[int, int]) -> int:
    """Integer nanoseconds of a ``(sec, nanosec)`` stamp: the inverse of :func:`stamp_from_ns`."""
    return stamp[0] * NS_PER_S + stamp[1]


def wire(ros: str, unit: str = "") -> Any:
    """Declare a message field by its ROS type (``"float64[2]"``) and SI unit (``"rad"``)."""
    return dataclasses.field(metadata={"ros": ros, "unit": unit})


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
    controller: int = wire("uint8", "0 pid, 1 fpid, 2 fn")


@dataclass(frozen=True, slots=True)
class Telemetry(Message):
    """Controller terms of sample k, from the controller."""

    SUFFIX: ClassVar[str] = "controller/telemetry"
    NAME: ClassVar[str] = "Telemetry"

    controller: int = wire("uint8", "0 pid, 1 fpid, 2 fn")
    error: Pair = wire("float64[2]", "rad")
    p: Pair = wire("float64[2]", "V, proportional part")
    i: Pair = wire("float64[2]", "V, integral part")
    d: Pair = wire("float64[2]", "V, derivative part")
    fuzzy: Pair = wire("float64[2]", "normalised fuzzy output")
    weights: tuple[float, ...] = wire("float64[6]", "NN weights w1..w3 boom, then arm")
    voltage: Pair = wire("float64[2]", "V, command before PWM")

    @classmethod
    def from_terms(cls, stamp: Time, sample: int, kind: int, terms: np.ndarray) -> Self:
        """The message of a controller's terms (``Controller.terms``: shape (2, NTERMS))."""
        return cls(stamp, sample, int(kind), **_pick(TELEMETRY_TERMS, np.asarray(terms)))


class EventKind(enum.StrEnum):
    """What an :class:`Event` reports; on the wire, its string value."""

    READY = "ready"  # a daemon sees its peers and waits for the start
    START = "start"  # the run begins (from lab up)
    STOP = "stop"  # the run is to end now (Ctrl-C, anyone)
    FINISHED = "finished"  # the device ran its last sample; detail: loop statistics
    RECORDED = "recorded"  # the recorder closed its file; detail: path, drops, counts
    RECOVERED = "recovered"  # the recorder repaired an unfinished recording; detail: path
    FAULT = "fault"  # a daemon failed; detail: error
    STOPPED = "stopped"  # a daemon ended on a stop
    EXITED = "exited"  # a daemon ended after its work
    WATCHDOG = "watchdog"  # the device zeroed the PWM after silence; detail: silent_ms
    WATCHDOG_CLEARED = "watchdog_cleared"  # commands came back
    SWITCH = "switch"  # a request to change the controller; detail: controller
    SWITCHED = "switched"  # the controller changed; detail: controller
    SWITCH_REFUSED = "switch_refused"  # a switch request named no controller; detail: error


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

TYPES: tuple[type[Message], ...] = (RigState, RigTruth, Reference, Command, Telemetry, Event)
REGISTRY: Mapping[str, type[Message]] = MappingProxyType({c.SUFFIX: c for c in TYPES})

TRUTH_VALUES: Mapping[str, slice] = MappingProxyType(
    {f.name: slice(2 * i, 2 * i + 2) for i, f in enumerate(dataclasses.fields(RigTruth)[2:])}
)
"""Each field of :class:`RigTruth` and its [boom, arm] in the simulator's truth vector: the
fields' order is the vector's."""

TELEMETRY_TERMS: Mapping[str, int | slice] = MappingProxyType(
    {
        "error": ctl.T_ERR,
        "p": ctl.T_P,
        "i": ctl.T_I,
        "d": ctl.T_D,
        "fuzzy": ctl.T_FUZZY,
        "weights": slice(ctl.T_W, ctl.T_W + 3),
        "voltage": ctl.T_VOLT,
    }
)
"""Each array field of :class:`Telemetry` and its index in the last axis of the controller
terms (per joint); the weights take three, boom's then arm's on the wire."""


def _pick(where: Mapping[str, int | slice], values: np.ndarray) -> dict[str, tuple[Any, ...]]:
    """Field values taken from the last axis of ``values`` at ``where``, flattened."""
    return {name: tuple(values[..., at].ravel().tolist()) for name, at in where.items()}


@dataclass(frozen=True, slots=True)
class Schema:
    """What MCAP needs to describe a channel of one message type."""

    name: str  # lab_msgs/msg/<NAME>
    encoding: str  # schema encoding: ros2msg | jsonschema
    data: bytes  # schema text
    message_encoding: str  # cdr | json


# ---- CDR --------------------------------------------------------------------------------

_TIME = "builtin_interfaces/Time"
_PRIMITIVES = {"uint8": "B", "int32": "i", "uint32": "I", "uint64": "Q", "float64": "d"}
_STRUCTS = {_TIME: (Time._make, (("sec", "int32"), ("nanosec", "uint32")))}
_RULE = "=" * 80


def _split(ros: str) -> tuple[str, int]:
    """``"float64[2]"`` -> ``("float64", 2)``; a scalar has count 0."""
    base, _, rest = ros.partition("[")
    return base, int(rest[:-1]) if rest else 0


class _Cdr:
    """Fixed-layout CDR codec of one message type, derived from its field declarations.

    One walk over the fields gives the struct format, the numpy dtype (same offsets) and,
    per field, how many flat values it takes and what rebuilds it from them.
    """

    def __init__(self, cls: type[Message]) -> None:
        self.cls = cls
        self.fields: list[tuple[str, int, Callable[[Any], Any] | None]] = []
        fmt, offset = "<4s", 0  # offset counts from the end of the encapsulation header
        names, formats, offsets = [], [], []
        for f in dataclasses.fields(cls):
            ros, count = _split(f.metadata["ros"])
            if ros in _STRUCTS:
                make, members = _STRUCTS[ros]
                codes = "".join(_PRIMITIVES[t] for _, t in members)
                numpy: Any = np.dtype([(n, "<" + _PRIMITIVES[t]) for n, t in members])
                self.fields.append((f.name, len(members), make))
            else:
                codes = f"{max(count, 1)}{_PRIMITIVES[ros]}"
                numpy = ("<" + _PRIMITIVES[ros], (count,)) if count else "<" + _PRIMITIVES[ros]
                self.fields.append((f.name, max(count, 1), tuple if count else None))
            offset += -offset % max(struct.calcsize("<" + c) for c in codes if c.isalpha())
            fmt += "x" * (offset - struct.calcsize(fmt) + 4) + codes
            names.append(f.name)
            formats.append(numpy)
            offsets.append(4 + offset)
            offset += struct.calcsize("<" + codes)
        self.struct = struct.Struct(fmt)
        self.size = self.struct.size
        self.dtype = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": self.size}
        )
        self.schema = Schema(f"lab_msgs/msg/{cls.NAME}", "ros2msg", _ros2msg(cls).encode(), "cdr")

    def encode(self, msg: Message) -> bytes:
        values: list[Any] = []
        for name, _, make in self.fields:
            if make is None:
                values.append(getattr(msg, name))
            else:
                values.extend(getattr(msg, name))
        try:
            return self.struct.pack(CDR_LE, *values)
        except struct.error as exc:
            raise MessageError(f"{self.cls.NAME}: cannot encode: {exc}") from None

    def check(self, payload: bytes) -> None:
        if len(payload) != self.size:
            raise MessageError(
                f"{self.cls.NAME}: payload is {len(payload)} bytes, expected {self.size}"
            )
        if payload[:2] != CDR_LE[:2]:
            raise MessageError(
                f"{self.cls.NAME}: encapsulation {bytes(payload[:4]).hex(' ')} "
                "is not CDR little-endian (00 01 ..)"
            )

    def decode(self, payload: bytes) -> Message:
        self.check(payload)
        flat = self.struct.unpack(payload)
        args: list[Any] = []
        i = 1  # flat[0] is the header
        for _, n, make in self.fields:
            args.append(flat[i] if make is None else make(flat[i : i + n]))
            i += n
        return self.cls(*args)

    def decode_many(self, payloads: Payloads) -> np.ndarray:
        if isinstance(payloads, np.ndarray):
            raw = np.ascontiguousarray(payloads, dtype=np.uint8).reshape(-1)
        elif isinstance(payloads, bytes | bytearray | memoryview):
            raw = np.frombuffer(payloads, dtype=np.uint8)
        else:
            items = list(payloads)
            bad = [k for k, p in enumerate(items) if len(p) != self.size]
            if bad:
                raise MessageError(
                    f"{self.cls.NAME}: {len(bad)} of {len(items)} payloads are not {self.size} "
                    f"bytes (first: #{bad[0]}, {len(items[bad[0]])} bytes)"
                )
            raw = np.frombuffer(b"".join(items), dtype=np.uint8)
        if raw.size % self.size:
            raise MessageError(
                f"{self.cls.NAME}: buffer of {raw.size} bytes is not a whole number "
                f"of {self.size}-byte payloads"
            )
        rows = raw.reshape(-1, self.size)
        bad_header = np.flatnonzero((rows[:, 0] != 0) | (rows[:, 1] != 1))
        if bad_header.size:
            raise MessageError(
                f"{self.cls.NAME}: {bad_header.size} of {len(rows)} payloads are not CDR "
                f"little-endian (first: #{bad_header[0]})"
            )
        return raw.view(self.dtype)


def _ros2msg(cls: type[Message]) -> str:
    """The ros2msg schema text, units as comments, with its ``MSG:`` dependency sections."""
    doc = (cls.__doc__ or "").strip().splitlines()[0]
    lines = [f"# {cls.NAME}: {doc} SI units; arrays are [boom, arm]."]
    for f in dataclasses.fields(cls):
        unit = f.metadata["unit"]
        lines.append(f"{f.metadata['ros']} {f.name}" + (f"  # {unit}" if unit else ""))
    for name, (_, members) in _STRUCTS.items():
        lines += [_RULE, f"MSG: {name}", *(f"{t} {n}" for n, t in members)]
    return "\n".join(lines) + "\n"


# ---- JSON -------------------------------------------------------------------------------

_JSON_TYPES: dict[str, dict[str, Any]] = {
    _TIME: {
        "type": "object",
        "properties": {
            "sec": {"type": "integer", "minimum": -(2**31), "maximum": 2**31 - 1},
            "nanosec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1},
        },
        "required": ["sec", "nanosec"],
        "additionalProperties": False,
    },
    "uint64": {"type": "integer", "minimum": 0, "maximum": 2**64 - 1},
    "string": {"type": "string"},
    "object": {"type": "object"},
}


def _fits(value: Any, spec: Mapping[str, Any]) -> bool:
    """Whether ``value`` satisfies the subset of JSON schema used in ``_JSON_TYPES``."""
    kind = spec["type"]
    if kind == "integer":
        return type(value) is int and spec["minimum"] <= value <= spec["maximum"]
    if kind == "string":
        return type(value) is str
    if type(value) is not dict:
        return False
    props = spec.get("properties", {})
    return all(k in value for k in spec.get("required", ())) and all(
        _fits(value[k], props[k]) if k in props else spec.get("additionalProperties", True)
        for k in value
    )


class _Json:
    """JSON codec of one message type; the stamp travels as ``{"sec", "nanosec"}``."""

    def __init__(self, cls: type[Message]) -> None:
        self.cls = cls
        fields = dataclasses.fields(cls)
        self.names = [f.name for f in fields]
        self.spec: dict[str, Any] = {
            "title": f"lab_msgs/msg/{cls.NAME}",
            "description": (cls.__doc__ or "").strip(),
            "type": "object",
            "properties": {
                f.name: _JSON_TYPES[f.metadata["ros"]]
                | ({"description": f.metadata["unit"]} if f.metadata["unit"] else {})
                for f in fields
            },
            "required": [f.name for f in fields],
            "additionalProperties": False,
        }
        self.schema = Schema(
            f"lab_msgs/msg/{cls.NAME}", "jsonschema", json.dumps(self.spec).encode(), "json"
        )

    def encode(self, msg: Message) -> bytes:
        obj = {name: getattr(msg, name) for name in self.names}
        obj["stamp"] = {"sec": msg.stamp[0], "nanosec": msg.stamp[1]}
        try:
            text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise MessageError(f"{self.cls.NAME}: cannot encode: {exc}") from None
        return text.encode()

    def check(self, payload: bytes) -> None:
        self.decode(payload)

    def decode(self, payload: bytes) -> Message:
        try:
            obj = json.loads(bytes(payload))
        except (ValueError, RecursionError) as exc:
            raise MessageError(f"{self.cls.NAME}: payload is not JSON: {exc}") from None
        if not _fits(obj, self.spec):
            raise MessageError(f"{self.cls.NAME}: JSON does not match its schema: {str(obj)[:80]}")
        obj["stamp"] = Time(obj["stamp"]["sec"], obj["stamp"]["nanosec"])
        return self.cls(**obj)

    def decode_many(self, payloads: Payloads) -> np.ndarray:
        raise MessageError(f"{self.cls.NAME}: JSON has no fixed layout; decode one by one")


_HEADER = struct.Struct("<iIQ")  # stamp.sec, stamp.nanosec, sample: the start of every CDR type
_CODECS: dict[type[Message], _Cdr | _Json] = {
    c: (_Json(c) if c.ENCODING == "json" else _Cdr(c)) for c in TYPES
}


# ---- public interface -------------------------------------------------------------------


def encode(msg: Message) -> bytes:
    """The wire payload of ``msg`` (CDR or JSON, by its type)."""
    return _CODECS[type(msg)].encode(msg)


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
    if isinstance(codec, _Json):
        msg = codec.decode(payload)
        return msg.stamp, msg.sample
    codec.check(payload)
    sec, nanosec, sample = _HEADER.unpack_from(payload, len(CDR_LE))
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
    if isinstance(codec, _Json):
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
        ros, count = _split(f.metadata["ros"])
        if ros in _STRUCTS:
            names += [f"{f.name}_{member}" for member, _ in _STRUCTS[ros][1]]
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
