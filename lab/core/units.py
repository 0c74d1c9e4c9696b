"""Unit factors: lab computes in SI units and shows angles in degrees, as the paper does."""

import math
import re

DEG_PER_RAD = 180.0 / math.pi
"""Degrees per radian."""
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
"""Revolutions per minute per rad/s."""


def name_suffix(unit: str) -> str:
    """A unit as the tail of a column or field name: lowercased, every run of other
    characters one ``_`` (``V``: ``v``; ``rad/s``: ``rad_s``)."""
    return re.sub(r"[^0-9a-z]+", "_", unit.lower()).strip("_")
