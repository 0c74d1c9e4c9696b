"""The simulated rig: two MMP-driven joints, cylinder geometry, 2-link dynamics, encoder, PWM.

Two models behind one interface, chosen by ``RigParams.model`` (and carried in P):

``full``: docs/MODEL.md section 1 per joint (motor, pump, chambers, valves, seal friction, end
stops) through the cylinder geometry into the 2-link Lagrangian dynamics (modules mmp,
geometry, arm_dynamics). State x: q[2] rad, qd[2] rad/s, applied V[2], i[2] A, w[2] rad/s,
PA[2] Pa, PB[2] Pa. Integration: fixed substeps h = dt / ceil(dt / substep_s), each one RK4
step with the seal friction force held over the substep at its implicit value (below).

Why: everything but the seal friction is mildly stiff (fastest mode: the oil column against
the 0.6 kg effective mass of the arm, up to ~8000 rad/s at a stroke end), but tanh(xdot/v_eps)
with v_eps = 0.1 mm/s has a slope of 1.2e6 N s/m, i.e. eigenvalues near -2e6 /s: explicit RK4
would need h < 1.5 us, and at 20-50 us it chatters by mm/s at every stick. So each substep
first evaluates the rates without seal friction, predicts the piston speeds yf = y + h a_free,
solves A (y - yf) + Ff(y) = 0 (A: the mass matrix in piston coordinates over h; the tanh and
viscous terms implicit, the smooth Stribeck level taken at the substep's start speed so the
problem stays strictly convex), then runs RK4 with that friction force held. For a linear
friction law and constant other forces this gives implicit Euler's velocity exactly, so
sticking is exact (no chatter, no spurious creep) and the rest keeps RK4's accuracy (its
accuracy against explicit RK4 of the same equations, and its cost: BENCHMARKS.md).
RigParams refuses a substep beyond the stability of the stiffest remaining mode (a
dead-volume chamber behind open check and shuttle valves: 100 us chatters at the stops with
1.2 GPa oil, 50 us does not).

``reduced``: per joint the first-order MMP of ``lab.core.reduced`` on the piston speed v
(m/s), solved exactly over the held sample; stroke integrated exactly, theta from the geometry
(theta_dot = v / r(theta)), hard stops at the stroke ends. State x: q[2], qd[2], V[2],
stroke[2] m, piston speed[2] m/s, 4 unused.

Both: the PWM stage (clip, duty resolution, supply, cut-off deadband) runs once per ``step``
and its voltage is held over the whole dt (zero-order hold) and stored in x.
Everything is deterministic: no fastmath, fixed iteration order, no randomness. Kernels use
error_model="numpy" (no zero-division checks, for speed); the derivative and the small
helpers of the other modules are inlined into the substep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from lab.core.arm_dynamics import NDYN, LinkParams, bias, gravity, mass_matrix, pack_links, solve2
from lab.core.geometry import NGEOM, CylinderMount, angle_at_stroke, cylinder, pack_mount
from lab.core.limits import SoftLimits, joint_bounds
from lab.core.mmp import (
    M_AA,
    M_AB,
    M_STROKE,
    NMMP,
    MmpParams,
    chambers,
    implicit_seal_friction,
    motor,
    pack_mmp,
    piston_force,
    stribeck_level,
)
from lab.core.reduced import (
    NRED,
    R_CREEP,
    R_GAIN_EXTEND,
    R_GAIN_RETRACT,
    R_SHIFT,
    R_TAU,
    ReducedParams,
    pack_reduced,
)
from lab.core.sensors import (
    NSENS,
    S_RAD_PER_COUNT,
    EncoderParams,
    PwmParams,
    encoder_count,
    pack_sensors,
    pwm_voltage,
)

# Parameter vector P: model flag, substep, then the blocks of each module.
P_MODEL = 0  # MODEL_FULL or MODEL_REDUCED
P_SUBSTEP = 1  # full model substep, s
OFF_DYN = 2
OFF_GEOM = OFF_DYN + NDYN  # boom mount; the arm mount follows at OFF_GEOM + NGEOM
OFF_MMP = OFF_GEOM + 2 * NGEOM
OFF_RED = OFF_MMP + NMMP  # the boom's reduced-model block; the arm's follows at + NRED
OFF_SENS = OFF_RED + 2 * NRED
NP = OFF_SENS + NSENS
MODEL_FULL, MODEL_REDUCED = 0.0, 1.0

# State vector x.
X_Q, X_QD, X_V = 0, 2, 4  # both models
X_I, X_W, X_PA, X_PB = 6, 8, 10, 12  # full model
X_STROKE, X_SPEED = 6, 8  # reduced model
NX = 14

NTRUTH = 16
"""Length of the truth vector: [boom, arm] of each field of ``messages.RigTruth`` after the
sample, in that order; SI units."""


@dataclass(frozen=True, slots=True)
class RigParams:
    """Everything the simulated rig needs, and the plant a device drives (``[rig] plant``:
    ``lab.plugins``); built from the [rig] table of the configuration."""

    plant: str  # a plant's name, FILE.py:Class or package.module:Class
    model: Literal["full", "reduced"]
    substep_s: float  # full model integration substep (upper bound; dt is split evenly), s
    links: LinkParams
    boom: CylinderMount
    arm: CylinderMount
    mmp: MmpParams
    reduced: ReducedParams
    encoder: EncoderParams
    pwm: PwmParams
    limits: SoftLimits  # what the device lets a command drive into (lab.core.limits)

    def __post_init__(self) -> None:
        if not 0 < self.substep_s <= 1e-4:
            raise ValueError(f"substep_s must be in (0, 1e-4] s, got {self.substep_s}")
        m = self.mmp
        valve_rate = m.bulk_modulus_pa / m.dead_volume_m3 * (m.check_m3_s_pa + m.shuttle_m3_s_pa)
        if not self.substep_s * valve_rate <= 2.0:  # RK4 is stable to 2.78 on the real axis
            raise ValueError(
                f"substep_s ({self.substep_s} s) must be <= {2.0 / valve_rate:.3g} s: the pressure"
                " of a dead-volume chamber behind open check and shuttle valves relaxes at"
                f" {valve_rate:.3g} /s"
            )
        for name, mount in (("boom", self.boom), ("arm", self.arm)):
            longest = mount.retracted_length_m + self.mmp.stroke_m
            if not longest < mount.base_distance_m + mount.rod_eye_distance_m:
                raise ValueError(
                    f"{name}: retracted length + stroke ({longest:.3f} m) must be < a + b"
                    f" ({mount.base_distance_m + mount.rod_eye_distance_m:.3f} m)"
                )
        lo, hi = self.limits.stroke_m
        if not 0 <= lo < hi <= self.mmp.stroke_m:
            raise ValueError(
                f"limits.stroke_m {lo, hi} must lie within the stroke [0, {self.mmp.stroke_m}] m"
            )
        for name, (lo, hi) in zip(("boom", "arm"), soft_bounds(self)):
            if not lo < hi:
                raise ValueError(f"limits: the {name}'s soft angle and stroke ranges do not meet")


def pack(params: RigParams) -> np.ndarray:
    """The float64 parameter vector P the kernels read (model choice included)."""
    return np.concatenate(
        [
            [MODEL_FULL if params.model == "full" else MODEL_REDUCED, params.substep_s],
            pack_links(params.links),
            pack_mount(params.boom),
            pack_mount(params.arm),
            pack_mmp(params.mmp),
            pack_reduced(params.reduced),
            pack_sensors(params.encoder, params.pwm),
        ]
    )


def joint_limits(params: RigParams) -> tuple[tuple[float, float], tuple[float, float]]:
    """(min, max) joint angle (rad) of boom and arm that the cylinder strokes allow."""
    s = params.mmp.stroke_m
    b, a = params.boom, params.arm
    return (b.angle_at_stroke(0.0), b.angle_at_stroke(s)), (
        a.angle_at_stroke(0.0),
        a.angle_at_stroke(s),
    )


def soft_bounds(params: RigParams) -> np.ndarray:
    """The soft limits the device enforces as joint angle bounds, rad, [joint, (min, max)]:
    each joint's soft angle range within the angles its soft stroke range reaches."""
    stroke_lo, stroke_hi = params.limits.stroke_m
    bounds = joint_bounds(params.limits)
    for j, mount in enumerate((params.boom, params.arm)):
        bounds[j, 0] = max(bounds[j, 0], mount.angle_at_stroke(stroke_lo))
        bounds[j, 1] = min(bounds[j, 1], mount.angle_at_stroke(stroke_hi))
    return bounds


