"""The recorder's captures without a bus: a run's messages, as they would come off it, into
windows around triggers and snapshots of the newest samples; each file read back with
lab.load equals the in-process run's frame on exactly the samples it should hold."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import lab
from lab.analysis.frames import sim_tables
from lab.core import messages as msgs
from lab.recording.capture import Held, WindowedWriter, compile_triggers, write_snapshot
from lab.recording.reader import Recording
from lab.recording.writer import RecordingWriter

RIG, DT, LINKS = "bench", 0.001, (1.0, 0.8)
RUN = {"run_id": "r1", "sample_time_s": repr(DT), "rig": RIG}
LIMIT_AT = 2500  # a limit event's sample


class _Arrived:
    def __init__(self, key: str, payload: bytes, seq: int | None, at: int) -> None:
        self.key, self.payload, self.seq, self.sent_ns, self.received_ns = key, payload, seq, at, at


@pytest.fixture(scope="module")
def run() -> lab.Simulation:
    return lab.sim("fpid", "circle", duration=4.0)


def _arrivals(run: lab.Simulation) -> list[_Arrived]:
    """The run's messages in a bus's order: each topic of sample k after the state of k,
    truth three samples late, and one limit event."""
    tables = sim_tables(run.result)
    n = len(run.frame)
    order = [msgs.RigState.SUFFIX, msgs.Reference.SUFFIX, msgs.Command.SUFFIX]
    order += [s for s in tables if s not in order and s != msgs.RigTruth.SUFFIX]
    out = []
    for k in range(n + 3):
        at = k * 1_000_000
        for suffix in order:
            rows = tables[suffix]
            if k < len(rows):
                key = msgs.rig_key(RIG, suffix)
                out.append(_Arrived(key, rows[k].tobytes(), int(rows[k]["sample"]), at))
        if 0 <= k - 3 < n:
            truth = tables[msgs.RigTruth.SUFFIX][k - 3].tobytes()
            out.append(_Arrived(msgs.rig_key(RIG, msgs.RigTruth.SUFFIX), truth, k - 3, at))
        if k == LIMIT_AT + 2:
            event = msgs.Event.of("device", msgs.EventKind.LIMIT, LIMIT_AT, at, joint="arm")
            out.append(_Arrived(msgs.key(msgs.Event, RIG), msgs.encode(event), None, at))
    return out


def _expected(held: np.ndarray, n: int, pre: int, post: int) -> list[int]:
    return sorted(
        {s for t in np.flatnonzero(held) for s in range(t - pre, t + post + 1) if 0 <= s < n}
    )


@pytest.mark.parametrize(("pre", "post"), [(300, 200), (0, 0), (1000, 50)])
def test_windows_hold_exactly_the_samples_around_each_trigger(
    run: lab.Simulation, tmp_path: Path, pre: int, post: int
) -> None:
    texts = ["abs(arm_err_deg) > 0.45", "limit"]
    triggers = compile_triggers(texts, sim_tables(run.result))
    writer = WindowedWriter(tmp_path / "w.mcap", RecordingWriter, triggers, pre, post, DT, LINKS)
    writer.start(RUN, time_ns=0)
    for i, r in enumerate(_arrivals(run)):
        writer.write(r.key, r.payload, r.received_ns, r.sent_ns, r.seq)
        if i % 40 == 0:  # the recorder's batches
            writer.maybe_flush(r.received_ns)
    writer.close()

    frame = run.frame
    held = (np.abs(frame["arm_err_deg"].to_numpy()) > 0.45) | (frame["sample"] == LIMIT_AT)
    want = _expected(held.to_numpy(), len(frame), pre, post)
    got = lab.load(writer.paths)
    assert got["sample"].tolist() == want
    ours = frame.set_index("sample").loc[got["sample"]]
    for column in ("boom_deg", "arm_duty", "arm_err_deg", "arm_pressure_a_mpa", "arm_ki"):
        if column in got:
            np.testing.assert_array_equal(got[column].to_numpy(), ours[column].to_numpy())
    windows = [Recording(p).metadata["window"] for p in writer.paths]
    assert [int(w["first_sample"]) for w in windows] == [
        s for i, s in enumerate(want) if i == 0 or want[i - 1] != s - 1
    ]
    assert any(
        "limit" in w["triggers"] and int(w["first_sample"]) <= LIMIT_AT <= int(w["last_sample"])
        for w in windows
    )
    assert writer.stats.topics[msgs.key(msgs.RigState, RIG)].missing == 0  # gaps between: left out


def test_a_snapshot_holds_the_newest_samples(run: lab.Simulation, tmp_path: Path) -> None:
    ring = Held(1500, msgs.key(msgs.RigState, RIG))
    arrivals = _arrivals(run)[: 6 * 3000]  # mid-run
    for r in arrivals:
        ring.add(r, r.seq if r.seq is not None else LIMIT_AT)
        ring.trim()
    span, messages = ring.last(1000)
    newest = max(r.seq for r in arrivals if r.key == msgs.key(msgs.RigState, RIG))
    assert span == range(newest - 999, newest + 1)
    path = tmp_path / "snap.mcap"
    path.write_bytes(write_snapshot(span, messages, RUN, None, "zstd"))
    got = lab.load(path)
    states = got.dropna(subset=["boom_deg"])
    assert states["sample"].tolist() == list(span)
    ours = run.frame.set_index("sample").loc[states["sample"]]
    np.testing.assert_array_equal(states["arm_deg"].to_numpy(), ours["arm_deg"].to_numpy())
    assert Recording(path).metadata["snapshot"] == {
        "first_sample": str(span.start),
        "last_sample": str(span.stop - 1),
    }
    span, _ = ring.last(10_000)  # more than it holds: what it holds
    assert len(span) <= 1501


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--trigger", "abs(arm_eror_deg) > 1"], "did you mean arm_err_deg"),
        (["--trigger", "abs(arm_err_deg > 1"], "bad syntax"),
        (["--trigger", "limit", "--split-size", "3"], "take no --split-size"),
        (["--trigger", "limit", "--no-record"], "not with --no-record"),
        (["--trigger", "limit", "--pre", "-1"], "--pre and --post must be >= 0"),
        (["--config", "CONFIG"], "unknown signal 'arm_tork'"),
    ],
)
def test_a_bad_trigger_stops_lab_up_before_anything_runs(
    args: list[str], says: str, tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from lab.cli import app

    config = tmp_path / "triggers.toml"
    config.write_text('[record.triggers]\nwhen = ["arm_tork > 3"]\n')
    record = [] if "--no-record" in args else ["--record", str(tmp_path / "r.mcap")]
    argv = ["up", *record, *(str(config) if a == "CONFIG" else a for a in args)]
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 2, result.output
    assert says in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("r*.mcap"))
