"""Recordings and in-process runs as pandas DataFrames, and the metrics of a run.

``load(path)`` gives one row per sample index k, indexed by sim time t = k T in s (``t_s``),
one column per signal with its unit in the name, degrees where the paper uses degrees:

- ``sample``; rig/state: ``{j}_deg`` (encoder angle), ``{j}_counts``
- trajectory/reference: ``{j}_ref_deg``, ``{j}_ref_rate_deg_s``, ``ref_x_m``, ``ref_y_m``;
  with the state: ``{j}_err_deg`` = ref - encoder, and ``x_m``, ``y_m`` (FK of the encoder)
- rig/truth: ``{j}_true_deg``, ``{j}_rate_deg_s``, ``{j}_stroke_mm``, ``{j}_pressure_a_mpa``,
  ``{j}_pressure_b_mpa``, ``{j}_motor_rpm``, ``{j}_current_a``, ``{j}_voltage_v``
- controller/command: ``{j}_duty``; controller/telemetry: ``{j}_p_v``, ``{j}_i_v``,
  ``{j}_d_v``, ``{j}_fuzzy``, ``{j}_w1`` .. ``{j}_w3``, ``{j}_u_v``; ``controller``
  (categorical pid/fpid/fn, from telemetry, else command)

with j in (boom, arm). A sample a topic lacks is NaN in its columns; ``df.attrs`` holds
``sample_time_s``. ``frame_from_sim`` builds the same frame from a SimResult through the
same code (:func:`frame`), so reports and comparisons have one path.

Speed: the columns come out of the payload bytes in one row-major pass per topic (a numba
kernel at the field offsets of ``messages.dtype``), written straight into the frame's one
float64 block; a strided pull per column from the ``decode_many`` view moves about ten
times the memory.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pandas as pd

from lab import mcapscan
from lab.core import JOINTS, rig
from lab.core import controllers as ctl
from lab.core import messages as msgs
from lab.core.kinematics import L1_M, L2_M, fk
from lab.core.loop import SimResult
from lab.core.metrics import tracking
from lab.recording import RecordingError, Summary, TruncatedRecordingWarning

DEG = 180.0 / math.pi
RPM = 60.0 / (2.0 * math.pi)
CONTROLLERS = tuple(k.name.lower() for k in ctl.Kind)  # category i is Kind(i)
DEFAULT_SAMPLE_TIME_S = 1e-3  # the paper's T, for a recording that does not say

_STATE, _TRUTH, _REF = msgs.RigState.SUFFIX, msgs.RigTruth.SUFFIX, msgs.Reference.SUFFIX
_CMD, _TEL = msgs.Command.SUFFIX, msgs.Telemetry.SUFFIX
FRAME_TOPICS = (_STATE, _REF, _TRUTH, _CMD, _TEL)
"""Topic suffixes :func:`load` joins (events stay in :func:`load_topics`)."""

# (topic suffix, field, column ({j} joint, {i} 1-based index), scale, values per joint)
_COLUMNS: tuple[tuple[str, str, str, float, int], ...] = (
    (_STATE, "angle", "{j}_deg", DEG, 1),
    (_STATE, "counts", "{j}_counts", 1.0, 1),
    (_REF, "angle", "{j}_ref_deg", DEG, 1),
    (_REF, "rate", "{j}_ref_rate_deg_s", DEG, 1),
    (_REF, "x", "ref_x_m", 1.0, 0),
    (_REF, "y", "ref_y_m", 1.0, 0),
    (_TRUTH, "angle", "{j}_true_deg", DEG, 1),
    (_TRUTH, "rate", "{j}_rate_deg_s", DEG, 1),
    (_TRUTH, "stroke", "{j}_stroke_mm", 1e3, 1),
    (_TRUTH, "pressure_a", "{j}_pressure_a_mpa", 1e-6, 1),
    (_TRUTH, "pressure_b", "{j}_pressure_b_mpa", 1e-6, 1),
    (_TRUTH, "motor_speed", "{j}_motor_rpm", RPM, 1),
    (_TRUTH, "current", "{j}_current_a", 1.0, 1),
    (_TRUTH, "voltage", "{j}_voltage_v", 1.0, 1),
    (_CMD, "duty", "{j}_duty", 1.0, 1),
    (_TEL, "p", "{j}_p_v", 1.0, 1),
    (_TEL, "i", "{j}_i_v", 1.0, 1),
    (_TEL, "d", "{j}_d_v", 1.0, 1),
    (_TEL, "fuzzy", "{j}_fuzzy", 1.0, 1),
    (_TEL, "weights", "{j}_w{i}", 1.0, 3),
    (_TEL, "voltage", "{j}_u_v", 1.0, 1),
)
_DERIVED = ("boom_err_deg", "arm_err_deg", "x_m", "y_m")
_CODES = {"<f8": 0, "<i4": 1, "|u1": 2, "<u8": 3, "<u4": 4}  # how _columns reads a leaf


# ---- kernels ----------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")
def _u64(b: np.ndarray, p: int) -> np.uint64:
    return (
        np.uint64(b[p]) | (np.uint64(b[p + 1]) << np.uint64(8))
        | (np.uint64(b[p + 2]) << np.uint64(16)) | (np.uint64(b[p + 3]) << np.uint64(24))
        | (np.uint64(b[p + 4]) << np.uint64(32)) | (np.uint64(b[p + 5]) << np.uint64(40))
        | (np.uint64(b[p + 6]) << np.uint64(48)) | (np.uint64(b[p + 7]) << np.uint64(56))
    )  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always")
def _u32(b: np.ndarray, p: int) -> np.uint64:
    return (
        np.uint64(b[p]) | (np.uint64(b[p + 1]) << np.uint64(8))
        | (np.uint64(b[p + 2]) << np.uint64(16)) | (np.uint64(b[p + 3]) << np.uint64(24))
    )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _columns(
    block: np.ndarray,
    offsets: np.ndarray,
    codes: np.ndarray,
    scales: np.ndarray,
    dest: np.ndarray,
    rows: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out[dest[f], rows[i]] = scales[f] * leaf f of payload i`` for a (n, size) uint8 block.

    A leaf is read little-endian at ``offsets[f]`` as ``codes[f]``: 0 float64, 1 int32,
    2 uint8, 3 uint64, 4 uint32.
    """
    bits = np.empty(1, np.uint64)
    real = bits.view(np.float64)
    for i in range(block.shape[0]):
        row, r = block[i], rows[i]
        for f in range(offsets.size):
            p, code = offsets[f], codes[f]
            if code == 0:
                bits[0] = _u64(row, p)
                v = real[0]
            elif code == 1:
                v = float(np.int32(np.uint32(_u32(row, p))))
            elif code == 2:
                v = float(row[p])
            elif code == 3:
                v = float(_u64(row, p))
            else:
                v = float(_u32(row, p))
            out[dest[f], r] = v * scales[f]


