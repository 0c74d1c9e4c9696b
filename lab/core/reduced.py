"""The reduced model's parameters: one first-order MMP per joint, and their block in P.

Per joint, tau vdot + v = K(u') u' on the piston speed v (m/s), with u' the shifted deadzone
of the PWM voltage and K = K+ extending or K- retracting (docs/MODEL.md "Reduced-order default";
the kernel is ``lab.core.rig``'s). Each value is one number for both joints or a (boom, arm)
pair: ``lab identify`` fits one per joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

R_GAIN_EXTEND, R_GAIN_RETRACT, R_TAU, R_SHIFT, R_CREEP = range(5)
NRED = 5  # values per joint in P; the arm's block follows the boom's

FIELDS_REDUCED = (
    "gain_extend_m_s_v",
    "gain_retract_m_s_v",
    "time_constant_s",
    "shift_deadzone_v",
    "creep_m_s",
)
"""The fields of ReducedParams in the order of R_GAIN_EXTEND .. R_CREEP."""
Pair = float | tuple[float, float]
"""A reduced-model value: one number for both joints, or [boom, arm]."""


@dataclass(frozen=True, slots=True)
class ReducedParams:
    """First-order duty-to-piston-speed model of each MMP; every value stored as the
    (boom, arm) pair."""

    gain_extend_m_s_v: Pair  # K+, piston speed per volt extending, m/s/V
    gain_retract_m_s_v: Pair  # K-, piston speed per volt retracting, m/s/V
    time_constant_s: Pair  # tau, s
    shift_deadzone_v: Pair  # u' = sign(u) max(0, |u| - shift), V
    creep_m_s: Pair  # piston speed at u' = 0 (negative retracts), m/s

    def __post_init__(self) -> None:
        for name in FIELDS_REDUCED:
            value = getattr(self, name)
            object.__setattr__(
                self,
                name,
                (float(value), float(value)) if isinstance(value, int | float) else value,
            )
        for name in ("gain_extend_m_s_v", "gain_retract_m_s_v", "time_constant_s"):
            if not all(v > 0 for v in getattr(self, name)):
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not all(v >= 0 for v in self.shift_deadzone_v):
            raise ValueError(f"shift_deadzone_v must be >= 0, got {self.shift_deadzone_v}")
        if not all(abs(v) <= 1e-3 for v in self.creep_m_s):
            raise ValueError(f"|creep_m_s| must be <= 1e-3 m/s, got {self.creep_m_s}")

    def joint(self, j: int) -> tuple[float, ...]:
        """The NRED values of joint j (0 boom, 1 arm), in the kernels' R_* order."""
        return tuple(getattr(self, name)[j] for name in FIELDS_REDUCED)  # type: ignore[index]


def pack_reduced(params: ReducedParams) -> np.ndarray:
    """The boom's NRED values then the arm's, as the kernels read them from P."""
    return np.array([params.joint(0), params.joint(1)]).ravel()
