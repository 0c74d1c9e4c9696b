"""Recordings and in-process runs as pandas DataFrames, and the metrics of a run.

``load(path)`` gives one row per sample index, indexed by sim time in s (``t_s``), with
the columns :mod:`lab.analysis.frames` describes; :func:`frame_from_sim` builds the same frame from
a SimResult through the same code (:func:`frame`), so reports and comparisons have one path.

Speed (bench/load_speed.py): a finished, indexed recording goes straight from its chunks
into the frame (:func:`lab.recording.arrays.open_indexed`), each chunk's payloads read into the
frame's one float64 block while the chunk is hot. Any other file (truncated, unindexed,
damaged) takes :func:`scan_file`, which packs each topic's messages first, then the same
reading.
"""

from __future__ import annotations

import json
import math
import tomllib
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lab.analysis.frames import (
    FRAME_TOPICS,
    FrameBuilder,
    frame,
    frame_from_sim,
    sim_tables,
    topic_frame,
)
from lab.core import JOINTS
from lab.core import messages as msgs
from lab.core.kinematics import L1_M, L2_M
from lab.core.metrics import tracking
from lab.errors import LabError
from lab.recording import RecordingError, Summary, TruncatedRecordingWarning
from lab.recording.arrays import Payloads, Scan, TopicArrays, open_indexed, parse_topic, scan_file

__all__ = [
    "DEFAULT_SAMPLE_TIME_S",
    "FRAME_TOPICS",
    "L1_M",
    "L2_M",
    "SETTLING_BAND",
    "STEP_COLUMNS",
    "AnalysisError",
    "Payloads",
    "frame",
    "frame_from_sim",
    "info",
    "is_stepwise",
    "load",
    "load_topics",
    "load_with_info",
    "metrics",
    "sample_time",
    "scan_file",
    "sim_tables",
    "step_metrics",
]

DEFAULT_SAMPLE_TIME_S = 1e-3  # the paper's T, for a recording that does not say
SETTLING_BAND = (0.02, 0.2)  # settled: within max(2 % of the step, 0.2 deg) of the target


class AnalysisError(LabError, ValueError):
    """A frame lacks what an analysis needs (columns, samples)."""


# ---- reading ----------------------------------------------------------------------------


def _load_indexed(
    path: str | Path, topics: Iterable[str] | None, rig_name: str | None
) -> pd.DataFrame | None:
    """load() of a finished, indexed, intact recording, or None for any other.

    The MessageIndex records after each chunk give every topic's message count per chunk,
    so each chunk's payloads are read into their final rows of the frame while the chunk
    is hot, in two worker threads, with no copy of the messages in between.
    """
    found = open_indexed(path)
    if found is None:
        return None
    run = _run(found.metadata)
    rig_name = _pick_rig(found.path, found.channels.values(), run, rig_name)
    try:
        dt = float(run["sample_time_s"])
    except (KeyError, ValueError):
        return None  # the scan infers T from the rig state
    if rig_name is None or not (dt > 0 and math.isfinite(dt)):
        return None
    suffixes = _chosen(set(found.channels.values()), rig_name, topics)
    chosen = {c: suffixes[t] for c, t in found.channels.items() if t in suffixes}  # channel: suffix
    if len(set(chosen.values())) < len(chosen):
        return None  # a topic on several channels
    builder = FrameBuilder({s: found.count(c) for c, s in chosen.items()})

    def read(channel: int, buf: np.ndarray, starts: np.ndarray, rows: slice) -> None:
        builder.read(chosen[channel], buf, starts, rows)

    if not found.read({c: msgs.REGISTRY[s] for c, s in chosen.items()}, read):
        return None
    return builder.finish(dt, _links(run))


def _read(path: str | Path, rig_name: str | None = None) -> tuple[Scan, str | None]:
    """Scan a recording, warning once about damage; and the rig whose topics to join."""
    scan = scan_file(path)
    if scan.problems:
        warnings.warn(
            f"{scan.path}: {'; '.join(scan.problems)}; read {scan.message_count} intact "
            "messages (`lab recover` rebuilds an indexed file)",
            TruncatedRecordingWarning,
            stacklevel=3,
        )
    return scan, _pick_rig(scan.path, scan.topics, _run(scan.metadata), rig_name)


def _pick_rig(
    path: Path, topics: Iterable[str], run: Mapping[str, str], rig_name: str | None
) -> str | None:
    """The rig asked for, else the run metadata's, else the only one (None: no topic of ours)."""
    rigs = sorted({r for r, _ in map(parse_topic, topics) if r is not None})
    rig_name = rig_name or run.get("rig") or (rigs[0] if len(rigs) == 1 else None)
    if rig_name is None and rigs:
        raise RecordingError(f"{path} holds several rigs {rigs}: choose one with rig=")
    return rig_name


