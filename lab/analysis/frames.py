"""The per-sample frame of a run (pandas), from payload tables or an in-process SimResult.

A frame has one row per sample index k, indexed by sim time t = k T in s (``t_s``), one
column per signal with its unit in the name, degrees where the paper uses degrees:

- ``sample``; rig/state: ``{j}_deg`` (encoder angle), ``{j}_counts``
- trajectory/reference: ``{j}_ref_deg``, ``{j}_ref_rate_deg_s``, ``ref_x_m``, ``ref_y_m``;
  with the state also ``{j}_err_deg`` = ref - encoder, and ``x_m``, ``y_m``: FK of the encoder
- rig/truth: ``{j}_true_deg``, ``{j}_rate_deg_s``, ``{j}_stroke_mm``, ``{j}_pressure_a_mpa``,
  ``{j}_pressure_b_mpa``, ``{j}_motor_rpm``, ``{j}_current_a``, ``{j}_voltage_v``
- controller/command: ``{j}_duty``
- controller/telemetry/<name>: ``{j}_<term>_<unit>`` per term the controller declares (PID's
  ``{j}_p_v``, FN's ``{j}_w1``; its unit lowercased, ``/`` and spaces as ``_``), one column
  for a term of that name and unit however many controllers declare it; ``controller``
  (categorical: the name of the controller whose telemetry the sample has)

with j in (boom, arm). A sample a topic lacks is NaN in its columns. ``df.attrs`` holds
``sample_time_s``. Every frame is built by :class:`FrameBuilder`: the payloads are read, at
the field offsets of ``messages.dtype``, into the frame's one float64 block
(:func:`lab.recording.arrays.read_columns`), so recordings and in-process runs take one path.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lab.core import JOINTS
from lab.core import messages as msgs
from lab.core.kinematics import fk
from lab.core.loop import SimResult
from lab.core.units import DEG_PER_RAD, RPM_PER_RAD_S, name_suffix
from lab.recording import arrays as ma

_STATE, _TRUTH, _REF = msgs.RigState.SUFFIX, msgs.RigTruth.SUFFIX, msgs.Reference.SUFFIX
_CMD = msgs.Command.SUFFIX
FRAME_TOPICS = (_STATE, _REF, _TRUTH, _CMD)
"""Topic suffixes a frame joins (events stay apart), besides every controller's telemetry."""


def in_frame(suffix: str) -> bool:
    """Whether a frame joins the topic of ``suffix``: one of FRAME_TOPICS or a telemetry."""
    return suffix in FRAME_TOPICS or suffix.startswith(msgs.TELEMETRY)


def frame_columns(suffixes: Iterable[str]) -> dict[str, frozenset[str]]:
    """The columns of a frame of the topics ``suffixes`` (those a frame joins), each with
    the topics it is read from: one for most, any of several for a telemetry term more than
    one controller declares, all of them for a derived column (``{j}_err_deg``: state and
    reference)."""
    given = [s for s in suffixes if in_frame(s) and s in msgs.REGISTRY]
    out: dict[str, frozenset[str]] = {"sample": frozenset()}
    for suffix in given:
        for name in _plan([suffix]).names:
            out[name] = out.get(name, frozenset()) | {suffix}
    for name, needs in _DERIVED:
        if all(n in given for n in needs):
            for joint_name in [name.format(j=j) for j in JOINTS] if "{j}" in name else [name]:
                out[joint_name] = frozenset(needs)
    return out


def frame_of_payloads(
    payloads: Mapping[str, Sequence[bytes]], dt: float, links: tuple[float, float]
) -> pd.DataFrame:
    """The frame of payloads as they came off the bus, by topic suffix (each a frame's topic,
    every payload well formed): a recorder's batch."""
    tables = {
        s: ma.Payloads((np.frombuffer(b"".join(p), np.uint8).reshape(len(p), -1),))
        for s, p in payloads.items()
        if p
    }
    return frame(tables, dt, links)


def term_column(joint: str, name: str, unit: str) -> str:
    """The frame column of a telemetry term: ``boom_p_v`` (p in V), ``arm_w1`` (no unit)."""
    tail = name_suffix(unit)
    return f"{joint}_{name}_{tail}" if tail else f"{joint}_{name}"


