"""A campaign from its file to its table: the runs not yet in, on an executor, each row kept
as it comes, then the table and its report.

A local worker process that dies (killed, out of memory) breaks the pool: the runs it had
not returned go to a new pool, at most :data:`RESTARTS` times. A Dask cluster reschedules
a dead worker's tasks itself. Either way each run's row is kept once.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack, nullcontext
from pathlib import Path

import pandas as pd

from lab.campaign import summary
from lab.campaign.executor import executor
from lab.campaign.rows import row
from lab.campaign.spec import Campaign
from lab.campaign.table import Store
from lab.errors import LabError

RESTARTS = 3  # new local pools after a worker died, before the campaign gives up

Progress = Callable[[int, int], None]  # (runs in, runs in all)


class CampaignError(LabError):
    """The campaign could not go on (its rows so far are kept)."""

    exit_code = 1


def execute(
    campaign: Campaign,
    out: Path,
    workers: int = 0,
    cluster: str | None = None,
    progress: Progress | None = None,
) -> pd.DataFrame:
    """Run every run of ``campaign`` whose row ``out`` does not hold yet (``--workers``,
    ``--cluster``: :func:`lab.campaign.executor.executor`), then write the table and the
    report into ``out``; the table."""
    with ExitStack() as stack:  # a cluster is joined (its workers checked) before out is
        cluster_ex = stack.enter_context(executor(0, cluster)) if cluster else None
        store = Store(out, campaign)
        stack.callback(store.close)
        total = len(campaign.runs)
        tell = progress or (lambda done, total: None)
        todo = [r for r in campaign.runs if r.index not in store.done]
        tell(total - len(todo), total)
        for _ in range(RESTARTS + 1):
            if not todo:
                break
            with nullcontext(cluster_ex) if cluster_ex else executor(workers) as ex:
                futures = [ex.submit(row, r) for r in todo]
                try:
                    for future in as_completed(futures):
                        store.add(future.result())
                        tell(len(store.done), total)
                except BrokenProcessPool:
                    pass  # a worker died: what it had not returned goes to a new pool
            todo = [r for r in todo if r.index not in store.done]
        if todo:
            raise CampaignError(
                f"{len(todo)} runs not done: the local workers died {RESTARTS + 1} times"
                f" (the {len(store.done)} rows in are kept in {out})"
            )
        df = store.write()
    summary.write(df, campaign, out)
    return df