def _chosen(
    topics: Iterable[str], rig_name: str | None, wanted: Iterable[str] | None
) -> dict[str, str]:
    """The topics of the frame, ``{topic: suffix}``: the rig's, narrowed to ``wanted``
    (suffixes or full keys)."""
    keep = None if wanted is None else set(wanted)
    out = {}
    for topic in topics:
        r, cls = parse_topic(topic)
        if r == rig_name and cls is not None and cls.SUFFIX in FRAME_TOPICS:
            if keep is None or topic in keep or cls.SUFFIX in keep:
                out[topic] = cls.SUFFIX
    return out


def _run(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, str]:
    return dict(metadata.get("run", {}))


def _config(run: Mapping[str, str]) -> dict[str, Any] | None:
    """The run's resolved configuration: its ``config_json`` (or ``config_toml``) record."""
    try:
        if "config_json" in run:
            config = json.loads(run["config_json"])
        else:
            config = tomllib.loads(run["config_toml"])
    except (KeyError, ValueError):
        return None
    return config if isinstance(config, dict) else None


def _links(run: Mapping[str, str]) -> tuple[float, float]:
    """Link lengths l1, l2 (m) from the run's configuration, else the paper's."""
    try:
        links = (_config(run) or {})["rig"]["links"]
        return float(links["boom_length_m"]), float(links["arm_length_m"])
    except (KeyError, TypeError, ValueError):
        return L1_M, L2_M


def _sample_time(run: Mapping[str, str], state: TopicArrays | None) -> float:
    """T in s: the run metadata's, else from the rig state's sim time, else the paper's 1 ms."""
    try:
        dt = float(run["sample_time_s"])
        if dt > 0 and math.isfinite(dt):
            return dt
    except (KeyError, ValueError):
        pass
    if state is not None and len(state) > 1:
        rows = state.rows
        ends = msgs.decode_many(
            msgs.RigState,
            np.concatenate([rows.blocks[0][:1, rows.skip :], rows.blocks[-1][-1:, rows.skip :]]),
        )
        span = float(ends["sample"][1]) - float(ends["sample"][0])
        if span > 0:
            return float(ends["sim_time"][1] - ends["sim_time"][0]) / span
    return DEFAULT_SAMPLE_TIME_S


def _frame_of(
    scan: Scan, rig_name: str | None, topics: Iterable[str] | None = None
) -> pd.DataFrame:
    chosen = {s: scan.topics[t] for t, s in _chosen(scan.topics, rig_name, topics).items()}
    run = _run(scan.metadata)
    tables = {s: d.rows for s, d in chosen.items()}
    return frame(tables, _sample_time(run, chosen.get(msgs.RigState.SUFFIX)), _links(run))


def load(
    path: str | Path, topics: Iterable[str] | None = None, rig: str | None = None
) -> pd.DataFrame:
    """The recording at ``path`` as one frame: a row per sample index, index ``t_s`` (s).

    ``topics`` limits the joined topics (suffixes such as ``"rig/state"``, or full keys);
    ``rig`` picks the rig of a multi-rig file (default: the run metadata's, or the only one).
    A truncated or damaged file gives every intact message and a TruncatedRecordingWarning.
    """
    fast = _load_indexed(path, topics, rig)
    if fast is not None:
        return fast
    scan, rig_name = _read(path, rig)
    return _frame_of(scan, rig_name, topics)


def load_topics(path: str | Path) -> dict[str, pd.DataFrame]:
    """Every topic apart, by channel topic (the full key), as :func:`lab.analysis.frames.topic_frame`
    gives it: ``log_time``, ``publish_time`` (int64 ns), ``sequence``, ``stamp_ns``, then the
    message fields with SI units in the names: ``angle_boom_rad``, ``weights_arm_2``, ``kind``...
    """
    scan, _ = _read(path)
    return {topic: topic_frame(data) for topic, data in scan.topics.items()}


# ---- metrics ----------------------------------------------------------------------------


def _errors(df: pd.DataFrame) -> np.ndarray:
    """(n, 2) boom and arm errors in deg, rows where either is NaN left out."""
    cols = [f"{j}_err_deg" for j in JOINTS]
    missing = [c for c in cols if c not in df]
    if missing:
        raise AnalysisError(
            f"no {', '.join(missing)}: the frame needs rig/state and trajectory/reference"
        )
    err = df[cols].to_numpy()
    err = err[~np.isnan(err).any(axis=1)]
    if not len(err):
        raise AnalysisError("no sample has both a reference and an encoder angle")
    return err


