"""Two-link Lagrangian dynamics of boom and arm (docs/MODEL.md section 2).

Links are uniform rods (centre of mass at l/2, Ic = m l^2 / 12); q2 is the arm angle relative
to the boom, both rad, positive counter-clockwise from the horizontal::

    M(q) qdd + C(q, qd) qd + G(q) = tau        (tau = [r1 F1, r2 F2], N m)
    M11 = m1 lc1^2 + I1 + m2 (l1^2 + lc2^2 + 2 l1 lc2 c2) + I2
    M12 = m2 (lc2^2 + l1 lc2 c2) + I2,   M22 = m2 lc2^2 + I2
    h = -m2 l1 lc2 s2,   C qd = [h (2 qd1 qd2 + qd2^2), -h qd1^2]
    G1 = (m1 lc1 + m2 l1) g c1 + m2 lc2 g c12,   G2 = m2 lc2 g c12

Kernels read a parameter block of NDYN floats at ``base`` in the rig's parameter vector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

# Parameter block layout (offsets from the block's base).
D_M11 = 0  # M11 at c2 = 0, kg m^2
D_M12 = 1  # M12 at c2 = 0 (= M22), kg m^2
D_H = 2  # m2 l1 lc2, kg m^2: M11 += 2 D_H c2, M12 += D_H c2, h = -D_H s2
D_G1 = 3  # (m1 lc1 + m2 l1) g, N m
D_G2 = 4  # m2 lc2 g, N m
NDYN = 5


@dataclass(frozen=True, slots=True)
class LinkParams:
    """Lengths and masses of the two links (paper section 5) and gravity."""

    boom_length_m: float  # l1, pivot to pivot, m
    boom_mass_kg: float  # m1, kg
    arm_length_m: float  # l2, pivot to end-effector, m
    arm_mass_kg: float  # m2, kg
    gravity_m_s2: float  # g, m/s^2

    def __post_init__(self) -> None:
        for name in ("boom_length_m", "boom_mass_kg", "arm_length_m", "arm_mass_kg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.gravity_m_s2 >= 0:
            raise ValueError(f"gravity_m_s2 must be >= 0, got {self.gravity_m_s2}")


def pack_links(p: LinkParams) -> np.ndarray:
    """The NDYN-float parameter block."""
    l1, m1, l2, m2, g = (
        p.boom_length_m,
        p.boom_mass_kg,
        p.arm_length_m,
        p.arm_mass_kg,
        p.gravity_m_s2,
    )
    lc1, lc2 = l1 / 2, l2 / 2
    i1, i2 = m1 * l1 * l1 / 12, m2 * l2 * l2 / 12
    m22 = m2 * lc2 * lc2 + i2
    m11 = m1 * lc1 * lc1 + i1 + m2 * (l1 * l1 + lc2 * lc2) + i2
    return np.array([m11, m22, m2 * l1 * lc2, (m1 * lc1 + m2 * l1) * g, m2 * lc2 * g])


@numba.njit(cache=True, error_model="numpy", inline="always")
def mass_matrix(p: np.ndarray, base: int, c2: float) -> tuple[float, float, float]:
    """M11, M12, M22 (kg m^2) at cos(q2) = c2."""
    hc = p[base + D_H] * c2
    return p[base + D_M11] + 2.0 * hc, p[base + D_M12] + hc, p[base + D_M12]


@numba.njit(cache=True, error_model="numpy", inline="always")
def gravity(p: np.ndarray, base: int, c1: float, c12: float) -> tuple[float, float]:
    """G1, G2 (N m) at cos(q1) = c1, cos(q1 + q2) = c12."""
    g2 = p[base + D_G2] * c12
    return p[base + D_G1] * c1 + g2, g2


@numba.njit(cache=True, error_model="numpy", inline="always")
def bias(
    p: np.ndarray, base: int, c1: float, c12: float, s2: float, qd1: float, qd2: float
) -> tuple[float, float]:
    """C(q, qd) qd + G(q) (N m)."""
    h = -p[base + D_H] * s2
    g1, g2 = gravity(p, base, c1, c12)
    return h * (2.0 * qd1 * qd2 + qd2 * qd2) + g1, -h * qd1 * qd1 + g2


@numba.njit(cache=True, error_model="numpy", inline="always")
def solve2(m11: float, m12: float, m22: float, f1: float, f2: float) -> tuple[float, float]:
    """The solution of the symmetric 2x2 system [m11 m12; m12 m22] y = f."""
    det = m11 * m22 - m12 * m12
    return (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det