def rad_per_count(params: RigParams) -> float:
    """The encoder quantum, rad per count."""
    return params.encoder.rad_per_count


def initial_state(params: RigParams, q0: tuple[float, float]) -> np.ndarray:
    """The rig at rest at joint angles q0 (rad); the full model's chambers hold the arm up.

    Each cylinder's loaded chamber gets the pressure whose force balances gravity (the other
    chamber at tank pressure), so the arm neither jumps nor sags at the start.
    """
    for j, (lo, hi) in enumerate(joint_limits(params)):
        if not lo <= q0[j] <= hi:
            raise ValueError(
                f"q0[{j}] = {math.degrees(q0[j]):.2f} deg is outside the stroke's"
                f" [{math.degrees(lo):.2f}, {math.degrees(hi):.2f}] deg"
            )
    p = pack(params)
    x = np.zeros(NX)
    x[X_Q : X_Q + 2] = q0
    c1, s1, c2, s2 = math.cos(q0[0]), math.sin(q0[0]), math.cos(q0[1]), math.sin(q0[1])
    load = gravity(p, OFF_DYN, c1, c1 * c2 - s1 * s2)
    for j, (c, s) in enumerate(((c1, s1), (c2, s2))):
        stroke, r = cylinder(p, OFF_GEOM + j * NGEOM, c, s)
        if params.model == "reduced":
            x[X_STROKE + j] = stroke
        else:
            force = load[j] / r
            x[X_PA + j] = max(force, 0.0) / p[OFF_MMP + M_AA]
            x[X_PB + j] = max(-force, 0.0) / p[OFF_MMP + M_AB]
    return x


