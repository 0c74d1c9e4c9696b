"""The wire codecs of lab's messages, derived from their field declarations (``wire``).

A message type is a frozen dataclass whose fields carry their ROS type and SI unit in their
metadata (:func:`wire`), with ``NAME`` and ``ENCODING`` class variables; ``lab.core.messages``
declares every one. CDR types use little-endian XCDR1 with a fixed layout: the 4-byte
encapsulation header ``00 01 00 00``, then each field aligned to its element size counted
from the end of the header, ``builtin_interfaces/Time stamp`` first, then ``uint64 sample``;
no end padding. JSON types are described by a JSON schema. Decoding returns tuples of Python
numbers, so decoded messages compare with ``==``. Bad input raises :class:`MessageError` with
a one-line message naming the type.
"""

from __future__ import annotations

import dataclasses
import json
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from lab.errors import MessageError

NS_PER_S = 1_000_000_000
CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: representation CDR_LE, options 0

Payloads = bytes | bytearray | memoryview | np.ndarray | Iterable[bytes]  # for decode_many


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
class Schema:
    """What MCAP needs to describe a channel of one message type."""

    name: str  # lab_msgs/msg/<NAME>
    encoding: str  # schema encoding: ros2msg | jsonschema
    data: bytes  # schema text
    message_encoding: str  # cdr | json


# ---- CDR --------------------------------------------------------------------------------

_TIME = "builtin_interfaces/Time"
HEAD = struct.Struct("<4siIQ")  # encapsulation, stamp.sec, stamp.nanosec, sample: every CDR type
_PRIMITIVES = {"uint8": "B", "int32": "i", "uint32": "I", "uint64": "Q", "float64": "d"}
STRUCTS = {_TIME: (Time._make, (("sec", "int32"), ("nanosec", "uint32")))}
_RULE = "=" * 80


def split(ros: str) -> tuple[str, int]:
    """``"float64[2]"`` -> ``("float64", 2)``; a scalar has count 0."""
    base, _, rest = ros.partition("[")
    return base, int(rest[:-1]) if rest else 0


class Cdr:
    """Fixed-layout CDR codec of one message type, derived from its field declarations.

    One walk over the fields gives the struct format, the numpy dtype (same offsets) and,
    per field, how many flat values it takes and what rebuilds it from them.
    """

    def __init__(self, cls: type[Any]) -> None:
        self.cls = cls
        self.fields: list[tuple[str, int, Callable[[Any], Any] | None]] = []
        fmt, offset = "<4s", 0  # offset counts from the end of the encapsulation header
        names, formats, offsets = [], [], []
        for f in dataclasses.fields(cls):
            ros, count = split(f.metadata["ros"])
            if ros in STRUCTS:
                make, members = STRUCTS[ros]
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
        self.schema = Schema(f"lab_msgs/msg/{cls.NAME}", "ros2msg", ros2msg(cls).encode(), "cdr")
        # how many float64 follow stamp and sample, back to back, if nothing else does (else 0)
        body = [split(f.metadata["ros"]) for f in dataclasses.fields(cls)[2:]]
        self.floats = sum(max(n, 1) for _, n in body) if all(t == "float64" for t, _ in body) else 0

    def pack(self, stamp: tuple[int, int], sample: int, values: Any) -> bytes:
        """The payload whose fields after stamp and sample are ``values``, flattened in field
        order: the same bytes as :meth:`encode`, without building the message. A float64-only
        body packs from an array in one go."""
        if self.floats:
            body = np.ascontiguousarray(values, dtype="<f8")
            if body.shape != (self.floats,):
                raise MessageError(f"{self.cls.NAME}: cannot pack {body.shape} values as its body")
            return HEAD.pack(CDR_LE, stamp[0], stamp[1], sample) + body.tobytes()
        try:
            return self.struct.pack(CDR_LE, stamp[0], stamp[1], sample, *values)
        except struct.error as exc:
            raise MessageError(f"{self.cls.NAME}: cannot pack its body: {exc}") from None

    def encode(self, msg: Any) -> bytes:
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

    def decode(self, payload: bytes) -> Any:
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


def ros2msg(cls: type[Any]) -> str:
    """The ros2msg schema text, units as comments, with its ``MSG:`` dependency sections."""
    doc = (cls.__doc__ or "").strip().splitlines()[0]
    lines = [f"# {cls.NAME}: {doc} SI units; arrays are [boom, arm]."]
    for f in dataclasses.fields(cls):
        unit = f.metadata["unit"]
        lines.append(f"{f.metadata['ros']} {f.name}" + (f"  # {unit}" if unit else ""))
    for name, (_, members) in STRUCTS.items():
        lines += [_RULE, f"MSG: {name}", *(f"{t} {n}" for n, t in members)]
    return "\n".join(lines) + "\n"


# ---- JSON -------------------------------------------------------------------------------

_JSON_TYPES: dict[str, dict[str, Any]] = {
    _TIME: {  # Foxglove's time shape, so that Foxglove treats a JSON stamp as a time
        "type": "object",
        "properties": {
            "sec": {"type": "integer", "minimum": -(2**31), "maximum": 2**31 - 1},
            "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1},
        },
        "required": ["sec", "nsec"],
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


class Json:
    """JSON codec of one message type; the stamp travels as ``{"sec", "nsec"}`` (Foxglove's time
    shape; the CDR types keep ROS's ``builtin_interfaces/Time`` with ``nanosec``)."""

    def __init__(self, cls: type[Any]) -> None:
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

    def encode(self, msg: Any) -> bytes:
        obj = {name: getattr(msg, name) for name in self.names}
        obj["stamp"] = {"sec": msg.stamp[0], "nsec": msg.stamp[1]}
        try:
            text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise MessageError(f"{self.cls.NAME}: cannot encode: {exc}") from None
        return text.encode()

    def check(self, payload: bytes) -> None:
        self.decode(payload)

    def decode(self, payload: bytes) -> Any:
        try:
            obj = json.loads(bytes(payload))
        except (ValueError, RecursionError) as exc:
            raise MessageError(f"{self.cls.NAME}: payload is not JSON: {exc}") from None
        stamp = obj.get("stamp") if type(obj) is dict else None
        if type(stamp) is dict and "nanosec" in stamp and "nsec" not in stamp:
            stamp["nsec"] = stamp.pop("nanosec")  # recordings made before the Foxglove shape
        if not _fits(obj, self.spec):
            raise MessageError(f"{self.cls.NAME}: JSON does not match its schema: {str(obj)[:80]}")
        obj["stamp"] = Time(obj["stamp"]["sec"], obj["stamp"]["nsec"])
        return self.cls(**obj)

    def decode_many(self, payloads: Payloads) -> np.ndarray:
        raise MessageError(f"{self.cls.NAME}: JSON has no fixed layout; decode one by one")