def sample_time(df: pd.DataFrame) -> float:
    """T in s: ``df.attrs["sample_time_s"]``, else the median step of the time index."""
    dt = df.attrs.get("sample_time_s")
    if dt:
        return float(dt)
    if len(df) < 2:
        return DEFAULT_SAMPLE_TIME_S
    return float(np.median(np.diff(df.index.to_numpy(np.float64))))


def metrics(df: pd.DataFrame) -> pd.DataFrame:
    """Tracking metrics per joint (rows boom, arm), as ``lab sim`` and ``lab up`` print them:
    max_abs_error_deg, rms_error_deg, iae_deg_s (sum |e| T) and p2p_error_deg, from
    lab.core.metrics.tracking over the rows that have both a reference and an encoder angle.
    """
    result = tracking(_errors(df), sample_time(df))
    return pd.DataFrame([result[j].as_dict() for j in JOINTS], pd.Index(JOINTS, name="joint"))


STEP_COLUMNS = (
    "t_s",
    "from_deg",
    "to_deg",
    "rise_time_s",
    "overshoot_deg",
    "overshoot_pct",
    "settling_time_s",
    "final_error_deg",
)


def is_stepwise(df: pd.DataFrame) -> bool:
    """Whether the reference is piecewise constant: it changes on at most 1 % of the samples
    (a step table), not on nearly every one (a circle, ramps)."""
    if any(f"{j}_ref_deg" not in df for j in JOINTS):
        return False
    ref = df[[f"{j}_ref_deg" for j in JOINTS]].dropna().to_numpy()
    changes = int(np.count_nonzero(np.any(ref[1:] != ref[:-1], axis=1)))
    return 0 < changes <= 0.01 * len(ref)


def step_metrics(df: pd.DataFrame) -> pd.DataFrame:
    """Response to each step of a stepwise reference, per joint (index joint, step 1..).

    A step starts at a sample whose reference differs from the one before (the first row
    is the initial hold, not a step) and lasts until the joint's next step or the end. With
    y0 the encoder angle at its start, r the new reference and A = r - y0:

    - rise_time_s: 10-90 %: from the first sample with (y - y0)/A >= 0.1 to the first with
      >= 0.9 (NaN if it never gets there)
    - overshoot_deg: max(0, max over the step of (y - r) sign A); overshoot_pct: of |A|
    - settling_time_s: from the step to the first sample after which |y - r| stays within
      max(2 % of |A|, 0.2 deg) until the step ends (NaN if the last sample is outside)
    - final_error_deg: r - y at the step's last sample

    Empty (with these columns) when the reference is not stepwise (:func:`is_stepwise`).
    """
    index = pd.MultiIndex.from_arrays([[], []], names=["joint", "step"])
    if not is_stepwise(df):
        return pd.DataFrame(columns=list(STEP_COLUMNS), index=index, dtype=float)
    rows: list[tuple[float, ...]] = []
    keys: list[tuple[str, int]] = []
    for joint in JOINTS:
        part = df[[f"{joint}_ref_deg", f"{joint}_deg"]].dropna()
        t, r, y = part.index.to_numpy(np.float64), *part.to_numpy().T
        starts = np.flatnonzero(r[1:] != r[:-1]) + 1
        for k, (k0, k1) in enumerate(zip(starts, [*starts[1:], len(r)]), 1):
            keys.append((joint, k))
            rows.append((t[k0], r[k0 - 1], r[k0], *_step(t[k0:k1] - t[k0], r[k0], y[k0:k1])))
    return pd.DataFrame(
        rows, pd.MultiIndex.from_tuples(keys, names=["joint", "step"]), list(STEP_COLUMNS)
    )


def _step(t: np.ndarray, target: float, y: np.ndarray) -> tuple[float, ...]:
    """rise time, overshoot (deg, %), settling time and final error of one step response."""
    amplitude = target - y[0]
    size = abs(amplitude)
    rise = overshoot = pct = math.nan
    if size > 0:
        progress = (y - y[0]) / amplitude
        reach = [np.flatnonzero(progress >= level) for level in (0.1, 0.9)]
        if all(len(x) for x in reach):
            rise = float(t[reach[1][0]] - t[reach[0][0]])
        overshoot = max(0.0, float(np.max((y - target) * np.sign(amplitude))))
        pct = 100.0 * overshoot / size
    outside = np.flatnonzero(np.abs(y - target) > max(SETTLING_BAND[0] * size, SETTLING_BAND[1]))
    if not len(outside):
        settling = 0.0
    elif outside[-1] == len(y) - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    return rise, overshoot, pct, settling, float(target - y[-1])


