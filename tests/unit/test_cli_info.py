"""`lab info` through typer's CliRunner (an 80-column console): topic names print whole."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from lab.cli import app
from lab.core import messages as msgs
from lab.recording import RecordingWriter

RIG = "excavator-with-a-long-name"
TEL = msgs.telemetry_type("a_controller_with_a_long_name", (("p", "V"),))


def test_info_prints_every_topic_name_whole(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    zero = (0.0, 0.0)
    with RecordingWriter(path) as writer:
        writer.start({"rig": RIG, "sample_time_s": "0.001"}, time_ns=1)
        for k in range(3):
            stamp = msgs.stamp_from_ns(1_000_000 * k)
            command = msgs.Command(stamp, k, zero)
            telemetry = TEL(stamp, k, zero, zero)
            for message in (command, telemetry):
                payload = msgs.encode(message)
                writer.write(msgs.key(type(message), RIG), payload, 10 + k)
        changed = {"pid": {"kp_v_per_deg": {"old": 1.0, "new": 3.0}}}
        event = msgs.Event.of("controller", msgs.EventKind.PARAMS, 2, 5, changed=changed)
        writer.write(msgs.key(msgs.Event, RIG), msgs.encode(event), 20)
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 0, result.output
    assert "at 0.002 s: params pid kp_v_per_deg 1.0 -> 3.0" in result.stdout
    for cls in (msgs.Command, TEL):
        assert msgs.key(cls, RIG) in result.stdout


def cut_recording(path: Path, ahead: int, samples: int) -> Path:
    """States of ``samples`` samples, the reference ``ahead`` samples ahead of them (as the
    trajectory runs ahead of the rig), the file cut in its last third."""
    with RecordingWriter(path, flush_interval_ns=50_000_000) as writer:
        writer.start({"rig": "excavator", "sample_time_s": "0.001"}, time_ns=1)
        for k in range(samples):
            now = 1_000_000 * k
            stamp = msgs.stamp_from_ns(now)
            state = msgs.RigState(stamp, k, k * 1e-3, (0.1, 0.2), (1, 2))
            ref = msgs.Reference(stamp, k + ahead, (0.1, 0.2), (0.0, 0.0), 0.6, 0.5)
            writer.write(msgs.key(msgs.RigState, "excavator"), msgs.encode(state), now)
            writer.write(msgs.key(msgs.Reference, "excavator"), msgs.encode(ref), now)
            writer.maybe_flush(now)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    return path


@pytest.mark.filterwarnings("ignore::lab.recording.TruncatedRecordingWarning")
def test_a_cut_recording_counts_what_the_rig_measured_and_says_where_topics_end(
    tmp_path: Path,
) -> None:
    import lab

    path = cut_recording(tmp_path / "cut.mcap", 1000, 3000)
    out = lab.analysis.info(path)
    state = out["topics"]["lab/excavator/rig/state"]
    assert out["samples"] == state["count"] < state["count"] + 1000
    assert out["topics"]["lab/excavator/trajectory/reference"]["last_sample"] > state["last_sample"]
    result = CliRunner().invoke(app, ["info", str(path)])
    head = result.stdout.splitlines()[0]
    assert head.startswith(f"{path}: {state['count']} samples, ")
    assert (
        f"the topics end at sample rig/state {state['last_sample']}, trajectory/reference" in head
    )


def test_the_cli_shows_a_recordings_warning_as_one_plain_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys
    import warnings

    import lab.cli

    path = cut_recording(tmp_path / "cut.mcap", 0, 2000)
    monkeypatch.setattr(sys, "argv", ["lab", "info", str(path)])
    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # put back after
    with warnings.catch_warnings(), pytest.raises(SystemExit) as exited:
        warnings.simplefilter("default")
        lab.cli.main()
    assert exited.value.code == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"lab: warning: {path}: truncated at byte")
