"""What ``lab info`` prints about a recording (:func:`info`), JSON-ready."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pandas as pd

from lab.analysis.reading import (
    frame_of,
    pick_rig,
    run_config,
    run_metadata,
    scan_recording,
    scan_runs,
)
from lab.analysis.steps import step_metrics
from lab.analysis.tracking import AnalysisError, metrics, sample_time
from lab.core import durations
from lab.core.messages import EventKind
from lab.recording import Summary
from lab.recording.arrays import Scan, TopicArrays
from lab.recording.segments import Sources

__all__ = ["info", "load_with_info"]


def info(path: Sources) -> dict[str, Any]:
    """What ``lab info`` prints, JSON-ready: file, duration, topics with counts, rates and
    sample-index gaps, events, the run and recorder metadata, and the tracking metrics.

    ``samples`` counts the samples with a rig state (the other topics' counts are theirs:
    the reference runs ahead of it). Durations and rates: ``duration_s`` is sim time, first
    to last of those samples, ``wall_duration_s``
    and ``rate_hz`` come from the receive (log) times. Metrics and steps need rig/state and
    trajectory/reference, else they are None. Segments are joined (see :func:`lab.load`);
    their samples are counted once, in sample order. Files of several runs give
    ``{"runs": [...]}``, each run's info apart, in the order their first files come.
    """
    runs = scan_runs(path)
    described = [_described(scan) for scan in runs]
    return described[0] if len(described) == 1 else {"runs": described}


def _described(scan: Scan) -> dict[str, Any]:
    rig_name = pick_rig(scan.path, scan.topics, run_metadata(scan.metadata), None)
    return _describe(scan, rig_name, frame_of(scan, rig_name))


def load_with_info(path: Sources) -> tuple[pd.DataFrame, dict[str, Any]]:
    """:func:`lab.analysis.load` and :func:`info` of one recording, from one pass over the file."""
    scan, rig_name = scan_recording(path)
    df = frame_of(scan, rig_name)
    return df, _describe(scan, rig_name, df)


def _topic_info(
    data: TopicArrays, heads: np.ndarray, dt: float, joined: bool, firsts: np.ndarray
) -> dict[str, Any]:
    """A topic's counts, rates and gaps; ``firsts``: the first sample of each trigger window,
    in order (the samples between windows were left out, not lost)."""
    if joined and data.cls.ENCODING == "cdr":  # segments may overlap: each sample once, in order
        heads = heads[np.unique(heads[:, 3], return_index=True)[1]]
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
        if len(firsts):  # a gap from one window into the next is no gap
            d = d[np.diff(np.searchsorted(firsts, s, side="right")) == 0]
        out |= {
            "first_sample": int(s[0]),
            "last_sample": int(s[-1]),
            "sim_rate_hz": (n - 1) / ((s[-1] - s[0]) * dt) if s[-1] > s[0] else None,
            "gaps": int(np.count_nonzero(d > 1)),
            "missing": int(np.sum(d[d > 1] - 1)),
            "backwards": int(np.count_nonzero(d <= 0)),
        }
    return out


def _describe(scan: Scan, rig_name: str | None, df: pd.DataFrame) -> dict[str, Any]:
    run = run_metadata(scan.metadata)
    dt = sample_time(df)
    heads = {t: d.heads() for t, d in scan.topics.items()}
    joined = bool(scan.parts)
    windows = sorted(
        (w for w in map(_window, scan.windows) if w is not None), key=lambda w: w["first_sample"]
    )
    firsts = np.array([w["first_sample"] for w in windows], np.int64)
    topics: dict[str, Any] = {
        t: _topic_info(d, heads[t], dt, joined, firsts) for t, d in scan.topics.items()
    }
    topics |= {t: {"type": None, "count": c} for t, c in scan.foreign.items()}
    logs = [h[:, 1] for h in heads.values() if len(h)]
    wall = (max(x.max() for x in logs) - min(x.min() for x in logs)) / 1e9 if logs else 0.0
    events = [
        {"t_s": m.sample * dt, "daemon": m.daemon, "kind": m.kind, "detail": m.detail}
        for d in scan.topics.values()
        for m in d.messages
    ]
    finished = {e["daemon"]: e["detail"] for e in events if e["kind"] == EventKind.FINISHED}
    malformed = {e["daemon"]: e["detail"] for e in events if e["kind"] == EventKind.MALFORMED}
    malformed |= {d: f["malformed"] for d, f in finished.items() if "malformed" in f}
    measured = df[df["boom_deg"].notna()] if "boom_deg" in df else df  # what the rig measured
    summary = scan.metadata.get("summary")
    try:
        recorder = Summary.from_metadata(summary) if summary else None
    except (ValueError, TypeError):
        recorder = None
    result: dict[str, Any] = {
        "path": str(scan.path),
        "segments": [str(p) for p in scan.parts] or [str(scan.path)],
        "size_bytes": scan.size,
        "complete": scan.complete,
        "problems": scan.problems,
        "rig": rig_name,
        "samples": len(measured),
        "sample_time_s": dt,
        "duration_s": len(measured) and float(measured.index[-1] - measured.index[0]),
        "wall_duration_s": float(wall),
        "topics": topics,
        "events": events,
        "run": {
            k: _json_or_text(v) for k, v in run.items() if k not in ("config_json", "config_toml")
        },
        "config": run_config(run),
        "attachments": scan.attachments,
        "windows": windows,
        "recorder": None
        if recorder is None
        else {
            "rejected": recorder.rejected,
            "malformed": {t: s.malformed for t, s in recorder.topics.items() if s.malformed},
        },
        "malformed": malformed,  # daemon: topic: publisher: payloads it refused
        "loop": durations.loop(finished["device"], finished.get("controller", {}))
        if "device" in finished
        else None,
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


def _window(record: dict[str, str]) -> dict[str, Any] | None:
    """A trigger window's record as numbers: samples, seconds, and the triggers' texts (None
    if it is not one: a damaged record)."""
    try:
        samples = {k: int(record[k]) for k in ("first_sample", "last_sample", "trigger_sample")}
        seconds = {k: float(record[k]) for k in ("pre_s", "post_s")}
        return {**samples, **seconds, "triggers": list(json.loads(record["triggers"]))}
    except (KeyError, ValueError, TypeError):
        return None


def _json_or_text(text: str) -> Any:
    """A metadata value: decoded if it holds a JSON object or array (``versions``), else as is."""
    if text[:1] in "{[":
        try:
            return json.loads(text)
        except ValueError:
            pass
    return text


def _number(v: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, NaN and infinities as None."""
    v = v.item() if isinstance(v, np.generic) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return _number(v)
