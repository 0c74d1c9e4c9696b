"""Recordings in segments (split by size or duration, joined on reading), compression, a
full disk, and recordings with nothing readable, from the writer to `lab info`."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import lab
from lab import analysis
from lab import recording as r
from lab.cli import app
from lab.core import messages as m
from lab.recording.segments import SegmentedWriter, segment_path, segment_paths, sources

RIG = "excavator"
T0, DT = 1_700_000_000_000_000_000, 1_000_000  # ns
RUN = {"rig": RIG, "sample_time_s": "0.001", "controller": "pid"}
runner = CliRunner()


def feed(writer: r.RecordingWriter | SegmentedWriter, samples: range) -> None:
    """State, reference and command of each sample, at 1 kHz of log time."""
    for k in samples:
        stamp, now = m.stamp_from_ns(T0 + k * DT), T0 + k * DT
        a = 0.001 * k
        writer.write(
            m.key(m.RigState, RIG), m.encode(m.RigState(stamp, k, k * 1e-3, (a, -a), (k, -k))), now
        )
        writer.write(
            m.key(m.Reference, RIG),
            m.encode(m.Reference(stamp, k, (a, a), (0.0, 0.0), 1.0, 0.0)),
            now,
        )
        writer.write(m.key(m.Command, RIG), m.encode(m.Command(stamp, k, (0.1, -0.1))), now)
        writer.maybe_flush(now)


def segmented(base: Path, samples: range, **split: int) -> list[Path]:
    writer = SegmentedWriter(
        base, lambda p: r.RecordingWriter(p, flush_interval_ns=100 * DT), **split
    )
    writer.start(RUN, time_ns=T0)
    feed(writer, samples)
    total = writer.close()
    assert total.topics[m.key(m.RigState, RIG)].count == len(samples)
    return writer.paths


def whole(path: Path, samples: range, compression: str = "zstd") -> Path:
    with r.RecordingWriter(path, flush_interval_ns=100 * DT, compression=compression) as writer:
        writer.start(RUN, time_ns=T0)
        feed(writer, samples)
    return path


def test_a_duration_split_gives_numbered_segments_each_readable_alone(tmp_path: Path) -> None:
    paths = segmented(tmp_path / "run.mcap", range(1000), split_ns=300 * DT)
    assert paths == segment_paths(tmp_path / "run.mcap")
    assert [p.name for p in paths] == [
        "run-000.mcap",
        "run-001.mcap",
        "run-002.mcap",
        "run-003.mcap",
    ]
    for p in paths:
        assert not r.is_unfinished(p)
        assert r.Recording(p).metadata["run"] == RUN
    first = lab.load(paths[0])
    assert first["sample"].iloc[0] == 0 and 300 <= len(first) <= 400


def test_a_size_split_rotates_at_the_first_flush_past_the_size(tmp_path: Path) -> None:
    paths = segmented(tmp_path / "run.mcap", range(3000), split_bytes=40_000)
    sizes = [p.stat().st_size for p in paths]
    assert len(paths) >= 3 and all(s >= 40_000 for s in sizes[:-1]), sizes


@pytest.mark.parametrize("given", ["name", "glob", "list"])
def test_load_joins_segments_in_sample_order_as_one_file_reads(tmp_path: Path, given: str) -> None:
    paths = segmented(tmp_path / "run.mcap", range(1000), split_ns=250 * DT)
    expected = lab.load(whole(tmp_path / "whole.mcap", range(1000)))
    source = {
        "name": tmp_path / "run.mcap",
        "glob": str(tmp_path / "run-*.mcap"),
        "list": list(reversed(paths)),  # any order: joined by sample index
    }[given]
    joined = lab.load(source)
    assert joined.equals(expected)


def test_overlapping_segments_count_each_sample_once(tmp_path: Path) -> None:
    """A restarted recorder's segment starts with samples the killed one had written."""
    whole(segment_path(tmp_path / "run.mcap", 0), range(0, 600))
    whole(segment_path(tmp_path / "run.mcap", 1), range(400, 1000))
    df = lab.load(tmp_path / "run.mcap")
    assert df["sample"].tolist() == list(range(1000))
    out = analysis.info(tmp_path / "run.mcap")
    state = out["topics"][m.key(m.RigState, RIG)]
    assert state["count"] == 1000 and state["missing"] == 0 and state["backwards"] == 0
    assert len(out["segments"]) == 2


def test_summary_total_counts_a_gap_between_segments(tmp_path: Path) -> None:
    whole(segment_path(tmp_path / "run.mcap", 0), range(0, 500))
    whole(segment_path(tmp_path / "run.mcap", 1), range(600, 1000))
    parts = [r.Recording(p).summary for p in segment_paths(tmp_path / "run.mcap")]
    state = r.Summary.total([p for p in parts if p]).topics[m.key(m.RigState, RIG)]
    assert (state.count, state.missing, state.gaps, state.first, state.last) == (
        900,
        100,
        1,
        0,
        999,
    )


