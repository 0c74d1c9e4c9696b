"""Tracking metrics of a run, per joint, in degrees: the numbers every command prints."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from lab.core import JOINTS


@dataclass(frozen=True, slots=True)
class JointMetrics:
    """Error statistics of one joint over a run (error = reference - encoder angle)."""

    max_abs_error_deg: float
    rms_error_deg: float
    iae_deg_s: float
    p2p_error_deg: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


LABELS = {
    "max_abs_error_deg": "max |e| (deg)",
    "rms_error_deg": "RMS e (deg)",
    "iae_deg_s": "IAE (deg s)",
    "p2p_error_deg": "peak-to-peak e (deg)",
}
"""How every table and figure heads each field of JointMetrics."""


def tracking(error_deg: np.ndarray, dt: float) -> dict[str, JointMetrics]:
    """Max |e|, RMS e, IAE = sum |e| dt (deg s) and peak-to-peak e, per joint.

    error_deg: shape (n, 2), degrees, one row per sample; dt: sample time in s.
    """
    e = np.asarray(error_deg, dtype=np.float64)
    if e.ndim != 2 or e.shape[1] != len(JOINTS) or len(e) == 0:
        raise ValueError(f"error_deg must have shape (n > 0, 2), got {e.shape}")
    return {
        name: JointMetrics(
            max_abs_error_deg=float(np.max(np.abs(col))),
            rms_error_deg=float(np.sqrt(np.mean(col * col))),
            iae_deg_s=float(np.sum(np.abs(col)) * dt),
            p2p_error_deg=float(np.ptp(col)),
        )
        for name, col in zip(JOINTS, e.T)
    }
