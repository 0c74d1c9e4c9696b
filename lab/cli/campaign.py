"""`lab campaign`: a campaign file's runs, on this machine or a Dask cluster, into a table."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from lab.cli.options import ClusterOpt, WorkersOpt


def campaign(
    file: Annotated[Path, typer.Argument(help="The campaign (TOML): axes, draws, variants.")],
    workers: WorkersOpt = 0,
    cluster: ClusterOpt = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Folder of the table and report (default campaigns/NAME).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Run a campaign's runs (the in-process loop of lab sim, each), resuming where it stopped."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from lab.campaign import drive, executor, spec

    if workers and cluster:
        raise typer.BadParameter("give --workers or --cluster, not both")
    c = spec.load(file)
    folder = out if out is not None else Path("campaigns") / file.stem
    console = Console(stderr=True)
    t0, first = time.perf_counter(), [-1]
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("runs", total=len(c.runs), rate="")

        def progress(done: int, total: int) -> None:
            if first[0] < 0:
                first[0] = done
            fresh = done - first[0]
            rate = fresh / max(time.perf_counter() - t0, 1e-9)
            bar.update(task, completed=done, rate=f"{rate:.2f} runs/s" if fresh else "")

        df = drive.execute(c, folder, workers, cluster, progress)
    wall = time.perf_counter() - t0
    fresh = len(df) - max(first[0], 0)
    where = f"cluster {cluster}" if cluster else f"{executor.workers(workers)} processes"
    typer.echo(
        f"{len(df)} runs ({fresh} run now, in {wall:.1f} s on {where}):"
        f" {folder / 'runs.parquet'}, {folder / 'report.md'}"
    )