def test_info_and_report_take_segments_on_the_command_line(tmp_path: Path) -> None:
    paths = segmented(tmp_path / "run.mcap", range(1000), split_ns=400 * DT)
    result = runner.invoke(app, ["info", *map(str, paths), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["samples"] == 1000 and out["segments"] == [str(p) for p in paths]
    result = runner.invoke(app, ["report", str(tmp_path / "run-*.mcap")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "run_report" / "report.md").exists()


def test_a_glob_that_matches_nothing_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(r.RecordingError, match="no recording matches"):
        sources(str(tmp_path / "nothing-*.mcap"))


@pytest.mark.parametrize("compression", r.writer.COMPRESSIONS)
def test_every_compression_loads_the_same(tmp_path: Path, compression: str) -> None:
    path = whole(tmp_path / f"{compression}.mcap", range(500), compression)
    base = lab.load(whole(tmp_path / "plain.mcap", range(500), "none"))
    assert lab.load(path).equals(base)
    scan = r.arrays.scan_file(path)  # the record-splitting reader, not the indexed one
    assert not scan.problems and len(scan.topics[m.key(m.RigState, RIG)]) == 500


@pytest.mark.parametrize("verb", ["info", "report"])
def test_nothing_readable_is_one_line_and_a_non_zero_exit(tmp_path: Path, verb: str) -> None:
    path = tmp_path / "junk.mcap"
    path.write_bytes(r.MAGIC + bytes(range(256)))
    result = runner.invoke(app, [verb, str(path)])
    assert result.exit_code != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "nothing readable" in lines[0] and "junk.mcap" in lines[0], lines


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_a_full_disk_is_a_recording_error_naming_the_file_and_its_filesystem() -> None:
    writer = r.RecordingWriter("/dev/full", flush_interval_ns=10 * DT)
    with pytest.raises(r.RecordingError, match=r"cannot write /dev/full on /dev: No space left"):
        writer.start(RUN, time_ns=T0)
    with pytest.raises(r.RecordingError, match="No space left"):
        feed(writer, range(10))
    stats = writer.close()  # no second failure: the counters of what came
    assert isinstance(stats, r.Summary)


def test_a_truncated_segment_still_joins(tmp_path: Path) -> None:
    paths = segmented(tmp_path / "run.mcap", range(1000), split_ns=500 * DT)
    data = paths[1].read_bytes()
    paths[1].write_bytes(data[: len(data) // 2])
    with pytest.warns(r.TruncatedRecordingWarning, match="run-001.mcap"):
        df = lab.load(tmp_path / "run.mcap")
    k = df["sample"].to_numpy()
    assert k[0] == 0 and np.all(np.diff(k) > 0) and 500 < len(k) < 1000


def test_record_options_take_the_config_with_the_command_line_over_it(tmp_path: Path) -> None:
    from lab.config import load
    from lab.recording.options import RecordOptions

    cfg = load().record
    plain = RecordOptions.resolve(tmp_path / "a.mcap", cfg)
    assert (plain.compression, plain.segmented, plain.restart) == ("zstd", False, False)
    split = RecordOptions.resolve(tmp_path / "a.mcap", cfg, compression="lz4", split_s=60.0)
    assert split.segmented and not split.restart
    assert split.argv()[split.argv().index("--compression") + 1] == "lz4"
    again = RecordOptions.resolve(tmp_path / "a.mcap", cfg, restart=True)
    assert again.segmented and again.restart and "--segmented" in again.argv()
    writer = again.writer()
    assert isinstance(writer, SegmentedWriter)
    writer.close()
    assert segment_paths(tmp_path / "a.mcap") == [tmp_path / "a-000.mcap"]
    with pytest.raises(lab.errors.ConfigError, match="split"):
        RecordOptions.resolve(tmp_path / "a.mcap", cfg, split_mb=-1.0)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('[record]\nrestart = ["device"]\n', "only the recorder"),
        ('[record]\ncompression = "gzip"\n', "compression"),
        ("[record]\nsplit_size_mb = -2\n", "split_size_mb"),
    ],
)
def test_record_config_is_checked(tmp_path: Path, text: str, needle: str) -> None:
    from lab.config import load

    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(lab.errors.ConfigError, match=needle):
        load(path)


def run_file(path: Path, samples: range, run_id: str) -> Path:
    with r.RecordingWriter(path, flush_interval_ns=100 * DT) as writer:
        writer.start({**RUN, "run_id": run_id}, time_ns=T0)
        feed(writer, samples)
    return path


def test_files_of_two_runs_are_listed_apart_refused_together_or_stacked(tmp_path: Path) -> None:
    a = run_file(tmp_path / "a.mcap", range(300), "aaaa")
    b = run_file(tmp_path / "b.mcap", range(500), "bbbb")
    with pytest.raises(r.RecordingError) as info:
        lab.load([a, b])
    message = str(info.value)
    assert "hold 2 runs: aaaa (a.mcap); bbbb (b.mcap)" in message and "\n" not in message
    stacked = lab.load([a, b], runs="concat")
    assert len(stacked) == 800 and list(stacked["run"].unique()) == ["aaaa", "bbbb"]
    assert (stacked[stacked["run"] == "bbbb"]["sample"] == np.arange(500)).all()
    listed = analysis.info([a, b])["runs"]
    assert [x["samples"] for x in listed] == [300, 500]
    text = runner.invoke(app, ["info", str(a), str(b)])
    assert text.exit_code == 0 and "run 1 of 2:" in text.output and "run 2 of 2:" in text.output
    refused = runner.invoke(app, ["report", str(a), str(b), "--out", str(tmp_path / "rep")])
    assert refused.exit_code == 2 and "hold 2 runs" in refused.output
    assert len(refused.output.strip().splitlines()) == 1


def test_the_segments_of_one_run_join_in_sample_order(tmp_path: Path) -> None:
    first = run_file(tmp_path / "r-000.mcap", range(400), "cccc")
    second = run_file(tmp_path / "r-001.mcap", range(400, 700), "cccc")
    joined = lab.load([second, first])
    assert len(joined) == 700 and (joined["sample"] == np.arange(700)).all()
    assert "runs" not in analysis.info([first, second])
