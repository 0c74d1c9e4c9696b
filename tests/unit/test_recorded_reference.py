"""A recording's trajectory/reference as the reference of a new run, and what it refuses."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest

from lab.core import messages as msgs
from lab.core.trajectory import Trajectory, TrajectoryError
from lab.recording import RecordingWriter
from lab.recording.reference import recorded_reference
from lab.runplan import plan

DURATION_S = 0.2  # 201 samples


def write(
    path: Path, ref: Trajectory, samples: Iterable[int], dt: float = 1e-3, rig: str = "r"
) -> Path:
    """A recording of the reference messages ``samples`` of ``ref``, as the daemon sends them."""
    with RecordingWriter(path) as writer:
        writer.start({"sample_time_s": repr(dt)}, time_ns=1)
        for k in samples:
            message = msgs.Reference(
                msgs.stamp_from_ns(10 + k), k, tuple(ref.angle[k]), tuple(ref.rate[k]),
                float(ref.x[k]), float(ref.y[k]),
            )  # fmt: skip
            writer.write(msgs.key(msgs.Reference, rig), msgs.encode(message), 10 + k)
    return path


@pytest.fixture
def original() -> Trajectory:
    return plan("pid", "circle", None, DURATION_S).reference


def test_the_recorded_reference_is_the_original_bit_for_bit(
    tmp_path: Path, original: Trajectory
) -> None:
    path = write(tmp_path / "r.mcap", original, range(len(original)))
    again = plan("fn", str(path)).reference
    for name in ("t", "angle", "rate", "x", "y"):
        np.testing.assert_array_equal(getattr(again, name), getattr(original, name))
    assert again.source == str(path)
    shorter = recorded_reference(path, 1e-3, 0.1)
    np.testing.assert_array_equal(shorter.angle, original.angle[:101])


@pytest.mark.parametrize(
    ("samples", "dt", "duration", "problem"),
    [
        (range(0), 1e-3, None, "no trajectory/reference topic"),
        ([0, 1, 3, 4], 1e-3, None, "not whole (sample 2)"),
        (range(10), 2e-3, None, "recorded with sample time 0.002 s"),
        (range(10), 1e-3, 1.0, "shorter than --duration 1 s"),
    ],
)
def test_a_reference_that_cannot_be_rerun_is_refused_in_one_line(
    tmp_path: Path,
    original: Trajectory,
    samples: Iterable[int],
    dt: float,
    duration: float | None,
    problem: str,
) -> None:
    path = write(tmp_path / "r.mcap", original, samples, dt)
    with pytest.raises(TrajectoryError, match=r"^[^\n]*$") as caught:
        recorded_reference(path, 1e-3, duration)
    assert problem in str(caught.value)


def test_a_missing_recording_is_named(tmp_path: Path) -> None:
    with pytest.raises(TrajectoryError, match="recording not found"):
        plan("fn", str(tmp_path / "none.mcap"))
