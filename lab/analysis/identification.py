"""A recording as the record ``lab identify`` fits: duty and encoder angle of every sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lab.analysis.reading import load
from lab.analysis.tracking import AnalysisError
from lab.core import JOINTS
from lab.core import messages as msgs
from lab.core.units import DEG_PER_RAD


def duty_and_angle(path: str | Path) -> tuple[np.ndarray, np.ndarray, float]:
    """(duty (n, 2) in [-1, 1], encoder angle (n, 2) in rad, sample time in s) of a recording,
    one row per sample index from its first to its last. A sample without a command holds the
    previous duty (as the device does); one without a state has a NaN angle.

    Raises AnalysisError if the recording has no duty (controller/command) or no rig state.
    """
    df = load(path, topics=(msgs.RigState.SUFFIX, msgs.Command.SUFFIX))
    duty_cols = [f"{j}_duty" for j in JOINTS]
    angle_cols = [f"{j}_deg" for j in JOINTS]
    for cols, topic in ((duty_cols, msgs.Command.SUFFIX), (angle_cols, msgs.RigState.SUFFIX)):
        if any(c not in df or not df[c].notna().any() for c in cols):
            raise AnalysisError(f"{path}: the recording has no {topic} samples (duty and angle)")
    dt = float(df.attrs["sample_time_s"])
    samples = df["sample"].to_numpy()
    first, last = int(np.nanmin(samples)), int(np.nanmax(samples))
    df = df.set_index("sample").reindex(np.arange(first, last + 1))
    duty = df[duty_cols].ffill().fillna(0.0).to_numpy(dtype=np.float64)
    angle = df[angle_cols].to_numpy(dtype=np.float64) / DEG_PER_RAD
    return duty, angle, dt