# ---- info -------------------------------------------------------------------------------


def _number(v: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, NaN and infinities as None."""
    v = v.item() if isinstance(v, np.generic) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _topic_info(data: TopicArrays, heads: np.ndarray, dt: float) -> dict[str, Any]:
    n = len(heads)
    span_s = float(heads[:, 1].max() - heads[:, 1].min()) / 1e9 if n else 0.0
    out: dict[str, Any] = {
        "type": data.cls.NAME,
        "count": n,
        "rate_hz": (n - 1) / span_s if n > 1 and span_s > 0 else None,
    }
    if data.cls.ENCODING == "cdr" and n:
        s = heads[:, 3]
        d = np.diff(s)
        out |= {
            "first_sample": int(s[0]),
            "last_sample": int(s[-1]),
            "sim_rate_hz": (n - 1) / ((s[-1] - s[0]) * dt) if s[-1] > s[0] else None,
            "gaps": int(np.count_nonzero(d > 1)),
            "missing": int(np.sum(d[d > 1] - 1)),
            "backwards": int(np.count_nonzero(d <= 0)),
        }
    return out


def info(path: str | Path) -> dict[str, Any]:
    """What ``lab info`` prints, JSON-ready: file, duration, topics with counts, rates and
    sample-index gaps, events, the run and recorder metadata, and the tracking metrics.

    Durations and rates: ``duration_s`` is sim time, first to last sample, ``wall_duration_s``
    and ``rate_hz`` come from the receive (log) times. Metrics and steps need rig/state and
    trajectory/reference, else they are None.
    """
    return load_with_info(path)[1]


def load_with_info(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """:func:`load` and :func:`info` of one recording, from one pass over the file."""
    scan, rig_name = _read(path)
    df = _frame_of(scan, rig_name)
    return df, _describe(scan, rig_name, df)


def _describe(scan: Scan, rig_name: str | None, df: pd.DataFrame) -> dict[str, Any]:
    run = _run(scan.metadata)
    dt = sample_time(df)
    heads = {t: d.heads() for t, d in scan.topics.items()}
    topics: dict[str, Any] = {t: _topic_info(d, heads[t], dt) for t, d in scan.topics.items()}
    topics |= {t: {"type": None, "count": c} for t, c in scan.foreign.items()}
    logs = [h[:, 1] for h in heads.values() if len(h)]
    wall = (max(x.max() for x in logs) - min(x.min() for x in logs)) / 1e9 if logs else 0.0
    events = [
        {"t_s": m.sample * dt, "daemon": m.daemon, "kind": m.kind, "detail": m.detail}
        for d in scan.topics.values()
        for m in d.messages
    ]
    summary = scan.metadata.get("summary")
    try:
        recorder = Summary.from_metadata(summary) if summary else None
    except (ValueError, TypeError):
        recorder = None
    result: dict[str, Any] = {
        "path": str(scan.path),
        "size_bytes": scan.size,
        "complete": scan.complete,
        "problems": scan.problems,
        "rig": rig_name,
        "samples": len(df),
        "sample_time_s": dt,
        "duration_s": len(df) and float(df.index[-1] - df.index[0]),
        "wall_duration_s": float(wall),
        "topics": topics,
        "events": events,
        "run": {
            k: _json_or_text(v) for k, v in run.items() if k not in ("config_json", "config_toml")
        },
        "config": _config(run),
        "attachments": scan.attachments,
        "recorder": None
        if recorder is None
        else {
            "rejected": recorder.rejected,
            "malformed": {t: s.malformed for t, s in recorder.topics.items() if s.malformed},
        },
        "metrics": None,
        "steps": None,
    }
    try:
        result["metrics"] = metrics(df).to_dict("index")
    except AnalysisError:
        return _clean(result)
    steps = step_metrics(df)
    if len(steps):
        result["steps"] = [{"joint": j, "step": k, **row} for (j, k), row in steps.iterrows()]
    return _clean(result)


def _json_or_text(text: str) -> Any:
    """A metadata value: decoded if it holds a JSON object or array (``versions``), else as is."""
    if text[:1] in "{[":
        try:
            return json.loads(text)
        except ValueError:
            pass
    return text


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return _number(v)
