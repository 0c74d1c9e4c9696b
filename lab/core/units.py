"""Unit factors: lab computes in SI units and shows angles in degrees, as the paper does."""

import math

DEG_PER_RAD = 180.0 / math.pi
"""Degrees per radian."""
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
"""Revolutions per minute per rad/s."""
