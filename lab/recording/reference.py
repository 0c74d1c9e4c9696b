"""A recording's ``trajectory/reference`` as the reference of a new run (``--trajectory REC.mcap``).

The reference messages hold every sample's joint angles (rad), rates (rad/s) and tip (m) as
float64, so the rebuilt :class:`~lab.core.trajectory.Trajectory` is the recorded run's, bit for
bit, on the grid t = k dt of its samples.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from lab.core import messages as msgs
from lab.core.trajectory import Trajectory, TrajectoryError
from lab.errors import LabError
from lab.recording.reader import Recording


def one_topic(
    path: Path, cls: type[msgs.Message], dt: float, error: type[LabError]
) -> tuple[Recording, str]:
    """The recording at ``path`` and its one topic of ``cls``, for a run of sample time ``dt``
    (s); ``error`` naming the file if it is missing, has no such topic or several rigs', or
    was recorded at another sample time."""
    if not path.is_file():
        raise error(f"{path}: recording not found")
    recording = Recording(path)
    topics = [c.topic for c in recording.channels.values() if c.type is cls]
    if len(topics) != 1:
        found = "no" if not topics else f"{len(topics)} rigs'"
        raise error(f"{path}: {found} {cls.SUFFIX} topic, need one")
    recorded_dt = recording.metadata.get("run", {}).get("sample_time_s")
    if recorded_dt is not None and float(recorded_dt) != dt:
        raise error(
            f"{path}: recorded with sample time {float(recorded_dt)} s, this run's is {dt} s"
        )
    return recording, topics[0]


def recorded_reference(path: Path, dt: float, duration: float | None = None) -> Trajectory:
    """The reference recorded in ``path`` for a run of sample time ``dt`` (s).

    ``duration`` (s) None means all of it; a shorter one keeps the first samples. Raises
    TrajectoryError if the file holds no whole reference (one rig's, samples 0..n-1 without a
    gap), was recorded at another sample time, or is shorter than ``duration``.
    """
    recording, topic = one_topic(path, msgs.Reference, dt, TrajectoryError)
    data = recording.by_topic([topic])[topic]
    table = msgs.decode_many(msgs.Reference, data.payloads)
    order = np.argsort(table["sample"], kind="stable")
    table = table[order]
    k = table["sample"].astype(np.int64)
    if not np.array_equal(k, np.arange(len(k))):
        missing = np.setdiff1d(np.arange(k.max() + 1 if len(k) else 1), k)
        first = f"sample {missing[0]}" if len(missing) else "a repeated sample"
        raise TrajectoryError(f"{path}: the recorded reference is not whole ({first})")
    n = len(k) if duration is None else math.floor(duration / dt + 1e-9) + 1
    if n > len(k):
        raise TrajectoryError(
            f"{path}: the recorded reference lasts {(len(k) - 1) * dt:g} s, "
            f"shorter than --duration {duration:g} s"
        )
    return Trajectory(
        np.arange(n) * dt,
        np.ascontiguousarray(table["angle"][:n]),
        np.ascontiguousarray(table["rate"][:n]),
        np.ascontiguousarray(table["x"][:n]),
        np.ascontiguousarray(table["y"][:n]),
        str(path),
    )