# (topic suffix, field, column ({j} joint, {i} 1-based index), scale, values per joint)
_COLUMNS: tuple[tuple[str, str, str, float, int], ...] = (
    (_STATE, "angle", "{j}_deg", DEG_PER_RAD, 1),
    (_STATE, "counts", "{j}_counts", 1.0, 1),
    (_REF, "angle", "{j}_ref_deg", DEG_PER_RAD, 1),
    (_REF, "rate", "{j}_ref_rate_deg_s", DEG_PER_RAD, 1),
    (_REF, "x", "ref_x_m", 1.0, 0),
    (_REF, "y", "ref_y_m", 1.0, 0),
    (_TRUTH, "angle", "{j}_true_deg", DEG_PER_RAD, 1),
    (_TRUTH, "rate", "{j}_rate_deg_s", DEG_PER_RAD, 1),
    (_TRUTH, "stroke", "{j}_stroke_mm", 1e3, 1),
    (_TRUTH, "pressure_a", "{j}_pressure_a_mpa", 1e-6, 1),
    (_TRUTH, "pressure_b", "{j}_pressure_b_mpa", 1e-6, 1),
    (_TRUTH, "motor_speed", "{j}_motor_rpm", RPM_PER_RAD_S, 1),
    (_TRUTH, "current", "{j}_current_a", 1.0, 1),
    (_TRUTH, "voltage", "{j}_voltage_v", 1.0, 1),
    (_CMD, "duty", "{j}_duty", 1.0, 1),
)
# (column, the topics it is computed from): {j}_err_deg = ref - encoder; x_m, y_m: FK of the encoder
_DERIVED: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("{j}_err_deg", (_STATE, _REF)),
    ("x_m", (_STATE,)),
    ("y_m", (_STATE,)),
)


