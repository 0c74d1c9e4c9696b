"""Step responses of a frame whose reference is a step table (paper Case 1)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from lab.core import JOINTS

__all__ = ["SETTLING_BAND", "STEP_COLUMNS", "is_stepwise", "step_metrics"]

SETTLING_BAND = (0.02, 0.2)  # settled: within max(2 % of the step, 0.2 deg) of the target
STEP_COLUMNS = (
    "t_s",
    "from_deg",
    "to_deg",
    "rise_time_s",
    "overshoot_deg",
    "overshoot_pct",
    "settling_time_s",
    "final_error_deg",
)


def is_stepwise(df: pd.DataFrame) -> bool:
    """Whether the reference is piecewise constant: it changes on at most 1 % of the samples
    (a step table), not on nearly every one (a circle, ramps)."""
    if any(f"{j}_ref_deg" not in df for j in JOINTS):
        return False
    ref = df[[f"{j}_ref_deg" for j in JOINTS]].dropna().to_numpy()
    changes = int(np.count_nonzero(np.any(ref[1:] != ref[:-1], axis=1)))
    return 0 < changes <= 0.01 * len(ref)


def step_metrics(df: pd.DataFrame) -> pd.DataFrame:
    """Response to each step of a stepwise reference, per joint (index joint, step 1..).

    A step starts at a sample whose reference differs from the one before (the first row
    is the initial hold, not a step) and lasts until the joint's next step or the end. With
    y0 the encoder angle at its start, r the new reference and A = r - y0:

    - rise_time_s: 10-90 %: from the first sample with (y - y0)/A >= 0.1 to the first with
      >= 0.9 (NaN if it never gets there)
    - overshoot_deg: max(0, max over the step of (y - r) sign A); overshoot_pct: of |A|
    - settling_time_s: from the step to the first sample after which |y - r| stays within
      max(2 % of |A|, 0.2 deg) until the step ends (NaN if the last sample is outside)
    - final_error_deg: r - y at the step's last sample

    Empty (with these columns) when the reference is not stepwise (:func:`is_stepwise`).
    """
    index = pd.MultiIndex.from_arrays([[], []], names=["joint", "step"])
    if not is_stepwise(df):
        return pd.DataFrame(columns=list(STEP_COLUMNS), index=index, dtype=float)
    rows: list[tuple[float, ...]] = []
    keys: list[tuple[str, int]] = []
    for joint in JOINTS:
        part = df[[f"{joint}_ref_deg", f"{joint}_deg"]].dropna()
        t, r, y = part.index.to_numpy(np.float64), *part.to_numpy().T
        starts = np.flatnonzero(r[1:] != r[:-1]) + 1
        for k, (k0, k1) in enumerate(zip(starts, [*starts[1:], len(r)]), 1):
            keys.append((joint, k))
            rows.append((t[k0], r[k0 - 1], r[k0], *_step(t[k0:k1] - t[k0], r[k0], y[k0:k1])))
    return pd.DataFrame(
        rows, pd.MultiIndex.from_tuples(keys, names=["joint", "step"]), list(STEP_COLUMNS)
    )


def _step(t: np.ndarray, target: float, y: np.ndarray) -> tuple[float, ...]:
    """rise time, overshoot (deg, %), settling time and final error of one step response."""
    amplitude = target - y[0]
    size = abs(amplitude)
    rise = overshoot = pct = math.nan
    if size > 0:
        progress = (y - y[0]) / amplitude
        reach = [np.flatnonzero(progress >= level) for level in (0.1, 0.9)]
        if all(len(x) for x in reach):
            rise = float(t[reach[1][0]] - t[reach[0][0]])
        overshoot = max(0.0, float(np.max((y - target) * np.sign(amplitude))))
        pct = 100.0 * overshoot / size
    outside = np.flatnonzero(np.abs(y - target) > max(SETTLING_BAND[0] * size, SETTLING_BAND[1]))
    if not len(outside):
        settling = 0.0
    elif outside[-1] == len(y) - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    return rise, overshoot, pct, settling, float(target - y[-1])
