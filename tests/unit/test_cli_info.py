"""`lab info` through typer's CliRunner (an 80-column console): topic names print whole."""

from __future__ import annotations

from pathlib import Path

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
