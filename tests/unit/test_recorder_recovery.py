"""On start the recorder recovers the unfinished lab recordings beside its output, only those."""

from __future__ import annotations

from pathlib import Path

from lab.core import messages as msgs
from lab.recorder import recover_unfinished
from lab.recording import Recording, RecordingWriter, is_unfinished


def _truncated(path: Path, profile: str, samples: int = 3000) -> None:
    writer = RecordingWriter(path, profile=profile)
    writer.start({"controller": "pid"}, time_ns=1)
    key = msgs.key(msgs.RigState, "excavator")
    for k in range(samples):
        state = msgs.RigState(
            msgs.stamp_from_ns(10**9 + k * 10**6), k, k * 1e-3, (0.1, 0.2), (1, 2)
        )
        writer.write(key, msgs.encode(state), 10**9 + k * 10**6)
        writer.maybe_flush(10**9 + k * 10**6)
    writer.flush(10**10)
    data = path.read_bytes()  # as a killed recorder leaves it: no summary, no footer
    writer.close()
    path.write_bytes(data)


def test_recovers_lab_recordings_in_place(tmp_path: Path) -> None:
    ours, foreign = tmp_path / "run.mcap", tmp_path / "other.mcap"
    _truncated(ours, "lab")
    _truncated(foreign, "")
    assert recover_unfinished(tmp_path) == [ours]
    assert not is_unfinished(ours) and is_unfinished(foreign)
    assert (tmp_path / "run.mcap.truncated").exists()
    assert Recording(ours).channels[msgs.key(msgs.RigState, "excavator")].count == 3000


def test_leaves_a_recording_a_live_recorder_is_writing(tmp_path: Path) -> None:
    live = RecordingWriter(tmp_path / "live.mcap")  # a second recorder beside this one
    live.start({"controller": "pid"}, time_ns=1)
    live.flush(2)
    assert is_unfinished(tmp_path / "live.mcap")
    assert recover_unfinished(tmp_path) == []
    live.close()
    assert not is_unfinished(tmp_path / "live.mcap")
    assert not (tmp_path / "live.mcap.truncated").exists()
