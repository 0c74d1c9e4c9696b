"""Cylinder-to-joint geometry: the law of cosines at each joint pivot (docs/MODEL.md section 2).

The cylinder base sits ``a`` from the pivot, the rod eye ``b`` from it, and the angle between
the two attachment lines is ``g0 + theta``::

    L = sqrt(a^2 + b^2 - 2ab cos(g0 + theta)),   x = L - Lmin   (stroke from fully retracted, m)
    r = dL/dtheta = a b sin(g0 + theta) / L      (lever arm, m: tau = r F, xdot = r thetadot)

Extending the cylinder raises the joint angle while g0 + theta stays in (0, pi).
Kernels read a parameter block of NGEOM floats at ``base`` in the rig's parameter vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

# Parameter block layout (offsets from the block's base).
G_AB = 0  # a b, m^2
G_A2B2 = 1  # a^2 + b^2, m^2
G_COS0 = 2  # cos g0
G_SIN0 = 3  # sin g0
G_OFFSET = 4  # g0, rad
G_LMIN = 5  # fully retracted pin-to-pin length, m
NGEOM = 6


@dataclass(frozen=True, slots=True)
class CylinderMount:
    """Where one cylinder attaches around its joint pivot."""

    base_distance_m: float  # a: pivot to cylinder base, m
    rod_eye_distance_m: float  # b: pivot to rod eye, m
    offset_deg: float  # g0: angle between the attachment lines at joint angle 0, degrees
    retracted_length_m: float  # Lmin: pin-to-pin length fully retracted, m

    def __post_init__(self) -> None:
        a, b = self.base_distance_m, self.rod_eye_distance_m
        if not (a > 0 and b > 0):
            raise ValueError(f"pivot distances must be > 0 m, got a={a}, b={b}")
        if not 0 < self.offset_deg < 180:
            raise ValueError(f"offset_deg must be in (0, 180), got {self.offset_deg}")
        if not abs(a - b) < self.retracted_length_m < a + b:
            raise ValueError(
                f"retracted_length_m must be in (|a-b|, a+b) = ({abs(a - b):.3f}, {a + b:.3f}) m,"
                f" got {self.retracted_length_m}"
            )

    def angle_at_stroke(self, stroke_m: float) -> float:
        """Joint angle (rad) at piston stroke ``stroke_m`` (m from fully retracted); the kernel's
        own source, interpreted, so that building a config starts no compiler."""
        return float(_angle_at_stroke_interpreted(pack_mount(self), 0, stroke_m))


def pack_mount(m: CylinderMount) -> np.ndarray:
    """The NGEOM-float parameter block of one mount."""
    a, b, g0 = m.base_distance_m, m.rod_eye_distance_m, math.radians(m.offset_deg)
    return np.array([a * b, a * a + b * b, math.cos(g0), math.sin(g0), g0, m.retracted_length_m])


@numba.njit(cache=True, error_model="numpy", inline="always")
def cylinder(p: np.ndarray, base: int, cos_th: float, sin_th: float) -> tuple[float, float]:
    """Stroke x (m) and lever arm r (m) at the joint angle whose cosine and sine are given."""
    c = p[base + G_COS0] * cos_th - p[base + G_SIN0] * sin_th  # cos(g0 + theta)
    s = p[base + G_SIN0] * cos_th + p[base + G_COS0] * sin_th  # sin(g0 + theta)
    length = math.sqrt(p[base + G_A2B2] - 2.0 * p[base + G_AB] * c)
    return length - p[base + G_LMIN], p[base + G_AB] * s / length


@numba.njit(cache=True, error_model="numpy", inline="always")
def angle_at_stroke(p: np.ndarray, base: int, stroke: float) -> float:
    """Joint angle (rad) at stroke ``stroke`` (m), the inverse of :func:`cylinder`."""
    length = p[base + G_LMIN] + stroke
    c = (p[base + G_A2B2] - length * length) / (2.0 * p[base + G_AB])
    return math.acos(min(1.0, max(-1.0, c))) - p[base + G_OFFSET]


# its source, interpreted (without the JIT, njit gives the function itself)
_angle_at_stroke_interpreted = getattr(angle_at_stroke, "py_func", angle_at_stroke)
