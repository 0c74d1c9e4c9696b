"""A campaign's output folder: its rows as they come, resumable, then the whole table.

``campaign.json`` names the campaign (its file and digest: a folder holds one campaign's
rows); ``rows.jsonl`` takes each row as its run ends, one JSON line, flushed, so an
interrupted campaign loses at most the runs it had not finished; ``runs.parquet`` and
``runs.csv`` are the table, a row per run in the campaign's order, once every run is in.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from lab.campaign.spec import Campaign
from lab.errors import ConfigError

META, ROWS, TABLE, CSV = "campaign.json", "rows.jsonl", "runs.parquet", "runs.csv"


class Store:
    """The rows of ``campaign`` in ``out``: those of an earlier, interrupted run of it kept
    (a partly written last line dropped), each run's row at most once."""

    def __init__(self, out: Path, campaign: Campaign) -> None:
        self.out, self._campaign = out, campaign
        try:
            out.mkdir(parents=True, exist_ok=True)
            meta = out / META
            about = {"file": str(campaign.path), "digest": campaign.digest}
            if meta.exists():
                held = json.loads(meta.read_text())
                if held.get("digest") != campaign.digest:
                    raise ConfigError(
                        f"{out}: holds the rows of another campaign ({held.get('file')});"
                        " give another --out, or remove it"
                    )
            else:
                meta.write_text(json.dumps(about | {"runs": len(campaign.runs)}) + "\n")
            self.rows = _read(out / ROWS)
            self._file = open(out / ROWS, "a")  # noqa: SIM115 - held open until close()
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{out}: cannot keep a campaign's rows here ({exc})") from None

    @property
    def done(self) -> set[int]:
        """The indices of the runs whose rows are in."""
        return set(self.rows)

    def add(self, row: dict[str, Any]) -> None:
        """Keep ``row`` (once: a second row of one run is ignored) and flush it to the file."""
        if row["run"] in self.rows:
            return
        self.rows[row["run"]] = row
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def table(self) -> pd.DataFrame:
        """The rows in, in the campaign's order."""
        return frame([self.rows[i] for i in sorted(self.rows)], self._campaign)

    def write(self) -> pd.DataFrame:
        """Write the whole table as Parquet and CSV; the table."""
        df = self.table()
        df.to_parquet(self.out / TABLE, index=False)
        df.to_csv(self.out / CSV, index=False)
        return df


def frame(rows: list[dict[str, Any]], campaign: Campaign) -> pd.DataFrame:
    """The table of ``rows``, with the campaign in its attrs."""
    df = pd.DataFrame(rows)
    df.attrs.update(campaign=str(campaign.path), seed=campaign.seed, digest=campaign.digest)
    return df


def load(folder: Path) -> pd.DataFrame:
    """The table a campaign wrote into ``folder`` (its ``runs.parquet``)."""
    path = Path(folder) / TABLE
    if not path.is_file():
        raise ConfigError(f"{folder}: no campaign table ({TABLE}): the campaign has not ended")
    df = pd.read_parquet(path)
    about = json.loads((Path(folder) / META).read_text())
    df.attrs.update(campaign=about["file"], digest=about["digest"])
    return df


def _read(path: Path) -> dict[int, dict[str, Any]]:
    rows: dict[int, dict[str, Any]] = {}
    if not path.exists():
        return rows
    data = path.read_bytes()
    whole = data[: data.rfind(b"\n") + 1]  # a line cut short by an interruption is dropped
    if len(whole) != len(data):
        with open(path, "r+b") as f:
            f.truncate(len(whole))
    for line in whole.decode().splitlines():
        row = json.loads(line)
        rows.setdefault(row["run"], row)
    return rows