@numba.njit(cache=True, error_model="numpy", inline="always")
def _joint(
    x: np.ndarray, p: np.ndarray, j: int, c: float, s: float, f: float, out: np.ndarray
) -> tuple[float, float]:
    """Actuator rates of joint j into ``out``; returns its lever arm r (m) and torque (N m).

    c, s: cosine and sine of the joint angle; f: seal friction force (N) held on the piston.
    """
    stroke, r = cylinder(p, OFF_GEOM + j * NGEOM, c, s)
    xdot = r * x[X_QD + j]
    pa, pb, w = x[X_PA + j], x[X_PB + j], x[X_W + j]
    di, dw = motor(p, OFF_MMP, x[X_V + j], x[X_I + j], w, pa - pb)
    dpa, dpb = chambers(p, OFF_MMP, pa, pb, w, stroke, xdot)
    out[X_I + j], out[X_W + j], out[X_PA + j], out[X_PB + j] = di, dw, dpa, dpb
    return r, r * (piston_force(p, OFF_MMP, pa, pb, stroke, xdot) - f)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _deriv(
    x: np.ndarray, p: np.ndarray, f1: float, f2: float, out: np.ndarray
) -> tuple[float, float, float, float, float]:
    """dx/dt of the full model into ``out`` with seal friction forces f1, f2 (N) held.

    Returns M11, M12, M22 (kg m^2) and the lever arms r1, r2 (m) at x.
    """
    c1, s1, c2, s2 = math.cos(x[X_Q]), math.sin(x[X_Q]), math.cos(x[X_Q + 1]), math.sin(x[X_Q + 1])
    r1, tau1 = _joint(x, p, 0, c1, s1, f1, out)
    r2, tau2 = _joint(x, p, 1, c2, s2, f2, out)
    qd1, qd2 = x[X_QD], x[X_QD + 1]
    m11, m12, m22 = mass_matrix(p, OFF_DYN, c2)
    b1, b2 = bias(p, OFF_DYN, c1, c1 * c2 - s1 * s2, s2, qd1, qd2)
    out[X_QD], out[X_QD + 1] = solve2(m11, m12, m22, tau1 - b1, tau2 - b2)
    out[X_Q], out[X_Q + 1] = qd1, qd2
    out[X_V], out[X_V + 1] = 0.0, 0.0
    return m11, m12, m22, r1, r2


