"""``lab compare``: PID, FPID and FN on the same trajectory and rig, beside the paper.

Each controller runs the same plan; :func:`compare_runs` takes any way of running (a
callable from controller name to its frame), so ``--mode sim`` (:func:`sim_runner`, the
in-process loop) and ``--mode lockstep`` (``lab up``, plugged in by the caller) share the
table, the figures and ``compare.md``. The paper quotes errors for Case 2, the circle
(section 5, Figs 20-22): max error and error amplitude (peak-to-peak) per joint, and the
max-error reduction against PID; a step run shows ours only, with the step responses.
Tuned configurations (``lab tune --out``) add a column each for the controllers whose gains
they set, run as the three are, so configured PID, tuned PID and FN share one table.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lab import analysis as la
from lab import config, runplan
from lab.analysis import report
from lab.core import JOINTS, loop
from lab.core import metrics as core_metrics
from lab.core.control import Controller
from lab.core.operator import Operation, replay
from lab.errors import LabError
from lab.plugins import resolve

CONTROLLERS = ("pid", "fpid", "fn")  # the paper's three, which every comparison runs
LABELS = {c: c.upper() for c in CONTROLLERS}  # pid: "PID", ...

PAPER_CASE2: dict[str, dict[str, tuple[float, float]]] = {
    # paper section 5, Case 2 (70 mm circle), deg, (boom = joint 1, arm = joint 2)
    "pid": {"max_abs_error_deg": (1.6, 3.0), "p2p_error_deg": (2.2, 5.0)},
    "fpid": {"max_abs_error_deg": (0.7, 2.0), "p2p_error_deg": (1.4, 4.0)},
    "fn": {"max_abs_error_deg": (0.6, 0.6), "p2p_error_deg": (1.2, 1.2)},
}
PAPER_REDUCTION: dict[str, tuple[float, float]] = {"fpid": (50.0, 30.0), "fn": (65.0, 80.0)}
"""Max-error reduction against PID the paper claims, %, (boom, arm) (its numbers give
56/33 and 62/80)."""

ROWS = {
    **{
        k: core_metrics.LABELS[k]
        for k in ("max_abs_error_deg", "p2p_error_deg", "rms_error_deg", "iae_deg_s")
    },
    "max_reduction_pct": "max |e| reduction vs PID (%)",
    "p2p_reduction_pct": "peak-to-peak reduction vs PID (%)",
}
"""The rows of the table, in order, and their heads."""

Runner = Callable[[str], pd.DataFrame]
"""Runs one controller (a name or FILE.py:Class) on the compared plan; returns its frame."""


@dataclass(frozen=True, slots=True)
class CompareResult:
    """What :func:`compare_runs` computed and wrote."""

    trajectory: str
    mode: str
    frames: dict[str, pd.DataFrame]  # by controller, then tuned runs by label
    table: pd.DataFrame  # index (joint, metric); columns pid, pid paper, fpid, ...
    steps: dict[str, pd.DataFrame]  # step responses by controller (empty unless steps)
    files: list[Path]  # figures, then compare.md


def sim_runner(
    trajectory: str,
    config_path: Path | None = None,
    model: str | None = None,
    duration: float | None = None,
) -> Runner:
    """The in-process runner: runplan.plan + :func:`simulated`."""

    def run(controller: str) -> pd.DataFrame:
        return simulated(runplan.plan(controller, trajectory, model, duration, config_path))[1]

    return run


def simulated(
    p: runplan.RunPlan,
    controller: Controller | None = None,
    ops: Sequence[Operation] = (),
) -> tuple[loop.SimResult, pd.DataFrame]:
    """The in-process run of ``p`` and its frame (analysis.frame_from_sim, the FK with the
    plan's link lengths; ``attrs["model"]``, the plan's model). ``controller``: the one to
    start with, as it is (default: a fresh one of the plan's); ``ops``: switches and sets
    taken at their samples (``lab.core.operator.replay``)."""
    active = p.switchable()
    if controller is not None:
        active.controller = controller
    run = loop.Run(p.make_plant(), active.controller, p.reference, p.dt)
    replay(run, active, ops)
    result = run.result
    links = p.config.rig.links
    df = la.frame_from_sim(result, (links.boom_length_m, links.arm_length_m))
    df.attrs["model"] = p.model
    return result, df


def compare(
    trajectory: str = "circle",
    mode: str = "sim",
    out_dir: Path = Path("compare"),
    config_path: Path | None = None,
    model: str | None = None,
    duration: float | None = None,
    runner: Runner | None = None,
    tuned: Sequence[Path] = (),
    tuned_runner: Callable[[Path], Runner] | None = None,
    controllers: Sequence[str] = (),
) -> CompareResult:
    """Run PID, FPID and FN, and each of ``controllers`` (names or FILE.py:Class), and write
    the comparison into ``out_dir``.

    ``mode`` "sim" runs in process unless ``runner`` is given; any other mode needs the
    ``runner`` that does it (``lab up --mode lockstep`` per controller, by the CLI).
    Each of ``tuned`` (config files, merged over the defaults) adds a run of every controller
    it sets gains for, by ``tuned_runner(path)`` (default: in process).
    """
    if (runner is None or (tuned and tuned_runner is None)) and mode != "sim":
        raise LabError(f"compare --mode {mode} needs a runner for it; only sim runs in process")
    runner = runner or sim_runner(trajectory, config_path, model, duration)
    runner_for = tuned_runner or (lambda path: sim_runner(trajectory, path, model, duration))
    extra = {resolve(spec).name: runner(spec) for spec in controllers}
    for path in tuned:
        run = runner_for(path)
        for c in tuned_controllers(path):
            extra[f"{LABELS[c]} {path.stem}"] = run(c)
    return compare_runs(runner, trajectory, mode, Path(out_dir), extra, shortened=duration)


def tuned_controllers(path: Path) -> list[str]:
    """The controllers whose gains a config file sets (its [controllers.<name>] tables)."""
    table = config.read_toml(path).get("controllers", {})
    return [c for c, t in table.items() if isinstance(t, dict)] if isinstance(table, dict) else []


def _reduction(ours: pd.DataFrame, base: pd.DataFrame, column: str) -> pd.Series:
    return 100.0 * (1.0 - ours[column] / base[column])


def comparison_table(frames: Mapping[str, pd.DataFrame], paper: bool = False) -> pd.DataFrame:
    """The comparison of runs, computed only (no files): rows (joint, metric) as :data:`ROWS`,
    a column per run of ``frames`` (by controller name, or a tuned run's label), headed by
    :data:`LABELS` for the paper's three, else by the key; with ``paper``, the paper's Case 2
    values beside each of those three. Degrees, deg s and % (reductions); the reductions
    against PID are NaN for PID itself and for every run if ``frames`` has no "pid"."""
    return _table({c: la.metrics(df) for c, df in frames.items()}, paper)


def _table(metrics: dict[str, pd.DataFrame], paper: bool) -> pd.DataFrame:
    """Ours beside the paper's, rows (joint, metric), NaN where the paper gives nothing;
    ``metrics`` by controller, then any tuned run by its label."""
    cols: dict[str, list[float]] = {}
    base = metrics.get("pid")  # without PID, no reductions
    for c in metrics:
        m = metrics[c].copy()
        for row, of in (
            ("max_reduction_pct", "max_abs_error_deg"),
            ("p2p_reduction_pct", "p2p_error_deg"),
        ):
            m[row] = np.nan if base is None or c == "pid" else _reduction(m, base, of)
        cols[LABELS.get(c, c)] = [float(m.loc[j, key]) for j in JOINTS for key in ROWS]
        if paper and c in PAPER_CASE2:
            quoted = PAPER_CASE2[c] | (
                {"max_reduction_pct": PAPER_REDUCTION[c]} if c in PAPER_REDUCTION else {}
            )
            cols[f"{LABELS[c]} paper"] = [
                quoted[key][k] if key in quoted else np.nan
                for k in range(len(JOINTS))
                for key in ROWS
            ]
    index = pd.MultiIndex.from_tuples(
        [(j, key) for j in JOINTS for key in ROWS], names=["joint", "metric"]
    )
    return pd.DataFrame(cols, index)


def cell(v: float, metric: str, column: str) -> str | None:
    """Ours to 3 decimals (percentages to 1), the paper's as it prints them."""
    if not np.isfinite(v):
        return None
    if column.endswith("paper"):
        return f"{v:g}"
    return f"{v:.1f}" if metric.endswith("_pct") else f"{v:.3f}"


def _ranking(table: pd.DataFrame, column_of: Callable[[str], str]) -> dict[str, list[str]]:
    """Controllers from the smallest max error to the largest, per joint."""
    return {
        j: sorted(CONTROLLERS, key=lambda c: table.loc[(j, "max_abs_error_deg"), column_of(c)])
        for j in JOINTS
    }


def compare_runs(
    run: Runner,
    trajectory: str,
    mode: str,
    out_dir: Path,
    extra: dict[str, pd.DataFrame] | None = None,
    *,
    shortened: float | None = None,
) -> CompareResult:
    """The hook for any way of running: ``run(controller)`` gives that controller's frame
    (from ``frame_from_sim``, or ``analysis.load`` of a lockstep recording); ``extra`` adds
    frames by label (tuned runs); writes the overlaid figures and ``compare.md`` into
    ``out_dir``; ``shortened``: the run's --duration (s), which the page says the paper's
    values are not of.
    """
    out_dir = report.out_folder(out_dir)
    frames = {c: run(c) for c in CONTROLLERS} | (extra or {})
    paper = trajectory == "circle"
    table = comparison_table(frames, paper)
    steps = {c: la.step_metrics(df) for c, df in frames.items()}
    title = f"PID vs FPID vs FN, {trajectory} ({mode})"
    drawn = report.figures(
        {LABELS.get(c, c): df for c, df in frames.items()}, out_dir, title, "compare_"
    )
    first = frames["pid"]
    facts = [
        ("trajectory", trajectory),
        ("mode", mode),
        ("model", first.attrs.get("model", "")),
        ("sample time (s)", la.sample_time(first)),
        ("sim time (s)", float(first.index[-1] - first.index[0]) if len(first) else 0.0),
    ]
    lines = [
        f"# {title}",
        "",
        report.markdown_table(["run", ""], [f for f in facts if f[1] != ""]),
        "",
    ]
    heads = ["joint", "metric", *table.columns]
    rows = [
        [report.JOINT_TITLES[j], ROWS[key], *(cell(v, key, c) for c, v in row.items())]
        for (j, key), row in table.iterrows()
    ]
    lines += [
        "## Tracking error, ours" + (" beside the paper's (section 5, Case 2)" if paper else ""),
        "",
        report.markdown_table(heads, rows),
        "",
    ]
    if paper and shortened is not None:
        lines += [
            f"These runs are {shortened:g} s long (--duration); the paper's values are of its"
            " whole runs, so the columns compare unlike spans.",
            "",
        ]
    if paper:  # (a step table's max error is the step itself: no ranking by it)
        ours, theirs = (
            _ranking(table, lambda c: LABELS[c]),
            _ranking(table, lambda c: f"{LABELS[c]} paper"),
        )
        for j in JOINTS:
            same = "same order" if ours[j] == theirs[j] else "a different order"
            ours_j, theirs_j = (" < ".join(LABELS[c] for c in x[j]) for x in (ours, theirs))
            lines.append(
                f"- {report.JOINT_TITLES[j]}, by max error: ours {ours_j}; "
                f"paper {theirs_j} ({same})"
            )
        lines += [
            "",
            "Paper values are read from its text (Figs 20-22); reductions are as it claims "
            "them (its own numbers give 56/33 % for FPID and 62/80 % for FN).",
        ]
    if any(len(s) for s in steps.values()):
        lines += ["", "## Step responses", ""]
        for c, s in steps.items():
            lines += [f"### {LABELS.get(c, c)}", "", report.steps_table(s), ""]
        lines.append(report.STEPS_NOTE)
    lines += ["", "## Figures", ""]
    said = report.captions(trajectory, list(frames))
    for name, p in drawn.items():
        lines += [f"![{name}]({p.name})", "", said[name], ""]
    md = out_dir / "compare.md"
    md.write_text("\n".join(lines))
    return CompareResult(trajectory, mode, frames, table, steps, [*drawn.values(), md])
