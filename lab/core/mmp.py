"""One mini motion package: DC motor -> bidirectional pump -> cylinder (docs/MODEL.md section 1).

Gauge pressures, tank at 0 Pa; x is the piston stroke from fully retracted (m)::

    L di/dt = Vt - R i - Ke w,   Vt = clip(V, Ke w - R imax, Ke w + R imax)  (driver current limit)
    J dw/dt = Kt i - B w - Tc tanh(w/w_eps) - Dp (PA - PB)
    dPA/dt = be/VA [ Dp w - Ci (PA-PB) - Ce PA + Qc,A + Qs,A - Qr,A - AA xdot ],  VA = V0 + AA x
    dPB/dt = be/VB [-Dp w + Ci (PA-PB) - Ce PB + Qc,B + Qs,B - Qr,B + AB xdot ],  VB = V0 + AB (S-x)
    make-up check Qc,i = Kc max(0, -Pi);  relief Qr,i = Kr max(0, Pi - Prel)
    closed-centre shuttle Qs,A = Ks sat01((PB - PA - dP0)/dPw) (-PA), and A, B swapped
    F = PA AA - PB AB + F_stop - Ff
    Ff = [Fc + (Fs-Fc) exp(-(xdot/vs)^2)] tanh(xdot/v_eps) + sv xdot
    F_stop: one-sided spring-damper beyond either end of the stroke (pushes, never pulls)

Positive motor speed pumps oil from the B line to the A (cap) line and extends the cylinder.
The driver's current limit is modelled as a clamp of the terminal voltage to the band that
keeps the steady current within +-imax (it is continuous in the state, which RK4 needs).
Kernels read a parameter block of NMMP floats at ``base`` in the rig's parameter vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

# Parameter block layout (offsets from the block's base).
M_STROKE = 0  # S, m
M_AA = 1  # cap-side piston area, m^2
M_AB = 2  # rod-side annulus area, m^2
M_R = 3  # armature resistance, ohm
M_L = 4  # armature inductance, H
M_KE = 5  # back-EMF constant, V s/rad
M_KT = 6  # torque constant, N m/A
M_J = 7  # motor + pump inertia, kg m^2
M_B = 8  # motor viscous friction, N m s
M_TC = 9  # motor Coulomb friction, N m
M_WEPS = 10  # motor friction velocity scale, rad/s
M_RIMAX = 11  # R * current limit, V
M_DP = 12  # pump displacement, m^3/rad
M_CI = 13  # internal (cross-port) leakage, m^3/(s Pa)
M_CE = 14  # external leakage, m^3/(s Pa)
M_BE = 15  # bulk modulus, Pa
M_V0 = 16  # dead volume per line, m^3
M_KC = 17  # make-up check valve conductance, m^3/(s Pa)
M_KS = 18  # shuttle conductance, m^3/(s Pa)
M_DP0 = 19  # shuttle dead band, Pa
M_DPW = 20  # shuttle opening width, Pa
M_PREL = 21  # relief pressure, Pa
M_KR = 22  # relief conductance, m^3/(s Pa)
M_FC = 23  # seal Coulomb friction, N
M_FS = 24  # seal static (breakaway) friction, N
M_VS = 25  # Stribeck velocity, m/s
M_SV = 26  # seal viscous friction, N s/m
M_VEPS = 27  # seal friction velocity scale, m/s
M_KSTOP = 28  # end stop stiffness, N/m
M_CSTOP = 29  # end stop damping, N s/m
NMMP = 30


@dataclass(frozen=True, slots=True)
class MmpParams:
    """Parameters of one mini motion package (the boom and arm MMPs are the same type)."""

    stroke_m: float  # S, m
    bore_m: float  # piston diameter, m
    rod_m: float  # rod diameter, m
    resistance_ohm: float  # R, ohm
    inductance_h: float  # L, H
    back_emf_v_s_rad: float  # Ke, V s/rad
    torque_n_m_a: float  # Kt, N m/A
    inertia_kg_m2: float  # J, motor + pump, kg m^2
    viscous_n_m_s: float  # B, N m s
    coulomb_n_m: float  # Tc, N m
    coulomb_speed_rad_s: float  # w_eps, rad/s
    current_limit_a: float  # imax of the driver, A
    displacement_m3_rad: float  # Dp, m^3/rad
    internal_leak_m3_s_pa: float  # Ci, m^3/(s Pa)
    external_leak_m3_s_pa: float  # Ce, m^3/(s Pa)
    bulk_modulus_pa: float  # be, Pa
    dead_volume_m3: float  # V0 per line, m^3
    check_m3_s_pa: float  # Kc, m^3/(s Pa)
    shuttle_m3_s_pa: float  # Ks, m^3/(s Pa)
    shuttle_deadband_pa: float  # dP0, Pa
    shuttle_width_pa: float  # dPw, Pa
    relief_pa: float  # Prel, Pa
    relief_m3_s_pa: float  # Kr, m^3/(s Pa)
    seal_coulomb_n: float  # Fc, N
    seal_static_n: float  # Fs, N
    stribeck_m_s: float  # vs, m/s
    seal_viscous_n_s_m: float  # sv, N s/m
    seal_speed_m_s: float  # v_eps, m/s
    stop_stiffness_n_m: float  # end stop spring, N/m
    stop_damping_n_s_m: float  # end stop damper, N s/m

    def __post_init__(self) -> None:
        nonneg = {
            "viscous_n_m_s",
            "coulomb_n_m",
            "internal_leak_m3_s_pa",
            "external_leak_m3_s_pa",
            "shuttle_deadband_pa",
            "seal_coulomb_n",
            "seal_viscous_n_s_m",
            "stop_damping_n_s_m",
        }
        for f in fields(self):
            value = getattr(self, f.name)
            if not (value >= 0 if f.name in nonneg else value > 0) or not math.isfinite(value):
                bound = ">= 0" if f.name in nonneg else "> 0"
                raise ValueError(f"{f.name} must be finite and {bound}, got {value}")
        if not self.rod_m < self.bore_m:
            raise ValueError(f"rod_m ({self.rod_m}) must be smaller than bore_m ({self.bore_m})")
        if not self.seal_static_n >= self.seal_coulomb_n:
            raise ValueError(
                f"seal_static_n ({self.seal_static_n}) must be >= "
                f"seal_coulomb_n ({self.seal_coulomb_n})"
            )

    @property
    def cap_area_m2(self) -> float:
        """AA, the cap-side piston area, m^2."""
        return math.pi / 4 * self.bore_m**2

    @property
    def rod_area_m2(self) -> float:
        """AB, the rod-side annulus area, m^2."""
        return math.pi / 4 * (self.bore_m**2 - self.rod_m**2)


def pack_mmp(p: MmpParams) -> np.ndarray:
    """The NMMP-float parameter block."""
    return np.array(
        [
            p.stroke_m,
            p.cap_area_m2,
            p.rod_area_m2,
            p.resistance_ohm,
            p.inductance_h,
            p.back_emf_v_s_rad,
            p.torque_n_m_a,
            p.inertia_kg_m2,
            p.viscous_n_m_s,
            p.coulomb_n_m,
            p.coulomb_speed_rad_s,
            p.resistance_ohm * p.current_limit_a,
            p.displacement_m3_rad,
            p.internal_leak_m3_s_pa,
            p.external_leak_m3_s_pa,
            p.bulk_modulus_pa,
            p.dead_volume_m3,
            p.check_m3_s_pa,
            p.shuttle_m3_s_pa,
            p.shuttle_deadband_pa,
            p.shuttle_width_pa,
            p.relief_pa,
            p.relief_m3_s_pa,
            p.seal_coulomb_n,
            p.seal_static_n,
            p.stribeck_m_s,
            p.seal_viscous_n_s_m,
            p.seal_speed_m_s,
            p.stop_stiffness_n_m,
            p.stop_damping_n_s_m,
        ]
    )


@numba.njit(cache=True, error_model="numpy", inline="always")
def motor(
    p: np.ndarray, base: int, v: float, i: float, w: float, dpress: float
) -> tuple[float, float]:
    """di/dt (A/s) and dw/dt (rad/s^2) at voltage v (V) and pump pressure rise dpress (Pa)."""
    emf = p[base + M_KE] * w
    vt = min(max(v, emf - p[base + M_RIMAX]), emf + p[base + M_RIMAX])
    di = (vt - p[base + M_R] * i - emf) / p[base + M_L]
    torque = (
        p[base + M_KT] * i
        - p[base + M_B] * w
        - p[base + M_TC] * math.tanh(w / p[base + M_WEPS])
        - p[base + M_DP] * dpress
    )
    return di, torque / p[base + M_J]


@numba.njit(cache=True, error_model="numpy", inline="always")
def _valves(p: np.ndarray, base: int, pi: float, po: float) -> float:
    """Net flow (m^3/s) into a line at pi from tank: make-up check + shuttle - relief - leak."""
    q = (
        p[base + M_KC] * max(0.0, -pi)
        - p[base + M_CE] * pi
        - p[base + M_KR] * max(0.0, pi - p[base + M_PREL])
    )
    opening = min(1.0, max(0.0, (po - pi - p[base + M_DP0]) / p[base + M_DPW]))
    return q - p[base + M_KS] * opening * pi


@numba.njit(cache=True, error_model="numpy", inline="always")
def chambers(
    p: np.ndarray, base: int, pa: float, pb: float, w: float, x: float, xdot: float
) -> tuple[float, float]:
    """dPA/dt, dPB/dt (Pa/s) at motor speed w (rad/s), stroke x (m), piston speed xdot (m/s)."""
    xc = min(max(x, 0.0), p[base + M_STROKE])
    q = p[base + M_DP] * w - p[base + M_CI] * (pa - pb)
    va = p[base + M_V0] + p[base + M_AA] * xc
    vb = p[base + M_V0] + p[base + M_AB] * (p[base + M_STROKE] - xc)
    dpa = p[base + M_BE] / va * (q + _valves(p, base, pa, pb) - p[base + M_AA] * xdot)
    dpb = p[base + M_BE] / vb * (-q + _valves(p, base, pb, pa) + p[base + M_AB] * xdot)
    return dpa, dpb


@numba.njit(cache=True, error_model="numpy", inline="always")
def piston_force(p: np.ndarray, base: int, pa: float, pb: float, x: float, xdot: float) -> float:
    """Pressure plus end-stop force on the piston (N, positive extends), without seal friction."""
    f = pa * p[base + M_AA] - pb * p[base + M_AB]
    if x < 0.0:
        f += max(0.0, -p[base + M_KSTOP] * x - p[base + M_CSTOP] * xdot)
    elif x > p[base + M_STROKE]:
        f += min(0.0, -p[base + M_KSTOP] * (x - p[base + M_STROKE]) - p[base + M_CSTOP] * xdot)
    return f


@numba.njit(cache=True, error_model="numpy", inline="always")
def stribeck_level(p: np.ndarray, base: int, xdot: float) -> float:
    """Fc + (Fs - Fc) exp(-(xdot/vs)^2), the seal friction level (N) at piston speed xdot (m/s)."""
    z = xdot / p[base + M_VS]
    return p[base + M_FC] + (p[base + M_FS] - p[base + M_FC]) * math.exp(-z * z)


@numba.njit(cache=True, error_model="numpy", inline="always")
def seal_friction(p: np.ndarray, base: int, level: float, xdot: float) -> float:
    """Seal friction (N) at piston speed xdot (m/s) with Stribeck level ``level`` (N)."""
    return level * math.tanh(xdot / p[base + M_VEPS]) + p[base + M_SV] * xdot


@numba.njit(cache=True, error_model="numpy", inline="always")
def _coulomb_limit(
    b11: float, b12: float, b22: float, r1: float, r2: float, g1: float, g2: float
) -> tuple[float, float]:
    """The solution y of B y + g sign(y) = r with set-valued sign (the v_eps -> 0 limit).

    B is symmetric positive definite, so the solution is unique: the minimiser of the convex
    1/2 y'By - r'y + sum g|y|. Tries stick/stick, slide/stick, stick/slide, slide/slide in turn.
    """
    if abs(r1) <= g1 and abs(r2) <= g2:
        return 0.0, 0.0
    if abs(r1) > g1:
        y1 = (r1 - math.copysign(g1, r1)) / b11
        if abs(r2 - b12 * y1) <= g2:
            return y1, 0.0
    if abs(r2) > g2:
        y2 = (r2 - math.copysign(g2, r2)) / b22
        if abs(r1 - b12 * y2) <= g1:
            return 0.0, y2
    det = b11 * b22 - b12 * b12
    for s1 in (-1.0, 1.0):
        for s2 in (-1.0, 1.0):
            e1, e2 = r1 - s1 * g1, r2 - s2 * g2
            y1, y2 = (b22 * e1 - b12 * e2) / det, (b11 * e2 - b12 * e1) / det
            if y1 * s1 > 0.0 and y2 * s2 > 0.0:
                return y1, y2
    return 0.0, 0.0  # only reachable through rounding at a mode boundary; Newton takes over


@numba.njit(cache=True, error_model="numpy", inline="always")
def _logcosh(z: float) -> float:
    a = abs(z)
    return a + math.log1p(math.exp(-2.0 * a))


@numba.njit(cache=True, error_model="numpy", inline="always")
def implicit_seal_friction(
    p: np.ndarray,
    base: int,
    a11: float,
    a12: float,
    a22: float,
    yf1: float,
    yf2: float,
    g1: float,
    g2: float,
    root: np.ndarray,
) -> tuple[float, float]:
    """Seal friction forces (N) of both cylinders, implicit in piston speed over one substep.

    Solves A (y - yf) + Ff(y) = 0 for the piston speeds y (m/s), where A = R^-1 M R^-1 / h is
    the mass matrix in piston coordinates over the substep (N s/m), yf the speeds the substep
    would reach without seal friction, and Ff(y) = g tanh(y/v_eps) + sv y with the Stribeck
    levels g (N) held. The left side is the gradient of a strictly convex function, so the
    root is unique: its v_eps -> 0 limit solves it when both seals slide well clear of 0;
    else Newton, with a backtracking line search on that function for long steps, from
    ``root`` (2 floats: the root of the previous substep's Newton, NaN if there is none, then
    from the limit with a sticking seal inside the tanh band at its friction share), which
    gets this root in turn.
    Returns Ff at the root.
    """
    eps, sv = p[base + M_VEPS], p[base + M_SV]
    b11, b22 = a11 + sv, a22 + sv
    r1, r2 = a11 * yf1 + a12 * yf2, a12 * yf1 + a22 * yf2
    y1, y2 = _coulomb_limit(b11, a12, b22, r1, r2, g1, g2)
    if abs(y1) >= 20.0 * eps and abs(y2) >= 20.0 * eps:  # tanh(y/eps) is +-1.0 exactly: solved
        root[0] = root[1] = math.nan
        return seal_friction(p, base, g1, y1), seal_friction(p, base, g2, y2)
    if not math.isnan(root[0]):
        y1, y2 = root[0], root[1]
    else:  # a sticking seal starts inside the tanh band, at the friction share the limit gives it
        if y1 == 0.0:
            y1 = eps * math.atanh(min(0.999, max(-0.999, (r1 - a12 * y2) / g1)))
        if y2 == 0.0:
            y2 = eps * math.atanh(min(0.999, max(-0.999, (r2 - a12 * y1) / g2)))
    for _ in range(60):
        t1, t2 = math.tanh(y1 / eps), math.tanh(y2 / eps)
        lin1, lin2 = b11 * y1 + a12 * y2 - r1, a12 * y1 + b22 * y2 - r2
        e1, e2 = lin1 + g1 * t1, lin2 + g2 * t2
        h11, h22 = b11 + g1 / eps * (1.0 - t1 * t1), b22 + g2 / eps * (1.0 - t2 * t2)
        det = h11 * h22 - a12 * a12
        d1, d2 = (a12 * e2 - h22 * e1) / det, (a12 * e1 - h11 * e2) / det
        step = max(abs(d1), abs(d2))
        if step > eps:  # a long step may overshoot across the tanh band: backtrack on the potential
            slope = e1 * d1 + e2 * d2  # < 0: d is a descent direction
            quad = 0.5 * (b11 * d1 * d1 + 2.0 * a12 * d1 * d2 + b22 * d2 * d2)
            lc1, lc2 = _logcosh(y1 / eps), _logcosh(y2 / eps)
            s = 1.0
            while s > 1e-3:
                change = s * (lin1 * d1 + lin2 * d2) + s * s * quad
                change += eps * (
                    g1 * (_logcosh((y1 + s * d1) / eps) - lc1)
                    + g2 * (_logcosh((y2 + s * d2) / eps) - lc2)
                )
                if change <= 1e-4 * s * slope:
                    break
                s *= 0.5
            d1, d2 = s * d1, s * d2
        y1, y2 = y1 + d1, y2 + d2
        if step <= 1e-4 * eps:  # quadratic convergence: y is now within ~1e-8 eps
            break
    root[0], root[1] = y1, y2
    return seal_friction(p, base, g1, y1), seal_friction(p, base, g2, y2)
