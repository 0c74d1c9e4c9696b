"""Figures and a one-page markdown report of a run, headless (matplotlib's Agg canvas).

The figures follow the paper's: joint angles against the reference (its Figs 17-19 for the
steps, 20-22 for the circle), angle errors against time (Figs 20-22), the end-effector x-y
path against the reference (Figs 23-25), plus PWM duty and chamber pressures. Each
plotting function takes one or more frames by label (as :func:`lab.analysis.load` gives
them), so ``lab compare`` overlays controllers with the same code; a figure whose columns
are missing is not drawn (None).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from lab import analysis as la
from lab.core import JOINTS
from lab.core.durations import HISTOGRAM_EDGES_US
from lab.core.metrics import LABELS
from lab.core.trajectory import JOINT_NAMES
from lab.errors import ConfigError
from lab.recording.segments import SEGMENT, Sources, sources

JOINT_TITLES = dict(zip(JOINTS, JOINT_NAMES))  # boom: "joint 1 (boom)", ...
GAP_SAMPLES = 50  # a line breaks where this many samples or more are left out
MAX_POINTS = 4000  # per line: longer series are drawn as their min/max envelope
REFERENCE = {"color": "black", "linestyle": "--", "linewidth": 1.0, "label": "reference"}
STEP_HEADS = dict(
    zip(
        la.STEP_COLUMNS,
        (
            "start (s)",
            "from (deg)",
            "to (deg)",
            "rise 10-90 % (s)",
            "overshoot (deg)",
            "overshoot (%)",
            "settling (s)",
            "final error (deg)",
        ),
        strict=True,
    )
)
"""How the tables head each column of :func:`lab.analysis.step_metrics`."""
_BAND_PCT, _BAND_DEG = 100 * la.SETTLING_BAND[0], la.SETTLING_BAND[1]
STEPS_NOTE = (
    "Rise time 10-90 % of the step; "
    f"settled within max({_BAND_PCT:g} % of the step, {_BAND_DEG:g} deg)."
)

Frames = Mapping[str, pd.DataFrame]


def _envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """At most ~MAX_POINTS points keeping each bucket's min and max, so peaks stay visible;
    a line breaks (NaN) where samples are left out for more than GAP_SAMPLES (trigger
    windows), not where a lossy topic lost one."""
    keep = np.isfinite(y)
    t, y = t[keep], y[keep]
    if len(t) < 2:
        return t, y
    step = float(np.median(np.diff(t)))
    breaks = np.flatnonzero(np.diff(t) > GAP_SAMPLES * step) + 1
    ts, ys = [], []
    for tp, yp in zip(np.split(t, breaks), np.split(y, breaks)):
        tb, yb = _buckets(tp, yp, max(4, MAX_POINTS * len(tp) // len(t)))
        ts += [tb, np.array([np.nan])]
        ys += [yb, np.array([np.nan])]
    return np.concatenate(ts[:-1]), np.concatenate(ys[:-1])


def _buckets(t: np.ndarray, y: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    if len(y) <= points:
        return t, y
    size = -(-len(y) // (points // 2))
    cut = len(y) // size * size
    tb, yb = t[:cut].reshape(-1, size), y[:cut].reshape(-1, size)
    lo, hi = yb.argmin(axis=1), yb.argmax(axis=1)
    rows = np.arange(len(yb))
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)  # in time order within a bucket
    tt = np.stack([tb[rows, first], tb[rows, second]], axis=1).reshape(-1)
    yy = np.stack([yb[rows, first], yb[rows, second]], axis=1).reshape(-1)
    return np.append(tt, t[cut:]), np.append(yy, y[cut:])


def _has(frames: Frames, columns: Iterable[str]) -> bool:
    return all(c in df and df[c].notna().any() for df in frames.values() for c in columns)


def _per_joint(title: str, ylabel: str) -> tuple[Figure, Sequence[Axes]]:
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    fig.suptitle(title)
    for ax, joint in zip(axes, JOINTS):
        ax.set_title(JOINT_TITLES[joint], fontsize="medium")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    for ax in fig.axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    fig.savefig(path, dpi=100)
    return path


def _time(df: pd.DataFrame) -> np.ndarray:
    return df.index.to_numpy(np.float64)


def _plot_signal(
    frames: Frames,
    path: Path,
    title: str,
    ylabel: str,
    suffix: str,
    *,
    reference: str | None = None,
    zero_line: bool = False,
    linewidth: float = 1.0,
) -> Path | None:
    """Column ``<joint>_<suffix>`` of each frame against time, one panel per joint, with the
    first frame's ``<joint>_<reference>`` behind it; None if a frame lacks the columns."""
    columns = [f"{j}_{c}" for j in JOINTS for c in (suffix, *([reference] if reference else []))]
    if not _has(frames, columns):
        return None
    fig, axes = _per_joint(title, ylabel)
    first = next(iter(frames.values()))
    for ax, joint in zip(axes, JOINTS):
        if zero_line:
            ax.axhline(0.0, color="black", linewidth=0.6)
        if reference:
            ax.plot(*_envelope(_time(first), first[f"{joint}_{reference}"].to_numpy()), **REFERENCE)
        for label, df in frames.items():
            ax.plot(
                *_envelope(_time(df), df[f"{joint}_{suffix}"].to_numpy()),
                linewidth=linewidth,
                label=label,
            )
    return _save(fig, path)