@numba.njit(cache=True, nogil=True)
def _uints(block: np.ndarray, offset: int, width: int, out: np.ndarray) -> None:
    """``out[i]`` = the unsigned little-endian integer of ``width`` (1 or 8) bytes at offset."""
    for i in range(block.shape[0]):
        out[i] = block[i, offset] if width == 1 else _u64(block[i], offset)


# ---- reading ----------------------------------------------------------------------------


def _parse(topic: str) -> tuple[str | None, type[msgs.Message] | None]:
    try:
        return msgs.parse_key(topic)
    except msgs.MessageError:
        return None, None


def _read(path: str | Path, rig_name: str | None = None) -> tuple[mcapscan.Scan, str | None]:
    """Scan a recording, warning once about damage; and the rig whose topics to join."""
    scan = mcapscan.scan(path)
    if scan.problems:
        warnings.warn(
            f"{scan.path}: {'; '.join(scan.problems)}; read {scan.message_count} intact "
            "messages (`lab recover` rebuilds an indexed file)",
            TruncatedRecordingWarning,
            stacklevel=3,
        )
    rigs = sorted({r for r, _ in map(_parse, scan.topics) if r is not None})
    if rig_name is None:
        rig_name = _run(scan).get("rig") or (rigs[0] if len(rigs) == 1 else None)
        if rig_name is None and rigs:
            raise RecordingError(f"{scan.path} holds several rigs {rigs}: choose one with rig=")
    return scan, rig_name