def _join(samples: Mapping[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """The sorted union of the topics' sample indices, and each topic's rows in it (None
    where every topic has the same increasing samples: row i is message i).
    """
    first = next(iter(samples.values()), np.zeros(0, np.int64))
    if all(np.array_equal(first, s) for s in samples.values()) and bool(
        np.all(first[1:] > first[:-1])
    ):
        return first, None
    union = np.unique(np.concatenate(list(samples.values())))
    return union, {s: np.searchsorted(union, v) for s, v in samples.items()}


@dataclass(frozen=True, slots=True)
class _Plan:
    """How the frame's float64 block is filled: its columns (a telemetry term's may repeat:
    one row per topic, merged at the end), per topic the leaves read into which rows, and
    after the columns a row per telemetry topic that is not NaN where the topic has the
    sample (which controller ran it)."""

    names: tuple[str, ...]
    leaves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # suffix: offsets, codes, rows
    scales: dict[str, tuple[np.ndarray, np.ndarray]]  # suffix: rows, their unit factor (not 1)
    controllers: tuple[str, ...]  # the controller of each telemetry topic, in row order

    @property
    def rows(self) -> int:
        return len(self.names) + len(self.controllers)


def _plan(suffixes: Iterable[str]) -> _Plan:
    given = set(suffixes)
    telemetry = sorted(s for s in given if s.startswith(msgs.TELEMETRY) and s in msgs.REGISTRY)
    present = [s for s in FRAME_TOPICS if s in given] + telemetry
    names: list[str] = []
    leaves: dict[str, list[tuple[int, int, float, int]]] = {s: [] for s in present}
    for suffix, field, name, scale, per in _COLUMNS:
        if suffix in leaves:
            for k, (offset, code) in enumerate(ma.leaves(msgs.REGISTRY[suffix], field)):
                j, i = divmod(k, per) if per else (0, 0)
                leaves[suffix].append((offset, code, scale, len(names)))
                names.append(name.format(j=JOINTS[j], i=i + 1))
    for suffix in telemetry:
        for f in dataclasses.fields(msgs.REGISTRY[suffix])[3:]:  # after stamp, sample, error
            for j, (offset, code) in enumerate(ma.leaves(msgs.REGISTRY[suffix], f.name)):
                leaves[suffix].append((offset, code, 1.0, len(names)))
                names.append(term_column(JOINTS[j], f.name, f.metadata["unit"]))
    for name, needs in _DERIVED:
        if all(s in leaves for s in needs):
            names += [name.format(j=j) for j in JOINTS] if "{j}" in name else [name]
    for i, suffix in enumerate(telemetry):  # a presence row per telemetry topic
        at = ma.leaves(msgs.REGISTRY[suffix], "sample")[0]
        leaves[suffix].append((*at, 1.0, len(names) + i))
    arrays = {s: [np.array(v) for v in zip(*rows)] for s, rows in leaves.items() if rows}
    return _Plan(
        tuple(names),
        {s: (o, c, d) for s, (o, c, _, d) in arrays.items()},
        {s: (d[k != 1.0], k[k != 1.0]) for s, (_, _, k, d) in arrays.items()},
        tuple(s[len(msgs.TELEMETRY) :] for s in telemetry),
    )


class FrameBuilder:
    """The frame's float64 block, filled topic by topic (:meth:`read`, from any thread),
    then made into the frame once (:meth:`finish`)."""

    __slots__ = ("block", "plan", "samples")

    def __init__(self, counts: Mapping[str, int]) -> None:
        """``counts``: the messages of each topic, by suffix (those not of a frame: ignored)."""
        self.plan = _plan(counts)
        self.block = ma.fresh(
            (self.plan.rows, max((counts[s] for s in self.plan.leaves), default=0)), np.float64
        )
        self.samples = {s: np.empty(counts[s], np.int64) for s in self.plan.leaves}

    @property
    def topics(self) -> list[str]:
        """The suffixes of the frame's topics, most columns first."""
        return sorted(self.plan.leaves, key=lambda s: -len(self.plan.leaves[s][0]))

    def read(self, suffix: str, buf: np.ndarray, starts: np.ndarray, rows: slice) -> None:
        """Read the payloads of ``suffix`` at ``buf[starts]`` (uint8) as its messages ``rows``."""
        at = ma.leaves(msgs.REGISTRY[suffix], "sample")[0][0]
        block, samples = self.block[:, rows], self.samples[suffix][rows]
        ma.read_columns(buf, starts, *self.plan.leaves[suffix], at, block, samples)

    def finish(self, dt: float, links: tuple[float, float]) -> pd.DataFrame:
        """The frame: units scaled, topics joined by sample, derived columns added.

        ``dt``: sample time (s); ``links``: (l1, l2) link lengths (m) for the FK columns.
        """
        plan, block = self.plan, self.block
        for dest, factor in plan.scales.values():
            for r, k in zip(dest, factor):
                block[r] *= k
        sample, rows = _join(self.samples)
        if rows is not None:  # topics with other samples: place each topic's rows in the union
            joined = ma.fresh((plan.rows, len(sample)), np.float64)
            joined[:] = np.nan
            for suffix, r in rows.items():
                dest = plan.leaves[suffix][2]
                joined[dest[:, None], r[None, :]] = block[dest, : len(r)]
            block = joined
        columns = _merged(plan.names, block)
        col = dict(zip(plan.names, block))
        if "boom_err_deg" in col:
            for joint in JOINTS:
                np.subtract(
                    col[f"{joint}_ref_deg"], col[f"{joint}_deg"], out=col[f"{joint}_err_deg"]
                )
        if "x_m" in col:
            col["x_m"][:], col["y_m"][:] = fk(
                np.radians(col["boom_deg"]), np.radians(col["arm_deg"]), *links
            )
        df = pd.DataFrame(
            block[columns].T if columns is not None else block[: len(plan.names)].T,
            pd.Index(sample * dt, name="t_s"),
            list(dict.fromkeys(plan.names)),
            copy=False,
        )
        df.insert(0, "sample", sample)
        if plan.controllers:
            present = ~np.isnan(block[len(plan.names) :])
            codes = np.where(present.any(axis=0), present.argmax(axis=0), -1)
            df["controller"] = pd.Categorical.from_codes(codes, plan.controllers)
        df.attrs["sample_time_s"] = dt
        return df


def _merged(names: tuple[str, ...], block: np.ndarray) -> list[int] | None:
    """Merge the rows of a repeated column into its first (each fills the samples its topic
    has) and return the rows to keep, or None if no column repeats."""
    first: dict[str, int] = {}
    for r, name in enumerate(names):
        if name in first:
            np.copyto(block[first[name]], block[r], where=np.isnan(block[first[name]]))
        else:
            first[name] = r
    return None if len(first) == len(names) else list(first.values())


def frame(tables: Mapping[str, ma.Payloads], dt: float, links: tuple[float, float]) -> pd.DataFrame:
    """The joined frame (see the module docstring) of the payloads of each topic, by suffix.

    ``dt``: sample time (s); ``links``: (l1, l2) link lengths (m) for the FK columns.
    A sample index repeated within a topic keeps its last message.
    """
    builder = FrameBuilder({s: len(t) for s, t in tables.items()})

    def fill(suffix: str) -> None:
        start, rows = 0, tables[suffix]
        for b in rows.blocks:
            end = start + len(b)
            starts = np.arange(len(b), dtype=np.int64) * b.shape[1] + rows.skip
            builder.read(suffix, b.reshape(-1), starts, slice(start, end))
            start = end

    with ma.workers() as pool:
        list(pool.map(fill, builder.topics))
    return builder.finish(dt, links)


def sim_tables(result: SimResult) -> dict[str, np.ndarray]:
    """The messages of an in-process run as structured arrays of ``messages.dtype``, by topic
    suffix; each row is a valid CDR payload (``row.tobytes()``) with its stamp left zero.
    Each controller's telemetry has the rows of the samples it stepped; a plant without truth
    gives no truth topic.
    """
    n = len(result.measured)
    telemetry = {
        msgs.telemetry_type(t.controller, tuple((term.name, term.unit) for term in t.terms)): t
        for t in result.telemetry
        if t.stepped.any()
    }
    topics = [s for s in FRAME_TOPICS if s != _TRUTH or result.truth is not None]
    types = [msgs.REGISTRY[s] for s in topics] + list(telemetry)
    tables = {c.SUFFIX: np.zeros(n, msgs.dtype(c)) for c in types}
    for t in tables.values():
        t["sample"] = np.arange(n)
    ref = result.reference
    state, r = tables[_STATE], tables[_REF]
    state["sim_time"], state["angle"], state["counts"] = ref.t, result.measured, result.counts
    if result.truth is not None:  # a plant without truth: no truth topic
        for name, at in msgs.TRUTH_VALUES.items():
            tables[_TRUTH][name] = result.truth[:, at]
    r["angle"], r["rate"], r["x"], r["y"] = ref.angle, ref.rate, ref.x, ref.y
    tables[_CMD]["duty"] = result.duty
    error = ref.angle - result.measured
    for cls, t in telemetry.items():
        tel = tables[cls.SUFFIX]
        tel["error"] = error
        for i, term in enumerate(t.terms):
            tel[term.name] = t.values[:, :, i]
        tables[cls.SUFFIX] = tel[t.stepped]
    for t in tables.values():  # last: a copy of rows need not keep the bytes between fields
        t.view(np.uint8).reshape(len(t), -1)[:, : len(msgs.CDR_LE)] = np.frombuffer(
            msgs.CDR_LE, np.uint8
        )
    return tables


def frame_from_sim(result: SimResult, links: tuple[float, float]) -> pd.DataFrame:
    """The frame of an in-process run, as ``lab.analysis.load`` gives it for the run's recording.

    ``links``: (l1, l2), the run's link lengths (m), for the FK of the encoder angles (x_m, y_m).
    """
    tables = {s: ma.Payloads.of(t) for s, t in sim_tables(result).items()}
    return frame(tables, result.dt, links)


_UNITS = {"rad": "rad", "rad/s": "rad_s", "m": "m", "s": "s", "Pa": "pa", "A": "a", "V": "v"}


def topic_frame(data: ma.TopicArrays) -> pd.DataFrame:
    """One topic apart: ``log_time``, ``publish_time`` (int64 ns, receive time and message
    stamp), ``sequence``, ``stamp_ns``, then the message fields with SI units in the names:
    ``angle_boom_rad``, ``weights_arm_2``, ``kind``...
    """
    heads = data.heads()
    cols: dict[str, Any] = {
        "log_time": heads[:, 1],
        "publish_time": heads[:, 2],
        "sequence": heads[:, 0],
    }
    if data.messages:
        cols["stamp_ns"] = [msgs.stamp_to_ns(m.stamp) for m in data.messages]
        for f in dataclasses.fields(data.cls)[1:]:
            cols[f.name] = [getattr(m, f.name) for m in data.messages]
    elif len(data):
        cols |= _flatten(data.cls, data.values())
    return pd.DataFrame(cols)


def _flatten(cls: type[msgs.Message], values: np.ndarray) -> dict[str, np.ndarray]:
    """A column per scalar: ``stamp_ns``, then each leaf of ``messages.leaf_names`` with the
    unit of its field as a tail (``angle_boom`` in rad: ``angle_boom_rad``)."""
    names = iter(msgs.leaf_names(cls))
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(cls):
        col = values[f.name]
        if f.name == "stamp":
            out["stamp_ns"] = col["sec"].astype(np.int64) * msgs.NS_PER_S + col["nanosec"]
            for _ in col.dtype.names:  # stamp_sec, stamp_nanosec
                next(names)
            continue
        unit = _UNITS.get(f.metadata["unit"].split(",")[0].strip())
        tail = f"_{unit}" if unit else ""
        if col.ndim == 1:
            out[next(names) + tail] = col.astype(np.int64 if col.dtype.kind in "iu" else np.float64)
        else:
            for k in range(col.shape[1]):
                out[next(names) + tail] = np.ascontiguousarray(col[:, k])
    return out
