"""Message definitions: round trips, an independent CDR decoder, bulk decoding, bad input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from lab.core import messages as m
from lab.errors import LabError, MessageError

CDR_TYPES = [c for c in m.TYPES if c.ENCODING == "cdr"]

_JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)
_SCALARS: dict[str, st.SearchStrategy[Any]] = {
    "uint8": st.integers(0, 2**8 - 1),
    "int32": st.integers(-(2**31), 2**31 - 1),
    "uint64": st.integers(0, 2**64 - 1),
    "string": st.text(max_size=20),
    "object": st.dictionaries(st.text(max_size=8), _JSON_VALUES, max_size=4),
    "builtin_interfaces/Time": st.builds(
        m.Time, st.integers(-(2**31), 2**31 - 1), st.integers(0, 10**9 - 1)
    ),
}


def messages(cls: type[m.Message], allow_nan: bool = False) -> st.SearchStrategy[m.Message]:
    """Any message of ``cls``, field strategies read from the field declarations."""
    scalars = _SCALARS | {"float64": st.floats(allow_nan=allow_nan)}
    fields = {}
    for f in dataclasses.fields(cls):
        base, _, count = f.metadata["ros"].partition("[")
        elem = scalars[base]
        fields[f.name] = st.tuples(*[elem] * int(count[:-1])) if count else elem
    return st.builds(cls, **fields)


def sample_messages(cls: type[m.Message], n: int, seed: int = 0) -> list[m.Message]:
    """``n`` deterministic messages of a CDR type; integers at their limits in the first two."""
    rng = np.random.default_rng(seed)

    def draw(base: str, size: int, k: int) -> list[Any]:
        if base == "float64":
            return [float(v) for v in rng.normal(0.0, 10.0 ** rng.integers(-5, 8), size)]
        info = np.iinfo(base)
        if k < 2:
            return [int((info.min, info.max)[k])] * size
        return [int(v) for v in rng.integers(info.min, info.max, size, dtype=base, endpoint=True)]

    out = []
    for k in range(n):
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            base, _, count = f.metadata["ros"].partition("[")
            if base == "builtin_interfaces/Time":
                values[f.name] = m.Time(draw("int32", 1, k)[0], int(rng.integers(0, 10**9)))
            else:
                vals = draw(base, int(count[:-1]) if count else 1, k)
                values[f.name] = tuple(vals) if count else vals[0]
        out.append(cls(**values))
    return out


@pytest.mark.parametrize("cls", m.TYPES, ids=lambda c: c.NAME)
@given(data=st.data())
def test_round_trip(cls: type[m.Message], data: st.DataObject) -> None:
    msg = data.draw(messages(cls))
    assert m.decode(cls, m.encode(msg)) == msg


@pytest.mark.parametrize("cls", CDR_TYPES, ids=lambda c: c.NAME)
@given(data=st.data())
def test_cdr_bytes_survive_nan(cls: type[m.Message], data: st.DataObject) -> None:
    payload = m.encode(data.draw(messages(cls, allow_nan=True)))
    assert m.encode(m.decode(cls, payload)) == payload


@pytest.mark.parametrize("cls", CDR_TYPES, ids=lambda c: c.NAME)
def test_cdr_layout(cls: type[m.Message]) -> None:
    payload = m.encode(sample_messages(cls, 1)[0])
    assert payload[:4] == b"\x00\x01\x00\x00"
    assert len(payload) == m.dtype(cls).itemsize
    assert m.schema(cls).name == f"lab_msgs/msg/{cls.NAME}"
    assert m.schema(cls).encoding == "ros2msg" and m.schema(cls).message_encoding == "cdr"
    text = m.schema(cls).data.decode()
    assert text.splitlines()[1:3] == ["builtin_interfaces/Time stamp", "uint64 sample"]
    assert "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n" in text


def test_known_layout() -> None:
    """Command: header, stamp at 0, sample at 8, duty at 16, no end padding."""
    msg = m.Command(m.Time(1, 2), 3, (0.5, -0.25))
    expected = (
        b"\x00\x01\x00\x00"
        + (1).to_bytes(4, "little")
        + (2).to_bytes(4, "little")
        + (3).to_bytes(8, "little")
        + np.array([0.5, -0.25], "<f8").tobytes()
    )
    assert m.encode(msg) == expected


def _plain(value: Any) -> Any:
    """A value decoded by mcap_ros2, as messages.decode returns it."""
    if hasattr(value, "sec"):
        return m.Time(value.sec, value.nanosec)
    if isinstance(value, list | tuple | bytes | np.ndarray):
        return tuple(value)
    return value


def test_mcap_ros2_decodes_the_same(tmp_path: Path) -> None:
    path = tmp_path / "golden.mcap"
    sent = {cls: sample_messages(cls, 20, seed=1) for cls in CDR_TYPES}
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("", "test")
        for cls, msgs in sent.items():
            s = m.schema(cls)
            channel = w.register_channel(
                cls.NAME, s.message_encoding, w.register_schema(s.name, s.encoding, s.data)
            )
            for k, msg in enumerate(msgs):
                w.add_message(channel, k, m.encode(msg), k, k)
        w.finish()
    got: dict[str, list[m.Message]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, record, decoded in reader.iter_decoded_messages(log_time_order=False):
            cls = next(c for c in CDR_TYPES if channel.topic == c.NAME)
            assert schema is not None and schema.name == f"lab_msgs/msg/{cls.NAME}"
            values = {f.name: _plain(getattr(decoded, f.name)) for f in dataclasses.fields(cls)}
            got.setdefault(cls.NAME, []).append(cls(**values))
            assert m.decode(cls, record.data) == got[cls.NAME][-1]
    assert got == {cls.NAME: msgs for cls, msgs in sent.items()}


@pytest.mark.parametrize("cls", CDR_TYPES, ids=lambda c: c.NAME)
def test_decode_many_agrees_with_decode(cls: type[m.Message]) -> None:
    msgs = sample_messages(cls, 50, seed=2)
    payloads = [m.encode(x) for x in msgs]
    joined = b"".join(payloads)
    arrays = [
        m.decode_many(cls, joined),
        m.decode_many(cls, payloads),
        m.decode_many(cls, np.frombuffer(joined, np.uint8).reshape(len(msgs), -1)),
    ]
    for arr in arrays:
        assert arr.shape == (len(msgs),)
        for f in dataclasses.fields(cls):
            column = [getattr(x, f.name) for x in msgs]
            if f.name == "stamp":
                np.testing.assert_array_equal(arr["stamp"]["sec"], [s.sec for s in column])
                np.testing.assert_array_equal(arr["stamp"]["nanosec"], [s.nanosec for s in column])
            else:
                expected = np.array(column, dtype=arr[f.name].dtype)
                np.testing.assert_array_equal(arr[f.name], expected)
    assert m.decode_many(cls, b"").shape == (0,)


@pytest.mark.parametrize("cls", CDR_TYPES, ids=lambda c: c.NAME)
def test_bad_cdr_payloads(cls: type[m.Message]) -> None:
    payload = m.encode(sample_messages(cls, 1)[0])
    for bad in (payload[:-1], payload + b"\0", b"", payload[:4]):
        with pytest.raises(MessageError, match=rf"^{cls.NAME}: payload is {len(bad)} bytes"):
            m.decode(cls, bad)
    with pytest.raises(MessageError, match="not CDR little-endian"):
        m.decode(cls, b"\x00\x00\x00\x00" + payload[4:])  # big-endian representation
    with pytest.raises(MessageError, match="not a whole number"):
        m.decode_many(cls, payload * 3 + b"\0")
    with pytest.raises(MessageError, match="1 of 3 payloads"):
        m.decode_many(cls, [payload, payload[:-1], payload])
    with pytest.raises(MessageError, match="not CDR little-endian"):
        m.decode_many(cls, payload + b"\x00\x00" + payload[2:])


@pytest.mark.parametrize("cls", m.TYPES, ids=lambda c: c.NAME)
@settings(max_examples=200)
@given(junk=st.binary(max_size=200))
def test_junk_raises_only_message_error(cls: type[m.Message], junk: bytes) -> None:
    try:
        msg = m.decode(cls, junk)
    except MessageError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(cls.NAME)
    else:
        assert isinstance(msg, cls)


def test_message_error_is_a_lab_value_error() -> None:
    assert issubclass(MessageError, LabError) and issubclass(MessageError, ValueError)


def test_event_json() -> None:
    jsonschema = pytest.importorskip("jsonschema")  # an independent check of the schema
    event = m.Event(
        m.stamp_from_ns(1_700_000_000_123_456_789),
        42,
        "controller",
        "switched",
        {"from": "pid", "to": "fn"},
    )
    payload = m.encode(event)
    obj = json.loads(payload)
    assert obj["stamp"] == {"sec": 1_700_000_000, "nsec": 123_456_789}
    s = m.schema(m.Event)
    assert (s.name, s.encoding, s.message_encoding) == ("lab_msgs/msg/Event", "jsonschema", "json")
    jsonschema.validate(obj, json.loads(s.data))
    assert m.header(m.Event, payload) == (event.stamp, 42)
    with pytest.raises(MessageError, match="no fixed layout"):
        m.decode_many(m.Event, [payload])
    legacy = payload.replace(b'"nsec"', b'"nanosec"')  # as recordings stored it before
    assert m.decode(m.Event, legacy) == event


@pytest.mark.parametrize(
    "payload",
    [
        b"{not json",
        b"\xff\xfe",
        b"[]",
        b'{"stamp":{"sec":1,"nsec":2},"sample":-1,"daemon":"d","kind":"k","detail":{}}',
        b'{"stamp":{"sec":1,"nsec":1000000000},"sample":1,"daemon":"d","kind":"k","detail":{}}',
        b'{"stamp":{"sec":1,"nsec":2},"sample":1,"daemon":"d","kind":"k"}',
        b'{"stamp":{"sec":1,"nsec":2},"sample":1,"daemon":"d","kind":"k","detail":[],"x":1}',
        b'{"stamp":{"sec":1.5,"nsec":2},"sample":1,"daemon":"d","kind":"k","detail":{}}',
        b"[" * 100_000,
    ],
)
def test_bad_event_payloads(payload: bytes) -> None:
    with pytest.raises(MessageError, match=r"^Event: "):
        m.decode(m.Event, payload)


def test_encode_refuses_bad_values() -> None:
    with pytest.raises(MessageError, match=r"^Command: cannot encode"):
        m.encode(m.Command(m.Time(0, 0), -1, (0.0, 0.0)))
    with pytest.raises(MessageError, match=r"^Event: cannot encode"):
        m.encode(m.Event(m.Time(0, 0), 0, "d", "k", {"x": float("nan")}))


@pytest.mark.parametrize("cls", CDR_TYPES, ids=lambda c: c.NAME)
def test_header_peeks_stamp_and_sample(cls: type[m.Message]) -> None:
    msg = sample_messages(cls, 3)[2]
    assert m.header(cls, m.encode(msg)) == (msg.stamp, msg.sample)


@given(st.integers(-(2**63), 2**63))
def test_stamp_ns_round_trip(ns: int) -> None:
    stamp = m.stamp_from_ns(ns)
    assert 0 <= stamp.nanosec < 10**9
    assert m.stamp_to_ns(stamp) == ns


@pytest.mark.parametrize("cls", m.TYPES, ids=lambda c: c.NAME)
def test_keys(cls: type[m.Message]) -> None:
    key = m.key(cls, "excavator")
    assert key == f"lab/excavator/{cls.SUFFIX}"
    assert m.parse_key(key) == ("excavator", cls)
    assert m.REGISTRY[cls.SUFFIX] is cls


@pytest.mark.parametrize(
    "key",
    [
        "",
        "lab",
        "lab/x",
        "lab/x/",
        "lab/x/rig",
        "lab//rig/state",
        "lab/*/rig/state",
        "lab/x/rig/state/extra",
        "other/x/rig/state",
        "lab/x/alive/device",
    ],
)
def test_bad_keys(key: str) -> None:
    with pytest.raises(MessageError, match=r"^key "):
        m.parse_key(key)


@pytest.mark.parametrize("rig", ["", "a/b", "a*", "$x"])
def test_bad_rig_names(rig: str) -> None:
    with pytest.raises(MessageError, match="rig name"):
        m.key(m.RigState, rig)


def test_wildcard() -> None:
    assert m.wildcard("excavator") == "lab/excavator/**"


def test_event_of_stamps_and_encodes_the_kind_as_its_string() -> None:
    ns = 1_700_000_000_123_456_789
    event = m.Event.of("device", m.EventKind.WATCHDOG, 7, ns, silent_ms=3.5)
    assert event == m.Event(m.stamp_from_ns(ns), 7, "device", "watchdog", {"silent_ms": 3.5})
    payload = m.encode(event)
    assert json.loads(payload)["kind"] == "watchdog"
    assert m.decode(m.Event, payload) == event
    assert m.decode(m.Event, payload).kind == m.EventKind.WATCHDOG


def test_event_kinds_are_distinct_strings_named_in_the_schema() -> None:
    values = [str(k) for k in m.EventKind]
    assert len(set(values)) == len(values) and all(v == v.lower() for v in values)
    described = json.loads(m.schema(m.Event).data)["properties"]["kind"]["description"]
    assert described.split(", ") == values


def test_rig_truth_takes_the_truth_vector_in_field_order() -> None:
    from lab import config
    from lab.core import rig

    plant = rig.Rig(config.load_section("rig", rig.RigParams), (0.3, 0.6))
    plant.step((0.5, -0.5), 1e-3)
    truth = plant.truth()
    assert rig.NTRUTH == 2 * len(m.TRUTH_VALUES) == len(truth)
    msg = m.RigTruth.from_truth(m.Time(1, 2), 3, truth)
    assert (msg.stamp, msg.sample) == (m.Time(1, 2), 3)
    values = [v for f in dataclasses.fields(m.RigTruth)[2:] for v in getattr(msg, f.name)]
    assert values == truth.tolist()
    assert msg.angle == tuple(plant.x[rig.X_Q : rig.X_Q + 2])
    assert m.decode(m.RigTruth, m.encode(msg)) == msg
    assert m.encode_values(m.RigTruth, m.Time(1, 2), 3, truth) == m.encode(msg)


def test_values_pack_any_body_in_field_order() -> None:
    ref = m.Reference(m.Time(5, 6), 7, (0.1, 0.2), (0.3, 0.4), 0.5, 0.6)
    values = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert m.encode_values(m.Reference, m.Time(5, 6), 7, values) == m.encode(ref)
    state = m.RigState(m.Time(1, 2), 3, 0.003, (0.1, 0.2), (10, -20))
    assert m.encode_values(m.RigState, m.Time(1, 2), 3, [0.003, 0.1, 0.2, 10, -20]) == m.encode(
        state
    )
    with pytest.raises(m.MessageError, match="RigState"):
        m.encode_values(m.RigState, m.Time(0, 0), 0, np.zeros(5))  # its counts are int32
    with pytest.raises(m.MessageError, match="Reference"):
        m.encode_values(m.Reference, m.Time(0, 0), 0, np.zeros(5))  # one value short


def test_a_controllers_telemetry_is_its_declared_terms() -> None:
    from lab.core.fuzzy_neural import FuzzyNeural

    controller = FuzzyNeural()
    for _ in range(3):
        controller.step(np.zeros(2), np.array([1.2, -0.6]), 1e-3)
    cls = m.telemetry_of(controller)
    assert cls is m.telemetry_of(FuzzyNeural) and m.parse_key(f"lab/r/{cls.SUFFIX}") == ("r", cls)
    assert cls.SUFFIX == "controller/telemetry/fn" and cls.NAME == "TelemetryFn"
    values = m.telemetry_values(np.array([0.02, -0.01]), controller.terms)
    msg = m.decode(cls, m.encode_values(cls, m.Time(1, 2), 3, values))
    assert msg.sample == 3 and msg.error == (0.02, -0.01)  # reference - encoder, rad
    for i, term in enumerate(FuzzyNeural.telemetry):
        assert getattr(msg, term.name) == tuple(controller.terms[:, i])
    text = m.schema(cls).data.decode()
    assert "float64[2] error  # rad, reference - encoder\nfloat64[2] p  # V\n" in text
    assert "float64[2] w1\n" in text


def test_a_recorded_telemetry_type_is_learnt_from_its_schema() -> None:
    mine = m.telemetry_type("mine_x", (("s", "deg/s"), ("e", "")))
    text = m.schema(mine).data
    learnt = m.learn("lab/r/controller/telemetry/mine_y", text.replace(b"MineX", b"MineY"))
    assert learnt is not None and learnt.SUFFIX == "controller/telemetry/mine_y"
    assert [f.name for f in dataclasses.fields(learnt)] == ["stamp", "sample", "error", "s", "e"]
    same = m.schema(learnt).data.replace(b"MineY", b"MineX").replace(b"mine_y", b"mine_x")
    assert same == text  # the same schema
    assert m.parse_key("lab/r/controller/telemetry/mine_y") == ("r", learnt)
    assert m.learn("lab/r/rig/state", text) is m.RigState
    assert m.learn("lab/r/controller/telemetry/no_error_field", b"float64[2] nope\n") is None
    with pytest.raises(m.MessageError, match="unknown topic"):
        m.parse_key("lab/r/controller/telemetry/never_seen")