def _run(scan: mcapscan.Scan) -> dict[str, str]:
    return dict(scan.metadata.get("run", {}))


def _links(run: Mapping[str, str]) -> tuple[float, float]:
    """Link lengths l1, l2 (m) from the run's ``config_toml``, else the paper's."""
    try:
        links = tomllib.loads(run.get("config_toml", ""))["rig"]["links"]
        return float(links["boom_length_m"]), float(links["arm_length_m"])
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError):
        return L1_M, L2_M


def _sample_time(run: Mapping[str, str], state: Sequence[np.ndarray]) -> float:
    """T in s: the run metadata's, else from the rig state's sim time, else the paper's 1 ms."""
    try:
        dt = float(run["sample_time_s"])
        if dt > 0 and math.isfinite(dt):
            return dt
    except (KeyError, ValueError):
        pass
    if state:
        rows = np.concatenate([state[0][:1], state[-1][-1:]]).reshape(-1).view(msgs.dtype(msgs.RigState))
        span = float(rows["sample"][-1]) - float(rows["sample"][0])
        if span > 0:
            return float(rows["sim_time"][-1] - rows["sim_time"][0]) / span
    return DEFAULT_SAMPLE_TIME_S


def load(
    path: str | Path, topics: Iterable[str] | None = None, rig: str | None = None
) -> pd.DataFrame:
    """The recording at ``path`` as one frame: a row per sample index, index ``t_s`` (s).

    ``topics`` limits the joined topics (suffixes such as ``"rig/state"``, or full keys);
    ``rig`` picks the rig of a multi-rig file (default: the run metadata's, or the only one).
    A truncated or damaged file gives every intact message and a TruncatedRecordingWarning.
    """
    scan, rig_name = _read(path, rig)
    wanted = None if topics is None else set(topics)
    tables: dict[str, list[np.ndarray]] = {}
    for topic, data in scan.topics.items():
        r, cls = _parse(topic)
        if r == rig_name and cls is not None and cls.SUFFIX in FRAME_TOPICS:
            if wanted is None or topic in wanted or cls.SUFFIX in wanted:
                tables[cls.SUFFIX] = data.payloads
    run = _run(scan)
    return frame(tables, _sample_time(run, tables.get(_STATE, [])), _links(run))


def load_topics(path: str | Path) -> dict[str, pd.DataFrame]:
    """Every topic apart, by channel topic: ``log_time``, ``publish_time`` (int64 ns) and
    ``sequence``, then the message fields, SI units in the names (``angle_boom_rad``).
    """
    scan, _ = _read(path)
    frames = {}
    for topic, data in scan.topics.items():
        heads = data.heads().astype(np.int64)
        cols: dict[str, Any] = {
            "log_time": heads[:, 2], "publish_time": heads[:, 3], "sequence": heads[:, 1]
        }
        if data.cls.ENCODING == "json":
            cols["stamp_ns"] = [msgs.stamp_to_ns(m.stamp) for m in data.messages]
            for f in dataclasses.fields(data.cls)[1:]:
                cols[f.name] = [getattr(m, f.name) for m in data.messages]
        else:
            cols |= _flatten(data.cls, data.values())
        frames[topic] = pd.DataFrame(cols)
    return frames


_UNITS = {"rad": "rad", "rad/s": "rad_s", "m": "m", "s": "s", "Pa": "pa", "A": "a", "V": "v"}