@numba.njit(cache=True, error_model="numpy")
def _substep(x: np.ndarray, h: float, p: np.ndarray, k: np.ndarray) -> None:
    """One RK4 substep of h seconds with the seal friction held at its implicit value."""
    k1, k2, k3, k4, z = k[0], k[1], k[2], k[3], k[4]  # k[5, :2]: the friction's last root
    m11, m12, m22, r1, r2 = _deriv(x, p, 0.0, 0.0, k1)
    f1, f2 = implicit_seal_friction(
        p,
        OFF_MMP,
        m11 / (r1 * r1 * h),
        m12 / (r1 * r2 * h),
        m22 / (r2 * r2 * h),
        r1 * (x[X_QD] + h * k1[X_QD]),
        r2 * (x[X_QD + 1] + h * k1[X_QD + 1]),
        stribeck_level(p, OFF_MMP, r1 * x[X_QD]),
        stribeck_level(p, OFF_MMP, r2 * x[X_QD + 1]),
        k[5],
    )
    a1, a2 = solve2(m11, m12, m22, r1 * f1, r2 * f2)
    k1[X_QD] -= a1
    k1[X_QD + 1] -= a2
    for i in range(NX):
        z[i] = x[i] + 0.5 * h * k1[i]
    _deriv(z, p, f1, f2, k2)
    for i in range(NX):
        z[i] = x[i] + 0.5 * h * k2[i]
    _deriv(z, p, f1, f2, k3)
    for i in range(NX):
        z[i] = x[i] + h * k3[i]
    _deriv(z, p, f1, f2, k4)
    for i in range(NX):
        x[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


@numba.njit(cache=True, error_model="numpy")
def _full_step(x: np.ndarray, dt: float, p: np.ndarray) -> None:
    n = max(1, math.ceil(dt / p[P_SUBSTEP] - 1e-9))
    h = dt / n
    k = np.empty((6, NX))
    k[5, 0] = math.nan  # no root yet: each sample starts the friction's Newton afresh
    for _ in range(n):
        _substep(x, h, p, k)


@numba.njit(cache=True, error_model="numpy")
def _reduced_step(x: np.ndarray, dt: float, p: np.ndarray) -> None:
    stroke_max = p[OFF_MMP + M_STROKE]
    for j in range(2):
        gb, rb = OFF_GEOM + j * NGEOM, OFF_RED + j * NRED
        tau = p[rb + R_TAU]
        decay = math.exp(-dt / tau)
        u = x[X_V + j]
        mag = abs(u) - p[rb + R_SHIFT]
        if mag <= 0.0:
            target = p[rb + R_CREEP]
        elif u > 0.0:
            target = p[rb + R_GAIN_EXTEND] * mag
        else:
            target = -p[rb + R_GAIN_RETRACT] * mag
        v = x[X_SPEED + j]
        stroke = x[X_STROKE + j] + target * dt + (v - target) * tau * (1.0 - decay)
        v = target + (v - target) * decay
        if stroke <= 0.0:
            stroke, v = 0.0, max(v, 0.0)
        elif stroke >= stroke_max:
            stroke, v = stroke_max, min(v, 0.0)
        q = angle_at_stroke(p, gb, stroke)
        _, r = cylinder(p, gb, math.cos(q), math.sin(q))
        x[X_Q + j], x[X_QD + j], x[X_STROKE + j], x[X_SPEED + j] = q, v / r, stroke, v


@numba.njit(cache=True, error_model="numpy")
def output(x: np.ndarray, duty: np.ndarray, p: np.ndarray) -> None:
    """Set the PWM stage of x to duty[2] (boom, arm) in [-1, 1]: its voltage is held until
    the next output."""
    for j in range(2):
        x[X_V + j] = pwm_voltage(p, OFF_SENS, duty[j])


@numba.njit(cache=True, error_model="numpy")
def step(x: np.ndarray, duty: np.ndarray, dt: float, p: np.ndarray) -> None:
    """Advance the rig state x in place by dt seconds holding PWM duty[2] (boom, arm) in [-1, 1]."""
    if not dt > 0.0:
        raise ValueError("dt must be > 0")
    output(x, duty, p)
    if p[P_MODEL] == MODEL_FULL:
        _full_step(x, dt, p)
    else:
        _reduced_step(x, dt, p)


@numba.njit(cache=True, error_model="numpy")
def place(x: np.ndarray, p: np.ndarray, j: int, q: float) -> None:
    """Put joint j at angle q (rad), its other state kept (the reduced model: its stroke)."""
    x[X_Q + j] = q
    if p[P_MODEL] == MODEL_REDUCED:
        x[X_STROKE + j], _ = cylinder(p, OFF_GEOM + j * NGEOM, math.cos(q), math.sin(q))


@numba.njit(cache=True, error_model="numpy")
def counts(x: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Encoder counts (int64[2]) of the true joint angles into ``out``."""
    for j in range(2):
        out[j] = encoder_count(p, OFF_SENS, x[X_Q + j])


@numba.njit(cache=True, error_model="numpy")
def counts_to_angle(c: int, p: np.ndarray) -> float:
    """The joint angle (rad) an encoder count stands for."""
    return c * p[OFF_SENS + S_RAD_PER_COUNT]


@numba.njit(cache=True, error_model="numpy")
def truth(x: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Ground truth into out[NTRUTH], in RigTruth's order (reduced: pressures, speed, current 0)."""
    full = p[P_MODEL] == MODEL_FULL
    for j in range(2):
        q = x[X_Q + j]
        stroke, _ = cylinder(p, OFF_GEOM + j * NGEOM, math.cos(q), math.sin(q))
        out[j], out[2 + j], out[4 + j], out[14 + j] = q, x[X_QD + j], stroke, x[X_V + j]
        if full:
            out[6 + j], out[8 + j], out[10 + j], out[12 + j] = (
                x[X_PA + j],
                x[X_PB + j],
                x[X_W + j],
                x[X_I + j],
            )
        else:
            out[6 + j], out[8 + j], out[10 + j], out[12 + j] = 0.0, 0.0, 0.0, 0.0


class Rig:
    """The rig as a Python object, for daemons and tests: state ``x``, parameter vector ``p``."""

    def __init__(self, params: RigParams, q0: tuple[float, float]) -> None:
        self.params = params
        self.p = pack(params)
        self.x = initial_state(params, q0)
        self._duty = np.zeros(2)
        self._counts = np.zeros(2, dtype=np.int64)

    def step(self, duty: tuple[float, float] | np.ndarray, dt: float) -> None:
        """Hold duty (boom, arm) in [-1, 1] for dt seconds."""
        self._duty[:] = duty
        step(self.x, self._duty, dt, self.p)

    def output_off(self) -> None:
        """Zero the PWM stage now, without stepping: what the device leaves when it stops."""
        self._duty[:] = 0.0
        output(self.x, self._duty, self.p)

    def counts(self) -> np.ndarray:
        """Encoder counts, int64[2]."""
        counts(self.x, self.p, self._counts)
        return self._counts.copy()

    def encoder(self) -> tuple[np.ndarray, np.ndarray]:
        """What the encoder reads: counts (int64[2]) and the angles they stand for (rad[2])."""
        c = self.counts()
        return c, np.array([counts_to_angle(c[0], self.p), counts_to_angle(c[1], self.p)])

    def angles(self) -> np.ndarray:
        """Encoder angles, rad[2]."""
        return self.encoder()[1]

    def truth(self) -> np.ndarray:
        """Ground truth, float64[NTRUTH] in the field order of ``messages.RigTruth``."""
        out = np.zeros(NTRUTH)
        truth(self.x, self.p, out)
        return out
