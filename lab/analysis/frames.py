"""The per-sample frame of a run (pandas), from payload tables or an in-process SimResult.

A frame has one row per sample index k, indexed by sim time t = k T in s (``t_s``), one
column per signal with its unit in the name, degrees where the paper uses degrees:

- ``sample``; rig/state: ``{j}_deg`` (encoder angle), ``{j}_counts``
- trajectory/reference: ``{j}_ref_deg``, ``{j}_ref_rate_deg_s``, ``ref_x_m``, ``ref_y_m``;
  with the state also ``{j}_err_deg`` = ref - encoder, and ``x_m``, ``y_m``: FK of the encoder
- rig/truth: ``{j}_true_deg``, ``{j}_rate_deg_s``, ``{j}_stroke_mm``, ``{j}_pressure_a_mpa``,
  ``{j}_pressure_b_mpa``, ``{j}_motor_rpm``, ``{j}_current_a``, ``{j}_voltage_v``
- controller/command: ``{j}_duty``; controller/telemetry: ``{j}_p_v``, ``{j}_i_v``,
  ``{j}_d_v``, ``{j}_fuzzy``, ``{j}_w1`` .. ``{j}_w3``, ``{j}_u_v``; ``controller``
  (categorical pid/fpid/fn, from the command, else telemetry)

with j in (boom, arm). A sample a topic lacks is NaN in its columns. ``df.attrs`` holds
``sample_time_s``. Every frame is built by :class:`FrameBuilder`: the payloads are read, at
the field offsets of ``messages.dtype``, into the frame's one float64 block
(:func:`lab.recording.arrays.read_columns`), so recordings and in-process runs take one path.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lab.core import JOINTS
from lab.core import messages as msgs
from lab.core.kinematics import fk
from lab.core.loop import SimResult
from lab.core.units import DEG_PER_RAD, RPM_PER_RAD_S
from lab.recording import arrays as ma

CONTROLLERS = tuple(msgs.CONTROLLER_CODES)  # category i has code i

_STATE, _TRUTH, _REF = msgs.RigState.SUFFIX, msgs.RigTruth.SUFFIX, msgs.Reference.SUFFIX
_CMD, _TEL = msgs.Command.SUFFIX, msgs.Telemetry.SUFFIX
FRAME_TOPICS = (_STATE, _REF, _TRUTH, _CMD, _TEL)
"""Topic suffixes a frame joins (events stay apart)."""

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
    (_TEL, "p", "{j}_p_v", 1.0, 1),
    (_TEL, "i", "{j}_i_v", 1.0, 1),
    (_TEL, "d", "{j}_d_v", 1.0, 1),
    (_TEL, "fuzzy", "{j}_fuzzy", 1.0, 1),
    (_TEL, "weights", "{j}_w{i}", 1.0, 3),
    (_TEL, "voltage", "{j}_u_v", 1.0, 1),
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
    """How the frame's float64 block is filled: its columns, and per topic the leaves read
    into which rows (a last row, out of the frame, holds the controller code)."""

    names: tuple[str, ...]
    leaves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # suffix: offsets, codes, rows
    scales: dict[str, tuple[np.ndarray, np.ndarray]]  # suffix: rows, their unit factor (not 1)
    source: str | None  # the topic the controller code comes from

    @property
    def rows(self) -> int:
        return len(self.names) + (self.source is not None)


def _plan(suffixes: Iterable[str]) -> _Plan:
    present = [s for s in FRAME_TOPICS if s in set(suffixes)]
    names: list[str] = []
    leaves: dict[str, list[tuple[int, int, float, int]]] = {s: [] for s in present}
    for suffix, field, name, scale, per in _COLUMNS:
        if suffix in leaves:
            for k, (offset, code) in enumerate(ma.leaves(msgs.REGISTRY[suffix], field)):
                j, i = divmod(k, per) if per else (0, 0)
                leaves[suffix].append((offset, code, scale, len(names)))
                names.append(name.format(j=JOINTS[j], i=i + 1))
    for name, needs in _DERIVED:
        if all(s in leaves for s in needs):
            names += [name.format(j=j) for j in JOINTS] if "{j}" in name else [name]
    source = next((s for s in (_CMD, _TEL) if s in leaves), None)
    if source is not None:  # (controller is a uint8)
        leaves[source].append((*ma.leaves(msgs.REGISTRY[source], "controller")[0], 1.0, len(names)))
    arrays = {s: [np.array(v) for v in zip(*rows)] for s, rows in leaves.items()}
    return _Plan(
        tuple(names),
        {s: (o, c, d) for s, (o, c, _, d) in arrays.items()},
        {s: (d[k != 1.0], k[k != 1.0]) for s, (_, _, k, d) in arrays.items()},
        source,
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
            block[: len(plan.names)].T,
            pd.Index(sample * dt, name="t_s"),
            list(plan.names),
            copy=False,
        )
        df.insert(0, "sample", sample)
        if plan.source is not None:
            code = block[len(plan.names)]
            bad = np.isnan(code) | (code >= len(CONTROLLERS))
            codes = np.where(bad, -1, np.nan_to_num(code)).astype(np.int64)
            df["controller"] = pd.Categorical.from_codes(codes, CONTROLLERS)
        df.attrs["sample_time_s"] = dt
        return df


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
    """
    n = len(result.measured)
    tables = {s: np.zeros(n, msgs.dtype(msgs.REGISTRY[s])) for s in FRAME_TOPICS}
    for t in tables.values():
        t.view(np.uint8).reshape(n, -1)[:, : len(msgs.CDR_LE)] = np.frombuffer(
            msgs.CDR_LE, np.uint8
        )
        t["sample"] = np.arange(n)
    ref = result.reference
    state, truth, r, tel = tables[_STATE], tables[_TRUTH], tables[_REF], tables[_TEL]
    state["sim_time"], state["angle"], state["counts"] = ref.t, result.measured, result.counts
    for name, at in msgs.TRUTH_VALUES.items():
        truth[name] = result.truth[:, at]
    r["angle"], r["rate"], r["x"], r["y"] = ref.angle, ref.rate, ref.x, ref.y
    code = msgs.CONTROLLER_CODES.get(result.controller, msgs.OTHER)
    tables[_CMD]["duty"], tables[_CMD]["controller"] = result.duty, code
    tel["controller"], tel["error"] = code, ref.angle - result.measured
    at = {t.name: i for i, t in enumerate(result.telemetry)}
    for field, names in msgs.TELEMETRY_TERMS.items():
        for k, name in enumerate(names):
            if name in at:
                tel[field][:, k :: len(names)] = result.terms[:, :, at[name]]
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
