"""Chunk compression: what zstd and lz4 cost the recorder and the readers, against none.

Usage: python bench/record_compression.py [--minutes 2] [--repeats 3]

Simulates FN on the circle for --minutes (1 kHz, six topics, as bench/load_speed.py) and
writes it with each compression (RecordingWriter, as the recorder does: 1 MiB chunks, a
flush every second of log time). For each it prints the file size, the writer's CPU time
per message (what the recorder pays), and the readers' wall time: ``lab.load`` (the
indexed path) and ``scan_file`` (the path of truncated or damaged files), medians over the
repeats after one warm-up, each as a ratio against no compression. The frames are checked
equal across compressions. ``--json`` prints one object with a row per figure
(bench/harness.py).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd
from harness import emit, row
from load_speed import simulated, write_recording

from lab import analysis
from lab.recording.writer import COMPRESSIONS


def median_s(repeats: int, clock: Callable[[], float], fn: Callable[..., Any], *args: Any) -> float:
    """Median time of ``fn(*args)`` over ``repeats`` runs, on ``clock`` (s)."""
    times = []
    for _ in range(repeats):
        start = clock()
        fn(*args)
        times.append(clock() - start)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=2.0, help="length of the simulated run")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of each step")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    sim = simulated(args.minutes)
    messages = sum(len(rows) for rows, _ in sim[2].values())
    with tempfile.TemporaryDirectory() as tmp:
        rows: dict[str, tuple[float, float, float, float]] = {}
        frames = {}
        for compression in ("none", *[c for c in COMPRESSIONS if c != "none"]):
            path = Path(tmp) / f"{compression}.mcap"
            cpu, wall = time.process_time, time.perf_counter
            write_s = median_s(args.repeats, cpu, write_recording, path, sim, compression)
            analysis.load(path)  # warm-up: page cache, numba's cache
            load_s = median_s(args.repeats, wall, analysis.load, path)
            scan_s = median_s(args.repeats, wall, analysis.scan_file, path)
            frames[compression] = analysis.load(path)
            rows[compression] = (path.stat().st_size / 1e6, write_s, load_s, scan_s)
        for compression, df in frames.items():
            pd.testing.assert_frame_equal(df, frames["none"], obj=compression)
    size0, write0, load0, scan0 = rows["none"]
    if args.json:
        table = []
        for compression, (size, write, load, _) in rows.items():
            if compression != "none":
                per = write / messages * 1e9
                table += [
                    row(
                        f"{compression}: file",
                        f"{size:.1f} MB",
                        f"{size0:.1f} MB",
                        f"{size / size0:.2f}x",
                    ),
                    row(
                        f"{compression}: writer CPU per message",
                        f"{per:.0f} ns",
                        f"{write0 / messages * 1e9:.0f} ns",
                        f"{write / write0:.2f}x",
                    ),
                    row(
                        f"{compression}: lab.load",
                        f"{load:.3f} s",
                        f"{load0:.3f} s",
                        f"{load / load0:.2f}x",
                    ),
                ]
        emit(table, samples=len(frames["none"]), messages=messages)
        return
    print(f"{len(frames['none'])} samples, {messages} messages; medians of {args.repeats} runs")
    for compression, (size, write, load, scan) in rows.items():
        print(
            f"  {compression:5s} {size:7.1f} MB ({size / size0:5.2f}x)  "
            f"write {write / messages * 1e9:6.0f} ns cpu/message ({write / write0:4.2f}x)  "
            f"lab.load {load:6.3f} s ({load / load0:4.2f}x)  "
            f"scan_file {scan:6.3f} s ({scan / scan0:4.2f}x)"
        )


if __name__ == "__main__":
    main()