def plot_joints(frames: Frames, path: Path, title: str) -> Path | None:
    """Joint angles of each frame against the reference of the first (paper Figs 17-22)."""
    return _plot_signal(frames, path, title, "angle [deg]", "deg", reference="ref_deg")


def plot_errors(frames: Frames, path: Path, title: str) -> Path | None:
    """Angle error (reference - encoder) of each frame against time (paper Figs 20-22)."""
    return _plot_signal(frames, path, title, "error [deg]", "err_deg", zero_line=True)


def plot_path(frames: Frames, path: Path, title: str) -> Path | None:
    """End-effector path in the x-y plane (FK of the encoder angles) against the reference
    path of the first frame, in mm (paper Figs 23-25)."""
    if not _has(frames, ["x_m", "y_m", "ref_x_m", "ref_y_m"]):
        return None
    fig = Figure(figsize=(7, 7), layout="constrained")
    ax = fig.subplots()
    fig.suptitle(title)
    first = next(iter(frames.values()))
    for label, df, style in [("reference", first, REFERENCE)] + [
        (k, v, {}) for k, v in frames.items()
    ]:
        xy = (
            df[["ref_x_m", "ref_y_m"] if label == "reference" else ["x_m", "y_m"]]
            .dropna()
            .to_numpy()
        )
        xy = xy[:: max(1, len(xy) // (4 * MAX_POINTS))] * 1e3
        ax.plot(xy[:, 0], xy[:, 1], **({"linewidth": 1.0, "label": label} | style))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def plot_duty(frames: Frames, path: Path, title: str) -> Path | None:
    """PWM duty (-1..1) against time: one run's per joint; several runs as small multiples,
    a row per run on shared axes, so that one's chatter hides none of the others'."""
    if len(frames) == 1:
        return _plot_signal(frames, path, title, "duty [-1..1]", "duty", linewidth=0.8)
    if not _has(frames, [f"{j}_duty" for j in JOINTS]):
        return None
    fig = Figure(figsize=(11, 2.2 * len(frames) + 1), layout="constrained")
    grid = fig.subplots(len(frames), len(JOINTS), sharex=True, sharey=True, squeeze=False)
    fig.suptitle(title)
    for row, (label, df) in zip(grid, frames.items()):
        for ax, joint in zip(row, JOINTS):
            ax.plot(*_envelope(_time(df), df[f"{joint}_duty"].to_numpy()), linewidth=0.6)
            ax.set_ylim(-1.05, 1.05)
            ax.grid(True, alpha=0.3)
            ax.set_title(f"{label}: {JOINT_TITLES[joint]}", fontsize="medium")
        row[0].set_ylabel("duty [-1..1]")
    for ax in grid[-1]:
        ax.set_xlabel("time [s]")
    return _save(fig, path)


def plot_pressures(df: pd.DataFrame, path: Path, title: str) -> Path | None:
    """Chamber pressures A and B of each joint's cylinder (simulator truth), in MPa."""
    sides = {"a": "chamber A", "b": "chamber B"}
    if not _has({"": df}, [f"{j}_pressure_{s}_mpa" for j in JOINTS for s in sides]):
        return None
    fig, axes = _per_joint(title, "pressure [MPa]")
    for ax, joint in zip(axes, JOINTS):
        for side, label in sides.items():
            ax.plot(
                *_envelope(_time(df), df[f"{joint}_pressure_{side}_mpa"].to_numpy()),
                linewidth=0.8,
                label=label,
            )
    return _save(fig, path)


LATENCY_LABELS = {
    "latency": "state->command latency",
    "wake": "tick wake-up lateness",
    "period": "period, tick to tick",
    "step": "controller step",
}


def plot_latency(
    loop: Mapping[str, Any] | None, path: Path, title: str, deadline_us: float | None
) -> Path | None:
    """The loop's histograms (``lab info``'s ``loop.cycle.histograms``: counts in the bins of
    ``lab.core.durations.HISTOGRAM_EDGES_US``) on a log time axis, with the command deadline;
    None when the run kept none."""
    histograms = ((loop or {}).get("cycle") or {}).get("histograms") or {}
    drawn = {n: h for n, h in histograms.items() if n in LATENCY_LABELS and sum(h) > 0}
    if not drawn:
        return None
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.subplots()
    fig.suptitle(title)
    edges = HISTOGRAM_EDGES_US.copy()
    edges[0] = edges[1] / 10 ** (1 / 10)  # the [0, 1) us bin, drawn one bin below 1 us
    for name, counts in drawn.items():
        ax.stairs(counts, edges, label=LATENCY_LABELS[name], linewidth=1.2)
    if deadline_us is not None:
        ax.axvline(deadline_us, color="black", linestyle="--", linewidth=1.0, label="deadline")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("time [us]")
    ax.set_ylabel("samples")
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


# ---- markdown ---------------------------------------------------------------------------


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub markdown table; floats with 3 decimals, NaN and None as an em dash."""

    def cell(v: Any) -> str:
        if v is None or (isinstance(v, float) and not np.isfinite(v)):
            return "—"
        return f"{v:.3f}" if isinstance(v, float) else str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def metrics_table(metrics: pd.DataFrame) -> str:
    """The per-joint metrics of :func:`lab.analysis.metrics` as markdown."""
    return markdown_table(
        ["joint", *(LABELS[c] for c in metrics.columns)],
        [[JOINT_TITLES[j], *map(float, row)] for j, row in metrics.iterrows()],
    )


def steps_table(steps: pd.DataFrame) -> str:
    """The per-step table of :func:`lab.analysis.step_metrics` as markdown."""
    return markdown_table(
        ["joint", "step", *(STEP_HEADS[c] for c in steps.columns)],
        [[j, k, *map(float, row)] for (j, k), row in steps.iterrows()],
    )


def figures(frames: Frames, out_dir: Path, title: str, stem: str = "") -> dict[str, Path]:
    """The overlaid figures of :func:`plot_joints`, errors, path and duty (those drawable)."""
    drawn = {
        "joints": plot_joints(frames, out_dir / f"{stem}joints.png", f"{title}: joint angles"),
        "errors": plot_errors(frames, out_dir / f"{stem}errors.png", f"{title}: angle errors"),
        "path": plot_path(frames, out_dir / f"{stem}path.png", f"{title}: end-effector path"),
        "duty": plot_duty(frames, out_dir / f"{stem}duty.png", f"{title}: PWM duty"),
    }
    return {k: p for k, p in drawn.items() if p is not None}


CAPTIONS = {
    "joints": "Joint angles (encoder) against the reference.",
    "errors": "Angle error, reference minus encoder.",
    "path": "End-effector path (FK of the encoder angles) against the reference.",
    "duty": "PWM duty commanded by the controller (-1..1: full voltage either way).",
    "pressures": "Cylinder chamber pressures (simulator truth).",
    "latency": "The loop's timing over the run, samples per bin (10 a decade): the "
    "state->command latency, the device's tick wake-up lateness and period (realtime), and "
    "the controller's step alone, against the device's command deadline.",
}
"""Each figure's caption; :func:`captions` adds the paper's figures that show the same."""
PAPER_FIGURES = {  # (trajectory, figure): the paper's figures for PID, FPID, FN
    ("steps", "joints"): (17, 18, 19),
    ("circle", "joints"): (20, 21, 22),
    ("circle", "errors"): (20, 21, 22),
    ("circle", "path"): (23, 24, 25),
}
PAPER_CONTROLLERS = ("pid", "fpid", "fn")


def captions(trajectory: str | None, controllers: Sequence[str] = ()) -> dict[str, str]:
    """:data:`CAPTIONS`, each citing the paper's figures of ``trajectory`` that show it (for
    ``controllers`` of the paper's three, theirs alone): Case 1 (steps) Figs 17-19, Case 2
    (circle) Figs 20-22 and 23-25; none for another trajectory."""
    out = dict(CAPTIONS)
    for (case, name), numbers in PAPER_FIGURES.items():
        if case != trajectory:
            continue
        shown = [n for c, n in zip(PAPER_CONTROLLERS, numbers) if c in controllers] or numbers
        cited = f"Fig. {shown[0]}" if len(shown) == 1 else f"Figs {shown[0]}-{shown[-1]}"
        out[name] = out[name].removesuffix(".") + f", as the paper's {cited}."
    return out


def write_report(
    df: pd.DataFrame,
    out_dir: Path,
    title: str,
    metadata: Mapping[str, Any] | None = None,
    loop: Mapping[str, Any] | None = None,
    deadline_us: float | None = None,
) -> list[Path]:
    """Write the PNG figures and ``report.md`` of one run into ``out_dir``; their paths,
    report.md last. ``metadata``: what to list about the run (scalar values are shown);
    ``loop``: its timing as ``lab info`` gives it, for the latency plot (with ``deadline_us``).
    """
    out_dir = out_folder(Path(out_dir))
    meta = metadata or {}
    controller = str(meta.get("controller") or "run")
    drawn = figures({controller: df}, out_dir, title)  # its trace named by what drove it
    pressures = plot_pressures(df, out_dir / "pressures.png", f"{title}: chamber pressures")
    if pressures is not None:
        drawn["pressures"] = pressures
    latency = plot_latency(loop, out_dir / "latency.png", f"{title}: loop timing", deadline_us)
    if latency is not None:
        drawn["latency"] = latency
    lines = [f"# {title}", ""]
    facts = [(k, v) for k, v in meta.items() if isinstance(v, str | int | float) and v != ""]
    facts += [("samples", len(df)), ("sample time (s)", la.sample_time(df))]
    if len(df):
        facts.append(("sim time (s)", float(df.index[-1] - df.index[0])))
    lines += [markdown_table(["run", ""], facts), ""]
    try:
        lines += ["## Tracking error", "", metrics_table(la.metrics(df)), ""]
    except la.AnalysisError as exc:
        lines += ["## Tracking error", "", f"Not available: {exc}.", ""]
    steps = la.step_metrics(df) if "boom_ref_deg" in df else pd.DataFrame()
    if len(steps):
        lines += [
            "## Step responses",
            "",
            steps_table(steps),
            "",
            STEPS_NOTE,
            "",
        ]
    lines += ["## Figures", ""]
    said = captions(meta.get("trajectory"), [controller])
    for name, p in drawn.items():
        lines += [f"![{name}]({p.name})", "", said[name], ""]
    md = out_dir / "report.md"
    md.write_text("\n".join(lines))
    return [*drawn.values(), md]


def report_file(path: Sources, out_dir: str | Path | None = None) -> list[Path]:
    """``lab report FILE``: the report of a recording (its segments joined), in ``out_dir``
    (default: FILE's folder, ``<stem>_report``, the segment number left out)."""
    files = sources(path)
    df, info = la.load_with_info(files)
    path = files[0] if len(files) == 1 else files[0].with_stem(SEGMENT.sub("", files[0].stem))
    out = Path(out_dir) if out_dir is not None else path.with_name(f"{path.stem}_report")
    run = info["run"]
    metadata = {
        "file": path.name,
        **{
            k: run[k]
            for k in ("controller", "trajectory", "model", "mode", "rig", "command_line")
            if k in run
        },
    }
    drops = {t: d["missing"] for t, d in info["topics"].items() if d.get("missing")}
    if drops:
        metadata["samples missing"] = ", ".join(f"{t}: {n}" for t, n in drops.items())
    if info["problems"]:
        metadata["damage"] = "; ".join(info["problems"])
    run_cfg = (info.get("config") or {}).get("run") or {}
    deadline_us = (
        run_cfg["command_deadline"] * run_cfg["sample_time_s"] * 1e6
        if {"command_deadline", "sample_time_s"} <= run_cfg.keys()
        else None
    )
    return write_report(df, out, f"Run {path.stem}", metadata, info.get("loop"), deadline_us)


def out_folder(path: Path) -> Path:
    """``path`` as the folder to write figures into, made if missing; ConfigError (one line,
    naming ``--out``) if a file is there or the folder cannot be made."""
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out: {path} is a file; give a folder (made if missing)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create {path}: {exc.strerror}") from None
    return path
