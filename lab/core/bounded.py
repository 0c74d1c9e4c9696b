"""A value an optimiser moves within bounds, in [0, 1] coordinates of them.

Logarithmic where the lower bound is > 0 (a leakage of 1e-13 and a bulk modulus of 7e8, a
gain of 0.1 and of 10 take comparable steps), linear otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Bounded:
    """A named value in [low, high] (its unit's); ``joint`` 0 boom, 1 arm, None both."""

    name: str
    joint: int | None
    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(
                f"bounds of {self.name} must be finite with low < high, got [{self.low:g},"
                f" {self.high:g}]"
            )

    def to_unit(self, value: float) -> float:
        """The value in [0, 1] of the bounds."""
        if self.low > 0:
            return math.log(value / self.low) / math.log(self.high / self.low)
        return (value - self.low) / (self.high - self.low)

    def from_unit(self, u: float) -> float:
        if self.low > 0:
            return self.low * (self.high / self.low) ** u
        return self.low + u * (self.high - self.low)

    def slope(self, u: float) -> float:
        """d value / d u at u."""
        if self.low > 0:
            return self.from_unit(u) * math.log(self.high / self.low)
        return self.high - self.low

    def at_bound(self, value: float) -> bool:
        span = self.high - self.low
        return min(value - self.low, self.high - value) <= 1e-6 * span
