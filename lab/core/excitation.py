"""Excitation references for identification runs: ``prbs`` and ``chirp`` per joint.

Both are joint-angle references about ``centre_deg`` within +-``amplitude_deg`` (so
``trajectory.check`` holds them inside the end stops), tracked by the run's controller: the
excitation is closed loop, so it runs against the simulated rig and a real one alike, and
its duty, recorded like any run's, is what ``lab identify`` fits the model to.

- ``prbs``: a random multi-level sequence, each joint independently; a level is uniform in
  the band, held a time uniform in ``hold_s`` (s). Many levels, not two, so the duty passes
  through every amplitude (the deadband and the gain are then told apart). Seeded: the same
  seed gives the same reference.
- ``chirp``: a sine swept logarithmically over ``band_hz`` (boom up, arm down, so the joints
  are not in step), its amplitude cut where the sine's peak rate would exceed ``rate_deg_s``
  (the falling amplitude adds a few per cent to the rate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
KINDS = ("prbs", "chirp")


@dataclass(frozen=True, slots=True)
class ExciteConfig:
    """The ``[trajectory.excite]`` table; angles in deg, (boom, arm) pairs."""

    centre_deg: tuple[float, float]
    amplitude_deg: tuple[float, float]
    hold_s: tuple[float, float]  # prbs: shortest and longest hold of a level, s
    band_hz: tuple[float, float]  # chirp: start and end frequency, Hz
    rate_deg_s: float  # chirp: largest joint rate, deg/s
    duration_s: float  # default length, s
    seed: int  # prbs

    def __post_init__(self) -> None:
        if not all(a > 0 and math.isfinite(a) for a in self.amplitude_deg):
            raise ValueError(f"amplitude_deg must be finite and > 0, got {self.amplitude_deg}")
        if not all(math.isfinite(c) for c in self.centre_deg):
            raise ValueError(f"centre_deg must be finite, got {self.centre_deg}")
        if not 0 < self.hold_s[0] <= self.hold_s[1]:
            raise ValueError(
                f"hold_s must be [shortest, longest], 0 < shortest <= longest: {self.hold_s}"
            )
        if not 0 < self.band_hz[0] < self.band_hz[1]:
            raise ValueError(
                f"band_hz must be [start, end] with 0 < start < end, got {self.band_hz}"
            )
        if not (self.rate_deg_s > 0 and self.duration_s > 0):
            raise ValueError("rate_deg_s and duration_s must be > 0")


def angles(kind: str, cfg: ExciteConfig, t: Array) -> tuple[Array, Array]:
    """Joint angles (n, 2) and rates (n, 2) of excitation ``kind`` on the grid t (s), rad."""
    centre, amp = np.radians(cfg.centre_deg), np.radians(cfg.amplitude_deg)
    if kind == "prbs":
        rng = np.random.default_rng(cfg.seed)
        angle = np.stack([_levels(rng, cfg.hold_s, t) for _ in range(2)], axis=1)
        return centre + amp * angle, np.zeros((len(t), 2))
    f0, f1 = cfg.band_hz
    span = max(float(t[-1]), 1e-9)
    rate_max = math.radians(cfg.rate_deg_s)
    angle, rate = np.empty((len(t), 2)), np.empty((len(t), 2))
    for j, (fa, fb) in enumerate(((f0, f1), (f1, f0))):
        growth = math.log(fb / fa) / span  # f(t) = fa exp(growth t)
        f = fa * np.exp(growth * t)
        phase = 2.0 * math.pi * fa * np.expm1(growth * t) / growth
        a = np.minimum(amp[j], rate_max / (2.0 * math.pi * f))  # amplitude, rad
        da = np.where(a < amp[j], -a * growth, 0.0)  # its rate where the cut holds
        angle[:, j] = centre[j] + a * np.sin(phase)
        rate[:, j] = da * np.sin(phase) + a * 2.0 * math.pi * f * np.cos(phase)
    return angle, rate


def _levels(rng: np.random.Generator, hold_s: tuple[float, float], t: Array) -> Array:
    """A level uniform in [-1, 1] per hold, holds uniform in hold_s, sampled on t."""
    bounds = [0.0]
    while bounds[-1] <= t[-1]:
        bounds.append(bounds[-1] + rng.uniform(*hold_s))
    levels = rng.uniform(-1.0, 1.0, len(bounds))
    levels[0] = 0.0  # start at the centre, where the rig starts at rest
    return levels[np.searchsorted(bounds, t, side="right") - 1]
