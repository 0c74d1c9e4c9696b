"""The paper's three joint controllers behind one protocol: PID, fuzzy PID and FN.

Units follow the paper: the error e is in degrees (reference minus encoder angle), the
controller output u in volts, saturated at +-``u_max_v``; the command on the bus is the duty
u / u_max_v in [-1, 1]. The error rate is the first-order filtered difference quotient
(time constant ``derivative_filter_s``), since one encoder count over 1 ms is 90 deg/s.

- PID (paper eq. 16): the velocity form the printed equation means,
  du = Kp (e - e1) + Kp T/Ti e + Kp Td (ed - ed1), u = sat(u1 + du); storing the saturated
  u is the anti-windup. The D term acts on the filtered error rate ed.
- Fuzzy PID (eq. 17): uF = infer(sat(K1 e), sat(K2 ed)), IF += T uF, u = alpha IF + beta uF;
  anti-windup clamps IF to what brings u to +-u_max, so saturation never winds it up.
- FN (eqs 18-24), ``form = "recommended"`` (MODEL.md section 4c): the neural node weighs the
  P, I and D channels of the fuzzy output, x = [uF, IF, filtered duF/dt] (the D channel only
  with ``derivative_channel``: on a 0.09 deg encoder its input is count noise, which its
  learnt weight turns into chatter, 0.56 deg on the circle against 0.21 deg without),
  u = sat(w . x + u_PD) with u_PD = Kpd e + Kdd ed, and the feedback-error-learning step
  w += eta u_PD x / (delta + |x|^2), clipped to [w_min, w_max], with sigma-leakage towards w0,
  frozen inside the error dead zone. IF integrates uF with the fuzzy PID's anti-windup and,
  besides, within |w0_2 IF| <= u_max of the initial weight: bounded by the learnt w2 alone,
  IF grew without limit as w2 fell, a windup that held the boom 2 deg off the circle.
  ``form = "literal"`` keeps the paper's printed reading,
  x1 = x2 = x3 = uF, normalised by delta + sum |x_i|.

Every controller starts from a given output (``reset(duty0)``): the first step after a reset
sets the integral state so that its output equals duty0 exactly, so a runtime switch is
bumpless. All three share one numba kernel, so a daemon stepping one sample at a time and the
batch loop of ``lab sim`` compute bit-identical commands.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Literal, Protocol

import numba
import numpy as np

from lab.core.fuzzy import infer
from lab.core.units import DEG_PER_RAD


class Kind(enum.IntEnum):
    """Controller selector; the value is the ``controller`` field on the bus."""

    PID = 0
    FPID = 1
    FN = 2


def _positive(**values: float) -> None:
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value}")


def _non_negative(**values: float) -> None:
    for name, value in values.items():
        if not value >= 0:
            raise ValueError(f"{name} must be >= 0, got {value}")


@dataclass(frozen=True, slots=True)
class PidGains:
    """Incremental PID: Kp in V/deg (negative: the action reversed, which on this rig drives
    the joints away from the reference, into their soft limits), integral and derivative
    times in s."""

    kp_v_per_deg: float
    ti_s: float
    td_s: float
    derivative_filter_s: float

    def __post_init__(self) -> None:
        if not (self.kp_v_per_deg != 0 and math.isfinite(self.kp_v_per_deg)):
            raise ValueError(f"kp_v_per_deg must be finite and non-zero, got {self.kp_v_per_deg}")
        _positive(ti_s=self.ti_s)
        _non_negative(td_s=self.td_s, derivative_filter_s=self.derivative_filter_s)


@dataclass(frozen=True, slots=True)
class FuzzyPidGains:
    """Fuzzy PID scaling: K1 in 1/deg, K2 in s/deg, alpha and beta in V per fuzzy unit."""

    k1_per_deg: float
    k2_s_per_deg: float
    alpha: float
    beta: float
    derivative_filter_s: float

    def __post_init__(self) -> None:
        _positive(k1_per_deg=self.k1_per_deg, k2_s_per_deg=self.k2_s_per_deg, alpha=self.alpha)
        _non_negative(beta=self.beta, derivative_filter_s=self.derivative_filter_s)


@dataclass(frozen=True, slots=True)
class FuzzyNeuralGains:
    """FN: fuzzy scaling (as FPID), initial weights w0, learning rate eta, PD tuning block."""

    form: Literal["recommended", "literal"]
    derivative_channel: bool
    k1_per_deg: float
    k2_s_per_deg: float
    w0: tuple[float, float, float]
    eta: float
    delta: float
    leakage: float
    w_min: float
    w_max: float
    kpd_v_per_deg: float
    kdd_v_s_per_deg: float
    dead_zone_deg: float
    derivative_filter_s: float

    def __post_init__(self) -> None:
        _positive(k1_per_deg=self.k1_per_deg, k2_s_per_deg=self.k2_s_per_deg, delta=self.delta)
        _non_negative(
            eta=self.eta,
            leakage=self.leakage,
            kpd_v_per_deg=self.kpd_v_per_deg,
            kdd_v_s_per_deg=self.kdd_v_s_per_deg,
            dead_zone_deg=self.dead_zone_deg,
            derivative_filter_s=self.derivative_filter_s,
        )
        if not self.w_min <= self.w_max:
            raise ValueError(f"w_min ({self.w_min}) must be <= w_max ({self.w_max})")
        if not all(self.w_min <= w <= self.w_max for w in self.w0):
            raise ValueError(f"w0 {self.w0} must lie within [w_min, w_max]")
        if self.form == "recommended" and not self.w0[1] > 0:
            raise ValueError(f"w0[1], the initial integral weight, must be > 0, got {self.w0[1]}")


@dataclass(frozen=True, slots=True)
class ControllersConfig:
    """Gains of all three controllers and the output limit (V) they share."""

    u_max_v: float
    pid: PidGains
    fpid: FuzzyPidGains
    fn: FuzzyNeuralGains

    def __post_init__(self) -> None:
        _positive(u_max_v=self.u_max_v)


# Parameter vector layout (shared by all kinds; each kind reads its own entries).
P_UMAX, P_TAUD = 0, 1
P_KP, P_TI, P_TD = 2, 3, 4
P_K1, P_K2, P_ALPHA, P_BETA = 5, 6, 7, 8
P_W0 = 9  # 3 entries
P_ETA, P_DELTA, P_LEAK, P_WMIN, P_WMAX, P_KPD, P_KDD, P_EDZ, P_LITERAL, P_DCH = range(12, 22)
NP = 22

# Per-joint state layout.
S_PRIMED, S_E1, S_ED, S_U, S_I, S_UF1, S_DUF, S_START = range(8)
S_W = 8  # 3 weights
NS = 11

# Telemetry terms per joint: error (rad), p, i, d (V), fuzzy output, weights[3], voltage (V).
T_ERR, T_P, T_I, T_D, T_FUZZY = range(5)
T_W = 5
T_VOLT = 8
NTERMS = 9


def pack(kind: Kind, cfg: ControllersConfig) -> np.ndarray:
    """The float64 parameter vector of controller ``kind`` for the kernel."""
    p = np.zeros(NP)
    p[P_UMAX] = cfg.u_max_v
    if kind is Kind.PID:
        g = cfg.pid
        p[P_TAUD], p[P_KP], p[P_TI], p[P_TD] = g.derivative_filter_s, g.kp_v_per_deg, g.ti_s, g.td_s
    elif kind is Kind.FPID:
        f = cfg.fpid
        p[P_TAUD], p[P_K1], p[P_K2] = f.derivative_filter_s, f.k1_per_deg, f.k2_s_per_deg
        p[P_ALPHA], p[P_BETA] = f.alpha, f.beta
    else:
        n = cfg.fn
        p[P_TAUD], p[P_K1], p[P_K2] = n.derivative_filter_s, n.k1_per_deg, n.k2_s_per_deg
        p[P_W0 : P_W0 + 3] = n.w0
        p[P_ETA], p[P_DELTA], p[P_LEAK] = n.eta, n.delta, n.leakage
        p[P_WMIN], p[P_WMAX], p[P_KPD], p[P_KDD] = (
            n.w_min,
            n.w_max,
            n.kpd_v_per_deg,
            n.kdd_v_s_per_deg,
        )
        p[P_EDZ], p[P_LITERAL] = n.dead_zone_deg, float(n.form == "literal")
        p[P_DCH] = float(n.derivative_channel)
    return p


@numba.njit(cache=True)
def reset_kernel(p: np.ndarray, s: np.ndarray, duty0: np.ndarray) -> None:
    """Clear the state of both joints; the next step outputs duty0 (fraction of u_max)."""
    for j in range(2):
        s[j, :] = 0.0
        s[j, S_START] = duty0[j] * p[P_UMAX]
        s[j, S_W : S_W + 3] = p[P_W0 : P_W0 + 3]


@numba.njit(cache=True)
def _sat(v: float, limit: float) -> float:
    return min(max(v, -limit), limit)


@numba.njit(cache=True)
def _clamp_integral(integral: float, rest: float, gain: float, umax: float) -> float:
    """Anti-windup: the integral at most what brings gain * integral + rest to +-umax."""
    return min(max(integral, (-umax - rest) / gain), (umax - rest) / gain)


@numba.njit(cache=True)
def step_kernel(
    kind: int,
    p: np.ndarray,
    s: np.ndarray,
    measured: np.ndarray,
    reference: np.ndarray,
    dt: float,
    duty: np.ndarray,
    terms: np.ndarray,
) -> None:
    """One sample of controller ``kind`` for both joints.

    measured, reference: joint angles (rad); dt: sample time (s, > 0); writes duty[2] in
    [-1, 1] and terms[2, NTERMS].
    """
    umax = p[P_UMAX]
    a_d = dt / (p[P_TAUD] + dt)
    for j in range(2):
        sj = s[j]
        e = (reference[j] - measured[j]) * DEG_PER_RAD
        first = sj[S_PRIMED] == 0.0
        if first:
            sj[S_E1] = e
            sj[S_PRIMED] = 1.0
        ed = sj[S_ED] + a_d * ((e - sj[S_E1]) / dt - sj[S_ED])
        tj = terms[j]
        tj[:] = 0.0
        if kind == 0:
            u_prev = sj[S_START] if first else sj[S_U]
            kp = p[P_KP]
            du = kp * (e - sj[S_E1]) + kp * dt / p[P_TI] * e + kp * p[P_TD] * (ed - sj[S_ED])
            u = _sat(u_prev + du, umax)
            tj[T_P] = kp * e
            tj[T_D] = kp * p[P_TD] * ed
            tj[T_I] = u - tj[T_P] - tj[T_D]
        else:
            uf = infer(_sat(p[P_K1] * e, 1.0), _sat(p[P_K2] * ed, 1.0))
            duf = 0.0 if first else sj[S_DUF] + a_d * ((uf - sj[S_UF1]) / dt - sj[S_DUF])
            if kind == 1:
                alpha, beta = p[P_ALPHA], p[P_BETA]
                if first:
                    sj[S_I] = (sj[S_START] - beta * uf) / alpha - dt * uf
                sj[S_I] = _clamp_integral(sj[S_I] + dt * uf, beta * uf, alpha, umax)
                u = _sat(alpha * sj[S_I] + beta * uf, umax)
                tj[T_P] = beta * uf
                tj[T_I] = alpha * sj[S_I]
            else:
                w = sj[S_W : S_W + 3]
                upd = p[P_KPD] * e + p[P_KDD] * ed
                if p[P_LITERAL] != 0.0:
                    x0, x1, x2 = uf, uf, uf
                    norm = p[P_DELTA] + 3.0 * abs(uf)
                else:
                    x0, x2 = uf, duf * p[P_DCH]
                    rest = w[0] * x0 + w[2] * x2 + upd
                    if first:
                        sj[S_I] = (sj[S_START] - rest) / w[1] - dt * uf
                    integral = _sat(sj[S_I] + dt * uf, umax / p[P_W0 + 1])
                    if w[1] > 0.0:
                        integral = _clamp_integral(integral, rest, w[1], umax)
                    sj[S_I] = x1 = integral
                    norm = p[P_DELTA] + x0 * x0 + x1 * x1 + x2 * x2
                u = _sat(w[0] * x0 + w[1] * x1 + w[2] * x2 + upd, umax)
                tj[T_P] = w[0] * x0 + p[P_KPD] * e
                tj[T_I] = w[1] * x1
                tj[T_D] = w[2] * x2 + p[P_KDD] * ed
                if abs(e) > p[P_EDZ]:
                    gain = p[P_ETA] * upd / norm
                    leak = p[P_ETA] * p[P_LEAK]
                    w[0] = min(
                        max(w[0] + gain * x0 - leak * (w[0] - p[P_W0]), p[P_WMIN]), p[P_WMAX]
                    )
                    w[1] = min(
                        max(w[1] + gain * x1 - leak * (w[1] - p[P_W0 + 1]), p[P_WMIN]), p[P_WMAX]
                    )
                    w[2] = min(
                        max(w[2] + gain * x2 - leak * (w[2] - p[P_W0 + 2]), p[P_WMIN]), p[P_WMAX]
                    )
                tj[T_W : T_W + 3] = w
            sj[S_UF1] = uf
            sj[S_DUF] = duf
            tj[T_FUZZY] = uf
        sj[S_E1] = e
        sj[S_ED] = ed
        sj[S_U] = u
        tj[T_ERR] = e / DEG_PER_RAD
        tj[T_VOLT] = u
        duty[j] = u / umax


class Controller(Protocol):
    """What every joint controller offers the loop, the daemons and the switch."""

    kind: Kind

    def step(self, measured: np.ndarray, reference: np.ndarray, dt: float) -> np.ndarray:
        """Duty [boom, arm] in [-1, 1] from encoder and reference angles (rad); dt in s."""
        ...

    def reset(self, duty0: np.ndarray | None = None) -> None:
        """Clear the state; the next step outputs duty0 (default zero): bumpless start."""
        ...

    @property
    def terms(self) -> np.ndarray:
        """Telemetry of the last step, shape (2, NTERMS)."""
        ...


class _KernelController:
    """A controller of one kind: its parameter vector, state and the shared kernel."""

    kind: Kind

    def __init__(self, cfg: ControllersConfig) -> None:
        self.params = pack(self.kind, cfg)
        self.state = np.zeros((2, NS))
        self._duty = np.zeros(2)
        self._terms = np.zeros((2, NTERMS))
        self.reset()

    def step(self, measured: np.ndarray, reference: np.ndarray, dt: float) -> np.ndarray:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        step_kernel(
            int(self.kind),
            self.params,
            self.state,
            np.asarray(measured, dtype=np.float64),
            np.asarray(reference, dtype=np.float64),
            dt,
            self._duty,
            self._terms,
        )
        return self._duty.copy()

    def reset(self, duty0: np.ndarray | None = None) -> None:
        start = (
            np.zeros(2) if duty0 is None else np.clip(np.asarray(duty0, dtype=np.float64), -1, 1)
        )
        reset_kernel(self.params, self.state, start)

    @property
    def terms(self) -> np.ndarray:
        return self._terms.copy()


class Pid(_KernelController):
    """Incremental (velocity-form) PID with saturation anti-windup."""

    kind = Kind.PID


class FuzzyPid(_KernelController):
    """Fuzzy PID of eq. 17: the Table 2 fuzzy block with a PI block on its output."""

    kind = Kind.FPID


class FuzzyNeural(_KernelController):
    """Fuzzy self-tuning with a single-node neural network and a PD tuning block (FN)."""

    kind = Kind.FN


CLASSES: dict[Kind, type[_KernelController]] = {
    Kind.PID: Pid,
    Kind.FPID: FuzzyPid,
    Kind.FN: FuzzyNeural,
}


def make(kind: Kind, cfg: ControllersConfig) -> Controller:
    """A fresh controller of ``kind``."""
    return CLASSES[kind](cfg)
