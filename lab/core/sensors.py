"""Encoder and PWM stage of the rig (docs/MODEL.md section 3).

Encoder: absolute joint angle quantised to 2 pi / counts_per_rev, zero at joint angle 0,
counts = round(theta / q) (halves away from zero).
PWM (averaged): duty clipped to [-1, 1] and rounded to the duty resolution, V = Vs duty, and
|V| below the cut-off deadband gives 0 V (terminals shorted).
Kernels read a parameter block of NSENS floats at ``base`` in the rig's parameter vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

# Parameter block layout (offsets from the block's base).
S_RAD_PER_COUNT = 0  # encoder quantum, rad
S_SUPPLY = 1  # Vs, V
S_DUTY_STEP = 2  # duty resolution (0: continuous)
S_DEADBAND = 3  # cut-off deadband, V
NSENS = 4


@dataclass(frozen=True, slots=True)
class EncoderParams:
    """Rotary encoder on each joint, read by the quadrature counter."""

    counts_per_rev: int  # counts per joint revolution after quadrature decoding

    def __post_init__(self) -> None:
        if not self.counts_per_rev >= 1:
            raise ValueError(f"counts_per_rev must be >= 1, got {self.counts_per_rev}")

    @property
    def rad_per_count(self) -> float:
        """The angle quantum, rad."""
        return 2.0 * math.pi / self.counts_per_rev


@dataclass(frozen=True, slots=True)
class PwmParams:
    """Software PWM driving each motor, as its averaged voltage."""

    supply_v: float  # Vs, V
    duty_resolution: float  # smallest duty step, fraction of full duty (0: continuous)
    deadband_v: float  # |V| below this gives 0 V, V

    def __post_init__(self) -> None:
        if not self.supply_v > 0:
            raise ValueError(f"supply_v must be > 0, got {self.supply_v}")
        if not 0 <= self.duty_resolution <= 0.5:
            raise ValueError(f"duty_resolution must be in [0, 0.5], got {self.duty_resolution}")
        if not 0 <= self.deadband_v < self.supply_v:
            raise ValueError(f"deadband_v must be in [0, supply_v), got {self.deadband_v}")


def pack_sensors(encoder: EncoderParams, pwm: PwmParams) -> np.ndarray:
    """The NSENS-float parameter block."""
    return np.array([encoder.rad_per_count, pwm.supply_v, pwm.duty_resolution, pwm.deadband_v])


@numba.njit(cache=True, error_model="numpy", inline="always")
def pwm_voltage(p: np.ndarray, base: int, duty: float) -> float:
    """Averaged motor voltage (V) for a commanded duty in [-1, 1] (clipped; NaN gives 0 V)."""
    d = min(1.0, max(-1.0, duty)) if duty == duty else 0.0
    step = p[base + S_DUTY_STEP]
    if step > 0.0:
        d = math.copysign(min(1.0, math.floor(abs(d) / step + 0.5) * step), d)
    v = p[base + S_SUPPLY] * d
    return v if abs(v) >= p[base + S_DEADBAND] else 0.0


@numba.njit(cache=True, error_model="numpy", inline="always")
def encoder_count(p: np.ndarray, base: int, angle: float) -> int:
    """Encoder count of a joint angle (rad)."""
    return int(math.copysign(math.floor(abs(angle) / p[base + S_RAD_PER_COUNT] + 0.5), angle))
