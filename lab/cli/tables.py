"""The per-joint tracking metrics as every command prints them (rich)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.measure import Measurement
from rich.table import Table

from lab.core import durations, host
from lab.core.metrics import LABELS
from lab.outcome import RunSummary

if TYPE_CHECKING:
    import pandas as pd


def metrics_table(metrics: Mapping[str, Mapping[str, float]]) -> Table:
    """One row per joint, one column per metric, headed by ``lab.core.metrics.LABELS``."""
    table = Table("joint")
    for heading in LABELS.values():
        table.add_column(heading, justify="right")
    for joint, m in metrics.items():
        table.add_row(joint, *(f"{m[k]:.3f}" for k in LABELS))
    return table


def comparison_table(table: pd.DataFrame) -> Table:
    """`lab compare`'s table (``lab.analysis.compare``: rows (joint, metric), a column per
    controller, and the paper's beside them) as `lab sim` prints its metrics."""
    from lab.analysis.compare import ROWS, cell

    out = Table("joint", "metric", *map(str, table.columns))
    for (joint, key), row in table.iterrows():
        cells = [cell(v, key, str(c)) or "" for c, v in row.items()]
        out.add_row(joint, ROWS[key], *cells)
    return out


def _factor(x: float) -> str:
    return f"{x:.0f}x" if x >= 10 else f"{x:.2f}x"


def print_run(summary: RunSummary) -> None:
    """A run's summary (`lab sim`, `lab up`): one title line, then its metrics table."""
    excavator = summary.plant == "excavator"
    model = f"{summary.model} model" if excavator else f"plant {summary.plant}"
    title = (
        f"{summary.controller} on {summary.trajectory} ({model}, {summary.mode}): "
        f"{summary.samples} samples, {summary.sim_time_s:.1f} s sim "
        f"in {summary.wall_s:.2f} s wall ({_factor(summary.realtime_factor)} real time)"
    )
    console = Console()
    console.print(title, highlight=False, soft_wrap=True)
    if summary.events is not None:
        e = summary.events
        console.print(
            f"with {e.switches} switches and {e.sets} parameter sets of {e.path},"
            " each at its recorded sample",
            highlight=False,
            soft_wrap=True,
        )
    console.print(metrics_table({n: m.as_dict() for n, m in summary.metrics.items()}))


def _us(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.0f} us"


def loop_lines(loop: Mapping[str, Any]) -> list[str]:
    """The realtime loop as `lab up` and `lab info` print it: deadlines and latency, then the
    path of state->command stage by stage (p50 / p99)."""
    lines = [
        f"loop: {loop['samples']} samples, {loop['late_commands']} late and "
        f"{loop['missing_commands']} missing commands, state->command latency "
        f"p50 {_us(loop['latency_p50_us'])} p99 {_us(loop['latency_p99_us'])}"
    ]
    steal = loop.get("host_steal")
    if steal is not None:
        lines.append(
            f"host steal {steal:.1%} of the CPUs' time over the run"
            + (
                ": the host machine, not the lab, took that time (late commands are likely its)"
                if steal > host.HIGH_STEAL
                else ""
            )
        )
    cycle = loop.get("cycle") or {}
    named = dict(zip(("wake-up late", "period", "controller step"), durations.CYCLE[1:]))
    if any(cycle.get(f"{n}_p50_us") is not None for n in named.values()):
        lines.append(
            "cycle p50 / p99 / max: "
            + ", ".join(
                f"{label} {' / '.join(_us(cycle[f'{n}_{q}_us']) for q in ('p50', 'p99', 'max'))}"
                for label, n in named.items()
                if cycle.get(f"{n}_p50_us") is not None
            )
        )
    path = loop.get("path") or {}
    stages = dict(zip(("state in", "controller", "command back"), durations.PATH))
    if any(v is not None for v in path.values()):
        lines.append(
            "path p50 / p99: "
            + ", ".join(
                f"{label} {_us(path[f'{s}_p50_us'])} / {_us(path[f'{s}_p99_us'])}"
                for label, s in stages.items()
            )
        )
    return lines


def recorded_line(record: str, segments: list[str], drops: int, windows: int | None) -> str:
    """`lab up`'s line on its recording: the file (or its segments, or trigger windows) and
    the samples missing."""
    if windows == 0:
        return f"recorded nothing: no trigger held ({record} not written)"
    where = segments[0] if len(segments) == 1 else f"{record} in {len(segments)} segments"
    if windows is not None:
        where = f"{windows} trigger window{'s' * (windows != 1)}: {where}"
    return f"recorded {where} ({drops} samples missing across topics)"


def loop_so_far(progress: Mapping[str, Any]) -> str:
    """The device's latest ``progress`` event as `lab status` prints it."""
    samples, late = progress.get("samples") or 0, progress.get("late_commands") or 0
    share = f" ({late / samples:.1%})" if samples else ""
    p99 = progress.get("latency_p99_us")
    latency = "" if p99 is None else f", state->command p99 {p99:.0f} us"
    return f"loop so far: {samples} samples, {late} late commands{share}{latency}"


def print_whole(console: Console, table: Table) -> None:
    """Print ``table`` with no cell cut short: at its natural width if the console is narrower
    (the terminal then wraps its lines), so that keys like ``lab/<rig>/controller/telemetry``
    stay whole."""
    natural = Measurement.get(console, console.options.update_width(10_000), table).maximum
    if natural > console.width:
        table.width = natural
    console.print(table, crop=False)
