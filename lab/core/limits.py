"""Soft limits: the joint range inside which the device lets a command move the rig.

Each joint has a soft angle range (deg) and each cylinder a soft stroke range (m, from fully
retracted); the device enforces the narrower of the two as joint angle bounds (rad,
``rig.soft_bounds``), on the encoder angle. A duty that drives a joint at or past a bound
further out (positive duty extends the cylinder and raises the joint angle) is zeroed on
that joint; a duty back towards the range passes. ``lab sim`` and the device apply the same
kernel, :func:`hold`, to the controller's duty before the rig's step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

Range = tuple[float, float]


@dataclass(frozen=True, slots=True)
class SoftLimits:
    """The ``[rig.limits]`` table: soft joint ranges (deg) and the soft stroke range (m)."""

    boom_deg: Range  # (min, max) boom angle, deg
    arm_deg: Range  # (min, max) arm angle, deg
    stroke_m: Range  # (min, max) stroke of both cylinders, m from fully retracted

    def __post_init__(self) -> None:
        for name in ("boom_deg", "arm_deg", "stroke_m"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name} must be finite (min, max) with min < max, got {lo, hi}")


def joint_bounds(limits: SoftLimits) -> np.ndarray:
    """The soft joint ranges as bounds, rad [joint, (min, max)] (any plant's; the simulated
    excavator narrows them to its soft stroke range: ``rig.soft_bounds``)."""
    return np.radians(np.array([limits.boom_deg, limits.arm_deg], dtype=np.float64))


@numba.njit(cache=True)
def hold(angle: np.ndarray, duty: np.ndarray, bounds: np.ndarray, out: np.ndarray) -> int:
    """``duty`` into ``out`` with zero on each joint whose ``angle`` (rad) is at or past one of
    its ``bounds`` [joint, (min, max)] (rad) and whose duty drives it further; returns the
    joints held as a bit mask (bit j: joint j)."""
    held = 0
    for j in range(2):
        d = duty[j]
        if (d > 0.0 and angle[j] >= bounds[j, 1]) or (d < 0.0 and angle[j] <= bounds[j, 0]):
            d = 0.0
            held |= 1 << j
        out[j] = d
    return held