def _flatten(cls: type[msgs.Message], values: np.ndarray) -> dict[str, np.ndarray]:
    """Columns of a decoded topic: ``{field}[_{joint}[_{i}]][_{unit}]``; stamp as ``stamp_ns``."""
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(cls):
        unit = _UNITS.get(f.metadata["unit"].split(",")[0].strip())
        tail = f"_{unit}" if unit else ""
        col = values[f.name]
        if f.name == "stamp":
            out["stamp_ns"] = col["sec"].astype(np.int64) * msgs.NS_PER_S + col["nanosec"]
        elif col.ndim == 1:
            out[f.name + tail] = col.astype(np.int64 if col.dtype.kind in "iu" else np.float64)
        else:
            per = col.shape[1] // len(JOINTS)
            for k in range(col.shape[1]):
                tag = JOINTS[k // per] + (f"_{k % per + 1}" if per > 1 else "")
                out[f"{f.name}_{tag}{tail}"] = np.ascontiguousarray(col[:, k])
    return out


# ---- the frame --------------------------------------------------------------------------


def _leaves(cls: type[msgs.Message], field: str) -> list[tuple[int, int]]:
    """(byte offset, read code) of each scalar of ``field`` in a payload of ``cls``."""
    sub, offset = msgs.dtype(cls).fields[field][:2]
    base, count = sub.base, math.prod(sub.shape)
    return [(offset + k * base.itemsize, _CODES[base.str]) for k in range(count)]


def _uint_column(cls: type[msgs.Message], field: str, blocks: Sequence[np.ndarray]) -> np.ndarray:
    """One unsigned field (uint8 or uint64) of every payload, as int64."""
    (offset, _), width = _leaves(cls, field)[0], msgs.dtype(cls).fields[field][0].itemsize
    out = np.empty(sum(len(b) for b in blocks), np.uint64)
    start = 0
    for b in blocks:
        _uints(b, offset, width, out[start : start + len(b)])
        start += len(b)
    return out.astype(np.int64)


def _join(samples: Mapping[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The sorted union of sample indices, and each topic's row positions in it."""
    first = next(iter(samples.values()), np.zeros(0, np.int64))
    identity = np.arange(len(first))
    if all(np.array_equal(first, s) for s in samples.values()) and (
        len(first) < 2 or bool(np.all(first[1:] > first[:-1]))
    ):
        return first, dict.fromkeys(samples, identity)
    union = np.unique(np.concatenate(list(samples.values())))
    return union, {s: np.searchsorted(union, v) for s, v in samples.items()}


def frame(
    tables: Mapping[str, Sequence[np.ndarray]], dt: float, links: tuple[float, float]
) -> pd.DataFrame:
    """The joined frame of the payloads of each topic, by suffix (see the module docstring).

    ``tables[suffix]`` is a list of (n, size) uint8 blocks of CDR payloads of that topic's
    type, in order; ``dt`` is the sample time (s), ``links`` (l1, l2) the link lengths (m).
    """
    tables = {s: [b for b in tables[s] if len(b)] for s in FRAME_TOPICS if s in tables}
    types = {s: msgs.REGISTRY[s] for s in tables}
    sample, rows = _join({s: _uint_column(types[s], "sample", b) for s, b in tables.items()})
    n = len(sample)
    names: list[str] = []
    plan: dict[str, list[tuple[int, int, float, int]]] = {s: [] for s in tables}
    for suffix, field, name, scale, per in _COLUMNS:
        if suffix in tables:
            for k, (offset, code) in enumerate(_leaves(types[suffix], field)):
                j, i = divmod(k, per) if per else (0, 0)
                plan[suffix].append((offset, code, scale, len(names)))
                names.append(name.format(j=JOINTS[j], i=i + 1))
    derived = [c for c in _DERIVED if _STATE in tables and (_REF in tables or c[0] in "xy")]
    block = np.empty((len(names) + len(derived), n))
    for suffix, blocks in tables.items():
        offsets, codes, scales, dest = (np.array(v) for v in zip(*plan[suffix]))
        if len(rows[suffix]) < n:
            block[dest] = np.nan
        start = 0
        for b in blocks:
            _columns(b, offsets, codes, scales, dest, rows[suffix][start : start + len(b)], block)
            start += len(b)
    col = {name: block[k] for k, name in enumerate(names + derived)}
    if "boom_err_deg" in col:
        for joint in JOINTS:
            np.subtract(col[f"{joint}_ref_deg"], col[f"{joint}_deg"], out=col[f"{joint}_err_deg"])
    if "x_m" in col:
        col["x_m"][:], col["y_m"][:] = fk(np.radians(col["boom_deg"]), np.radians(col["arm_deg"]), *links)
    df = pd.DataFrame(block.T, pd.Index(sample * dt, name="t_s"), names + derived, copy=False)
    df.insert(0, "sample", sample)
    source = _TEL if _TEL in tables else _CMD if _CMD in tables else None
    if source is not None:
        codes = np.full(n, -1, np.int64)
        codes[rows[source]] = _uint_column(types[source], "controller", tables[source])
        codes[codes >= len(CONTROLLERS)] = -1
        df["controller"] = pd.Categorical.from_codes(codes, CONTROLLERS)
    df.attrs["sample_time_s"] = dt
    return df


def sim_tables(result: SimResult) -> dict[str, np.ndarray]:
    """The messages of an in-process run as structured arrays of ``messages.dtype``, by topic
    suffix; each row is a valid CDR payload (``row.tobytes()``) with its stamp left zero.
    """
    n = len(result.measured)
    tables = {s: np.zeros(n, msgs.dtype(msgs.REGISTRY[s])) for s in FRAME_TOPICS}
    for t in tables.values():
        payload_rows(t)[:, : len(msgs.CDR_LE)] = np.frombuffer(msgs.CDR_LE, np.uint8)
        t["sample"] = np.arange(n)
    ref = result.reference
    state, truth, r = tables[_STATE], tables[_TRUTH], tables[_REF]
    state["sim_time"], state["angle"], state["counts"] = ref.t, result.measured, result.counts
    for f, name in enumerate(rig.TRUTH_FIELDS):
        truth[name] = result.truth[:, 2 * f : 2 * f + 2]
    r["angle"], r["rate"], r["x"], r["y"] = ref.angle, ref.rate, ref.x, ref.y
    tables[_CMD]["duty"], tables[_CMD]["controller"] = result.duty, int(result.kind)
    tel, terms = tables[_TEL], result.terms
    tel["controller"], tel["error"] = int(result.kind), terms[:, :, ctl.T_ERR]
    for name, k in (("p", ctl.T_P), ("i", ctl.T_I), ("d", ctl.T_D), ("fuzzy", ctl.T_FUZZY),
                    ("voltage", ctl.T_VOLT)):  # fmt: skip
        tel[name] = terms[:, :, k]
    tel["weights"] = terms[:, :, ctl.T_W : ctl.T_W + 3].reshape(n, 6)
    return tables


def payload_rows(table: np.ndarray) -> np.ndarray:
    """A contiguous structured array of ``messages.dtype`` as its (n, size) uint8 payloads."""
    return table.view(np.uint8).reshape(len(table), table.dtype.itemsize)


def frame_from_sim(result: SimResult, l1_m: float = L1_M, l2_m: float = L2_M) -> pd.DataFrame:
    """The frame of an in-process run, as :func:`load` gives it for the run's recording.

    ``l1_m``, ``l2_m``: link lengths (m) for the FK of the encoder angles (x_m, y_m).
    """
    tables = {s: [payload_rows(t)] for s, t in sim_tables(result).items()}
    return frame(tables, result.dt, (l1_m, l2_m))
