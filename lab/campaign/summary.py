"""What a campaign's table says: per controller the spread of its errors over the draws, and
the paired comparison against the reference controller on the same draw (`report.md`,
`max_error.png`, `paired.png`), headless (matplotlib's Agg canvas).

Runs are paired when every axis but the controller, the draw and the repetition are the
same: the controllers then met the same rig.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lab.campaign.rows import METRICS
from lab.campaign.spec import Campaign
from lab.core import JOINTS
from lab.core.metrics import LABELS

COMPARED = ("max_abs_error_deg", "iae_deg_s")  # the metrics the report pairs and ranks on
HEADS = {k: v.replace("|", "\\|") for k, v in LABELS.items()}  # in a markdown table's cells


def pairs(df: pd.DataFrame, campaign: Campaign) -> list[str]:
    """The columns that pair runs: the axes but the controller, the draw, the repetition."""
    axes = [k for k in campaign.axes if k != "controller" and k in df.columns]
    return [*axes, "draw", "repetition"]


def lowest(df: pd.DataFrame, campaign: Campaign, column: str) -> pd.Series:
    """Per controller, the share (0..1) of paired groups in which its ``column`` is lowest
    (a tie counts for each of the tied); failed runs never are."""
    key = pairs(df, campaign)
    ok = df[df["failed"] == ""]
    best = ok.groupby(key)[column].transform("min")
    groups = df.groupby(key).ngroups
    wins = ok[ok[column] == best].groupby("controller").size()
    order = list(campaign.axes["controller"])
    return (wins.reindex(order, fill_value=0) / max(groups, 1)).rename(column)


def paired(df: pd.DataFrame, campaign: Campaign, column: str) -> pd.DataFrame:
    """Each other controller's ``column`` minus the reference's on the same rig, a column per
    controller, a row per paired group (positive: the reference is lower)."""
    wide = df.pivot_table(index=pairs(df, campaign), columns="controller", values=column)
    ref = campaign.reference
    others = [c for c in campaign.axes["controller"] if c != ref and c in wide.columns]
    return wide[others].sub(wide[ref], axis=0)


def write(df: pd.DataFrame, campaign: Campaign, out: Path) -> Path:
    """Write ``report.md`` and its figures into ``out``; the report's path."""
    _spread(df, campaign).savefig(out / "max_error.png", dpi=110)
    _paired_figure(df, campaign).savefig(out / "paired.png", dpi=110)
    path = out / "report.md"
    path.write_text(report(df, campaign))
    return path


def report(df: pd.DataFrame, campaign: Campaign) -> str:
    """The markdown report of ``df``."""
    n = campaign.count
    draws = f"{n} draws of {len(campaign.draws)} keys" if n else "no draws"
    lines = [
        f"# Campaign {campaign.path.name}",
        "",
        f"{len(df)} runs: {draws}, seed {campaign.seed}, {campaign.repetitions} repetition(s);"
        f" {int((df['failed'] != '').sum())} failed, {int((~df['settled']).sum())} not settled.",
        f"Table: runs.parquet / runs.csv (digest {campaign.digest}).",
        "",
    ]
    for trajectory, part in df.groupby("trajectory", sort=False):
        lines += [f"## {trajectory}", "", "Median [5 %, 95 %] over the draws, boom / arm:", ""]
        heads = [HEADS[m] for m in METRICS]
        lines += ["| controller | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]
        for c, runs in part.groupby("controller", sort=False):
            cells = [" / ".join(_spread_cell(runs[f"{j}_{m}"]) for j in JOINTS) for m in METRICS]
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines += ["", "Share of paired runs in which each controller is lowest, boom / arm:", ""]
        lines += ["| controller | " + " | ".join(HEADS[m] for m in COMPARED) + " |"]
        lines += ["|---" * (len(COMPARED) + 1) + "|"]
        shares = {(m, j): lowest(part, campaign, f"{j}_{m}") for m in COMPARED for j in JOINTS}
        for c in campaign.axes["controller"]:
            cells = [" / ".join(f"{100 * shares[m, j][c]:.0f} %" for j in JOINTS) for m in COMPARED]
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines += ["", f"Paired against {campaign.reference} (other minus {campaign.reference}):"]
        lines += ["median difference, and the share of pairs where the other is higher:", ""]
        lines += ["| controller | " + " | ".join(HEADS[m] for m in COMPARED) + " |"]
        lines += ["|---" * (len(COMPARED) + 1) + "|"]
        diffs = {(m, j): paired(part, campaign, f"{j}_{m}") for m in COMPARED for j in JOINTS}
        for c in diffs[COMPARED[0], JOINTS[0]].columns:
            cells = [" / ".join(_diff_cell(diffs[m, j][c]) for j in JOINTS) for m in COMPARED]
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["![max |e| over the draws](max_error.png)", "", "![paired](paired.png)", ""]
    return "\n".join(lines)


def _spread_cell(values: pd.Series) -> str:
    v = values.dropna()
    if v.empty:
        return "-"
    lo, mid, hi = np.percentile(v, [5, 50, 95])
    return f"{mid:.3g} [{lo:.3g}, {hi:.3g}]"


def _diff_cell(values: pd.Series) -> str:
    v = values.dropna()
    if v.empty:
        return "-"
    return f"{np.median(v):+.3g} ({100 * np.mean(v > 0):.0f} %)"


def _grid(df: pd.DataFrame) -> tuple[Figure, np.ndarray, list[str]]:
    trajectories = list(dict.fromkeys(df["trajectory"]))
    fig = Figure(figsize=(5.5 * len(JOINTS), 3.2 * len(trajectories)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(trajectories), len(JOINTS), squeeze=False))
    return fig, axes, trajectories


def _spread(df: pd.DataFrame, campaign: Campaign) -> Figure:
    fig, axes, trajectories = _grid(df)
    controllers = list(campaign.axes["controller"])
    for r, trajectory in enumerate(trajectories):
        part = df[df["trajectory"] == trajectory]
        for c, j in enumerate(JOINTS):
            data = [part.loc[part["controller"] == k, f"{j}_max_abs_error_deg"].dropna()
                    for k in controllers]  # fmt: skip
            ax = axes[r, c]
            ax.boxplot(data, tick_labels=controllers)
            ax.set_title(f"{trajectory}: {j}")
            ax.set_ylabel(LABELS["max_abs_error_deg"])
    return fig


def _paired_figure(df: pd.DataFrame, campaign: Campaign) -> Figure:
    fig, axes, trajectories = _grid(df)
    for r, trajectory in enumerate(trajectories):
        part = df[df["trajectory"] == trajectory]
        for c, j in enumerate(JOINTS):
            diff = paired(part, campaign, f"{j}_max_abs_error_deg")
            ax = axes[r, c]
            if not diff.empty:
                ax.boxplot([diff[k].dropna() for k in diff.columns], tick_labels=list(diff.columns))
            ax.axhline(0.0, color="black", linewidth=0.8)
            ax.set_title(f"{trajectory}: {j}, minus {campaign.reference} on the same draw")
            ax.set_ylabel("max |e| difference (deg)")
    return fig
