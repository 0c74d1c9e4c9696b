"""The per-joint tracking metrics as every command prints them (rich)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rich.console import Console
from rich.table import Table

from lab.core.metrics import LABELS


def metrics_table(metrics: Mapping[str, Mapping[str, float]]) -> Table:
    """One row per joint, one column per metric, headed by ``lab.core.metrics.LABELS``."""
    table = Table("joint")
    for heading in LABELS.values():
        table.add_column(heading, justify="right")
    for joint, m in metrics.items():
        table.add_row(joint, *(f"{m[k]:.3f}" for k in LABELS))
    return table


def _factor(x: float) -> str:
    return f"{x:.0f}x" if x >= 10 else f"{x:.2f}x"


def print_run(summary: Mapping[str, Any]) -> None:
    """A run's summary (`lab sim`, `lab up`): one title line, then its metrics table."""
    title = (
        f"{summary['controller']} on {summary['trajectory']} "
        f"({summary['model']} model, {summary['mode']}): "
        f"{summary['samples']} samples, {summary['sim_time_s']:.1f} s sim "
        f"in {summary['wall_s']:.2f} s wall ({_factor(summary['realtime_factor'])} real time)"
    )
    console = Console()
    console.print(title, highlight=False, soft_wrap=True)
    console.print(metrics_table(summary["metrics"]))
