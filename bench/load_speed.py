"""Speed of lab.analysis.load against the plain mcap reader loop, on one recording.

Usage: python bench/load_speed.py [--file RUN.mcap] [--minutes 10] [--repeats 5]
                                  [--baseline-repeats 1] [--keep PATH]

Without --file it simulates FN on the circle for --minutes at the configured sample time
(1 kHz) and records all six topics as the recorder would (RecordingWriter: zstd, 1 MiB
chunks, a flush every second of log time), each payload a row of the run's message arrays.
Both readers then build the same frame in this process, one beside the other (checked
equal): ours, and ``make_reader(f).iter_messages()`` decoding each payload with
``messages.decode``. Times are medians over the repeats, after one untimed warm-up run
(page cache, numba's cache); the baseline runs once by default, as it takes a minute or
two per run and the ratio is two orders of magnitude. Prints samples (frame rows) and
messages per second, and the CPU time of all threads beside the wall time: where other
jobs hold the cores, CPU/wall shows how much of them the run got.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from harness import emit, row
from mcap.reader import make_reader

from lab import analysis, runplan
from lab.core import loop
from lab.core import messages as m
from lab.recording import RecordingWriter

RIG = "excavator"
T0 = 1_700_000_000_000_000_000  # ns: wall clock at sample 0
LATENCY_NS = {  # receive time after the sample's stamp, per topic
    m.RigState.SUFFIX: 40_000,
    m.RigTruth.SUFFIX: 45_000,
    m.Reference.SUFFIX: 60_000,
    m.Command.SUFFIX: 180_000,
    m.TELEMETRY + "fn": 190_000,
}


def make_recording(path: Path, minutes: float, compression: str = "zstd") -> int:
    """Record a simulated FN circle run of ``minutes``; returns the number of samples."""
    return write_recording(path, simulated(minutes), compression)


Simulated = tuple[dict[str, str], np.ndarray, dict[str, tuple[np.ndarray, int]]]


def simulated(minutes: float) -> Simulated:
    """A simulated FN circle run of ``minutes``: run metadata, receive stamps, and per key
    the payload rows and their latency."""
    plan = runplan.plan("fn", "circle", duration_s=minutes * 60.0)
    loop.warm_up(plan.config.rig, plan.controller.make())
    result = loop.simulate(plan.config.rig, plan.controller.make(), plan.reference, plan.dt)
    tables = analysis.sim_tables(result)
    n, dt_ns = len(result.measured), round(plan.dt * 1e9)
    stamps = T0 + np.arange(n, dtype=np.int64) * dt_ns
    rows = {}
    for suffix, table in tables.items():
        table["stamp"]["sec"], table["stamp"]["nanosec"] = divmod(stamps, 10**9)
        rows[m.key(m.REGISTRY[suffix], RIG)] = (
            table.view(np.uint8).reshape(n, -1),
            LATENCY_NS[suffix],
        )
    run = {
        "controller": "fn",
        "trajectory": "circle",
        "model": plan.model,
        "mode": "lockstep",
        "sample_time_s": str(plan.dt),
        "rig": RIG,
        "command_line": "bench/load_speed.py",
    }
    return run, stamps, rows


def write_recording(path: Path, sim: Simulated, compression: str = "zstd") -> int:
    """Write a simulated run as the recorder would; returns the number of samples."""
    run, stamps, rows = sim
    n, events = len(stamps), m.key(m.Event, RIG)
    with RecordingWriter(path, compression=compression) as writer:
        writer.start(run, time_ns=T0)
        for k in range(n):
            for key, (raw, latency) in rows.items():
                writer.write(key, raw[k].tobytes(), int(stamps[k]) + latency)
            if k in (0, n - 1):
                kind = "started" if k == 0 else "stopped"
                event = m.Event(m.stamp_from_ns(int(stamps[k])), k, "device", kind, {})
                writer.write(events, m.encode(event), int(stamps[k]) + 50_000)
    return n


def plain(path: Path) -> pd.DataFrame:
    """The baseline: the mcap reader's message loop, one ``messages.decode`` per payload."""
    decoded: dict[type[m.Message], list[m.Message]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        run = next(r.metadata for r in reader.iter_metadata() if r.name == "run")
        for _, channel, message in reader.iter_messages():
            cls = m.parse_key(channel.topic)[1]
            if cls.ENCODING == "cdr":
                decoded.setdefault(cls, []).append(m.decode(cls, message.data))
    tables = {}
    for cls, items in decoded.items():
        table = np.zeros(len(items), m.dtype(cls))
        for f in dataclasses.fields(cls):
            if f.name != "stamp":
                table[f.name] = [getattr(x, f.name) for x in items]
        tables[cls.SUFFIX] = analysis.Payloads.of(table)
    return analysis.frame(tables, float(run["sample_time_s"]), analysis.default_links())


def timed(
    fn: Callable[[Path], pd.DataFrame], path: Path, repeats: int
) -> tuple[float, float, pd.DataFrame]:
    """Median wall and CPU time (s) of ``fn(path)``, and its frame."""
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        df = fn(path)
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu), df


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--file", type=Path, help="an existing recording (default: make one)")
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the made recording")
    ap.add_argument("--repeats", type=int, default=5, help="runs of lab.analysis.load")
    ap.add_argument("--baseline-repeats", type=int, default=1, help="runs of the mcap loop")
    ap.add_argument("--keep", type=Path, help="write the made recording here and keep it")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.file
        if path is None:
            path = args.keep or Path(tmp) / "bench.mcap"
            start = time.perf_counter()
            n = make_recording(path, args.minutes)
            print(
                f"recorded {n} samples in {time.perf_counter() - start:.1f} s: {path} "
                f"({path.stat().st_size / 1e6:.0f} MB)",
                file=sys.stderr if args.json else sys.stdout,
            )
        analysis.load(path)  # warm-up: page cache, numba cache
        ours_s, ours_cpu, ours = timed(analysis.load, path, args.repeats)
        base_s, base_cpu, base = timed(plain, path, args.baseline_repeats)
        pd.testing.assert_frame_equal(ours, base)
        rows = len(ours)
        messages = analysis.scan_file(path).message_count
        if args.json:
            speed = f"{rows / ours_s / 1e6:.2f} M samples/s"
            plain_speed = f"{rows / base_s / 1e6:.3f} M samples/s (mcap reader loop)"
            what = f"lab.load of a {rows / 60_000:.3g}-minute 1 kHz recording"
            emit(
                [row(what, speed, plain_speed, f"{base_s / ours_s:.0f}x")],
                samples=rows,
                messages=messages,
                seconds={"load": ours_s, "plain": base_s},
            )
            return
        print(
            f"{rows} samples, {messages} messages; "
            f"medians of {args.repeats} and {args.baseline_repeats} runs"
        )
        for name, s, cpu in (
            ("lab.analysis.load", ours_s, ours_cpu),
            ("mcap iter_messages + decode", base_s, base_cpu),
        ):
            print(
                f"  {name:28s} {s:8.3f} s (cpu {cpu:7.3f} s)  {rows / s / 1e6:7.3f} M samples/s  "
                f"{messages / s / 1e6:7.3f} M messages/s"
            )
        print(f"  ratio {base_s / ours_s:.1f}x")


if __name__ == "__main__":
    main()
