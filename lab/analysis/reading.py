"""Recordings as frames: :func:`load` (the joined frame) and :func:`load_topics` (each apart).

A finished, indexed recording goes straight from its chunks into the frame
(:func:`lab.recording.arrays.open_indexed`), each chunk's payloads read into the frame's one
float64 block while the chunk is hot. Any other file (truncated, unindexed, damaged) takes
:func:`lab.recording.arrays.scan_file`, which packs each topic's messages first, then the
same reading. The run metadata gives the rig, the sample time and the link lengths; a run
that does not say gets the default configuration's (:mod:`lab.analysis.defaults`).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from lab.analysis.defaults import default_links, default_sample_time
from lab.analysis.frames import FrameBuilder, frame, in_frame, topic_frame
from lab.core import messages as msgs
from lab.recording import RecordingError, warn_damaged
from lab.recording.arrays import (
    Scan,
    TopicArrays,
    join_scans,
    open_indexed,
    parse_topic,
    scan_file,
)
from lab.recording.segments import Sources, sources

__all__ = ["load", "load_topics"]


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
    run = run_metadata(found.metadata)
    rig_name = pick_rig(found.path, found.channels.values(), run, rig_name)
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


def scan_recording(path: Sources, rig_name: str | None = None) -> tuple[Scan, str | None]:
    """Scan a recording (its segments joined), warning once about damage; and the rig whose
    topics to join. RecordingError if a file holds nothing readable (no message, no
    metadata), or if the files hold more than one run (:func:`scan_runs` takes them apart).
    """
    runs = scan_runs(path)
    if len(runs) > 1:
        listed = "; ".join(f"{_run_key(s)[:16]} ({_files(s)})" for s in runs)
        raise RecordingError(
            f"the files given hold {len(runs)} runs: {listed}; give one run's files"
            " (lab.load(files, runs='concat') stacks them with a run column)"
        )
    scan = runs[0]
    return scan, pick_rig(scan.path, scan.topics, run_metadata(scan.metadata), rig_name)


def scan_runs(path: Sources) -> list[Scan]:
    """Each run among the files of ``path``, its segments joined in segment order, in the
    order the runs' first files come; a file's run is its ``run_id`` (a recording from
    before run ids: its whole run metadata). Warns once per run about damage."""
    groups: dict[str, list[Scan]] = {}
    for p in sources(path):
        s = scan_file(p)
        if s.problems and not (s.message_count or s.metadata):
            raise RecordingError(f"{s.path}: nothing readable ({s.problems[0]})")
        groups.setdefault(_run_key(s), []).append(s)
    runs = [join_scans(g) for g in groups.values()]
    for scan in runs:
        if scan.problems:
            warn_damaged(scan.path, scan.problems, scan.message_count, stacklevel=4)
    return runs


def _run_key(scan: Scan) -> str:
    run = run_metadata(scan.metadata)
    return run.get("run_id") or json.dumps(run, sort_keys=True)


def _files(scan: Scan) -> str:
    names = [p.name for p in scan.parts or (scan.path,)]
    return names[0] if len(names) == 1 else f"{names[0]} and {len(names) - 1} more"


def pick_rig(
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
        if r != rig_name or cls is None or not in_frame(cls.SUFFIX):
            continue
        if keep is None or topic in keep or cls.SUFFIX in keep:
            out[topic] = cls.SUFFIX
    return out


def run_metadata(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, str]:
    """The recording's ``run`` metadata record (empty if it has none)."""
    return dict(metadata.get("run", {}))


def run_config(run: Mapping[str, str]) -> dict[str, Any] | None:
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
    """Link lengths l1, l2 (m) from the run's configuration, else the default configuration's."""
    try:
        links = (run_config(run) or {})["rig"]["links"]
        return float(links["boom_length_m"]), float(links["arm_length_m"])
    except (KeyError, TypeError, ValueError):
        return default_links()


def _sample_time(run: Mapping[str, str], state: TopicArrays | None) -> float:
    """T in s: the run metadata's, else from the rig state's sim time, else the default
    configuration's."""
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
    return default_sample_time()


def frame_of(scan: Scan, rig_name: str | None, topics: Iterable[str] | None = None) -> pd.DataFrame:
    """The joined frame of a scanned recording's ``rig_name`` topics (narrowed to ``topics``)."""
    chosen = {s: scan.topics[t] for t, s in _chosen(scan.topics, rig_name, topics).items()}
    run = run_metadata(scan.metadata)
    tables = {s: d.rows for s, d in chosen.items()}
    return frame(tables, _sample_time(run, chosen.get(msgs.RigState.SUFFIX)), _links(run))


def load(
    path: Sources,
    topics: Iterable[str] | None = None,
    rig: str | None = None,
    runs: Literal["one", "concat"] = "one",
) -> pd.DataFrame:
    """The recording at ``path`` as one frame: a row per sample index, index ``t_s`` (s).

    ``path`` may be a file, a glob, a segmented recording's name (``run.mcap`` for
    ``run-000.mcap``, ``run-001.mcap``, ...) or a list of them: the segments of one run are
    joined in sample order (a sample two segments hold is read once). Files of different
    runs are refused (RecordingError), unless ``runs="concat"``: then each run's frame, one
    after another, with a ``run`` column (its id). ``topics`` limits the joined topics
    (suffixes such as ``"rig/state"``, or full keys); ``rig`` picks the rig of a multi-rig
    file (default: the run metadata's, or the only one).
    A truncated or damaged file gives every intact message and a TruncatedRecordingWarning.
    """
    if runs not in ("one", "concat"):
        raise RecordingError(f"runs: {runs!r} is not 'one' or 'concat'")
    files = sources(path)
    fast = _load_indexed(files[0], topics, rig) if len(files) == 1 and runs == "one" else None
    if fast is not None:
        return fast
    if runs == "one":
        scan, rig_name = scan_recording(files, rig)
        return frame_of(scan, rig_name, topics)
    frames = []
    for scan in scan_runs(files):
        rig_name = pick_rig(scan.path, scan.topics, run_metadata(scan.metadata), rig)
        frames.append(frame_of(scan, rig_name, topics).assign(run=_run_key(scan)))
    return pd.concat(frames) if len(frames) > 1 else frames[0]


def load_topics(path: Sources) -> dict[str, pd.DataFrame]:
    """Every topic apart, by channel topic (the full key), as
    :func:`lab.analysis.frames.topic_frame` gives it: ``log_time``, ``publish_time`` (int64 ns),
    ``sequence``, ``stamp_ns``, then the message fields with SI units in the names:
    ``angle_boom_rad``, ``weights_arm_2``, ``kind``...
    """
    scan, _ = scan_recording(path)
    return {topic: topic_frame(data) for topic, data in scan.topics.items()}
