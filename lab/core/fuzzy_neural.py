"""FN: fuzzy self-tuning with a single-node neural network and a PD tuning block (eqs 18-24).

``form = "recommended"`` (docs/MODEL.md section 4c): the neural node weighs the P, I and D channels
of the fuzzy output, x = [uF, IF, filtered duF/dt] (the D channel only with
``derivative_channel``: on a 0.09 deg encoder its input is count noise, which its learnt
weight turns into chatter), u = sat(w . x + u_PD) with u_PD = Kpd e + Kdd ed, and the
feedback-error-learning step w += eta u_PD x / (delta + |x|^2), clipped to [w_min, w_max],
with sigma-leakage towards w0, frozen inside the error dead zone. IF integrates uF with the
fuzzy PID's anti-windup and, besides, within |w0_2 IF| <= u_max of the initial weight:
bounded by the learnt w2 alone, IF grew without limit as w2 fell, a windup that held the boom
off the circle. ``form = "literal"`` keeps the paper's printed reading, x1 = x2 = x3 = uF,
normalised by delta + sum |x_i|. e in deg, u in V, duty = u / u_max.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lab.core.control import Parameter, Term, Value, kernel
from lab.core.fuzzy import infer
from lab.core.paper import (
    RATE_FILTER,
    S_E1,
    S_ED,
    S_START,
    U_MAX,
    PaperController,
    clamp_integral,
    filtered_error,
    sat,
)


def _gain(name: str, unit: str, default: float, doc: str, tune: tuple[float, float] | bool = False):
    return Parameter(name, unit, default, (0.0, 1e3), tune, doc=doc)


PARAMETERS = (
    U_MAX,
    Parameter(
        "form",
        default="recommended",
        choices=("recommended", "literal"),
        doc="P/I/D channels (docs/MODEL.md 4c), or eqs 18-23 as printed",
    ),
    Parameter("derivative_channel", default=False, doc="assumed: learn a weight on duF/dt"),
    Parameter("k1_per_deg", "1/deg", 0.5, (1e-6, 100.0), (0.05, 5.0), doc="assumed, as fpid"),
    Parameter("k2_s_per_deg", "s/deg", 0.05, (1e-6, 100.0), (0.005, 0.5), doc="assumed, as fpid"),
    _gain("w0_1", "V", 5.4, "assumed: starts as the fuzzy PID's beta"),
    _gain("w0_2", "V/s", 6.0, "assumed: starts as the fuzzy PID's alpha"),
    _gain("w0_3", "V s", 0.0, "assumed"),
    _gain("eta", "", 0.1, "assumed: learning rate", (0.0, 1.0)),
    Parameter("delta", "", 0.001, (1e-12, 1e3), doc="assumed: normalisation guard"),
    _gain("leakage", "", 0.01, "assumed: sigma-leakage towards w0, per unit eta"),
    _gain("w_min", "", 0.0, "assumed"),
    _gain("w_max", "", 20.0, "assumed"),
    _gain("kpd_v_per_deg", "V/deg", 1.0, "assumed: PD tuning block, P", (0.0, 5.0)),
    _gain("kdd_v_s_per_deg", "V s/deg", 0.0, "assumed: PD tuning block, D"),
    _gain("dead_zone_deg", "deg", 0.05, "assumed: no learning while |e| is below this"),
    RATE_FILTER,
)
_AT = {p.name: i for i, p in enumerate(PARAMETERS)}  # the kernel's parameter vector
UMAX, LITERAL, DCH, K1, K2, W0 = (
    _AT[n] for n in ("u_max_v", "form", "derivative_channel", "k1_per_deg", "k2_s_per_deg", "w0_1")
)
ETA, DELTA, LEAK, WMIN, WMAX = (_AT[n] for n in ("eta", "delta", "leakage", "w_min", "w_max"))
KPD, KDD, EDZ, TAU = (
    _AT[n] for n in ("kpd_v_per_deg", "kdd_v_s_per_deg", "dead_zone_deg", "derivative_filter_s")
)
S_I, S_UF1, S_DUF, S_W = range(S_START + 1, S_START + 5)  # S_W: 3 weights


@kernel
def _step(p, s, measured_deg, reference_deg, dt, duty, terms):
    umax = p[UMAX]
    for j in range(2):
        sj, tj = s[j], terms[j]
        e, ed, first = filtered_error(sj, measured_deg[j], reference_deg[j], dt, p[TAU])
        uf = infer(sat(p[K1] * e, 1.0), sat(p[K2] * ed, 1.0))
        a_d = dt / (p[TAU] + dt)
        duf = 0.0 if first else sj[S_DUF] + a_d * ((uf - sj[S_UF1]) / dt - sj[S_DUF])
        w = sj[S_W : S_W + 3]
        upd = p[KPD] * e + p[KDD] * ed
        if p[LITERAL] != 0.0:
            x0, x1, x2 = uf, uf, uf
            norm = p[DELTA] + 3.0 * abs(uf)
        else:
            x0, x2 = uf, duf * p[DCH]
            rest = w[0] * x0 + w[2] * x2 + upd
            if first:
                sj[S_I] = (sj[S_START] - rest) / w[1] - dt * uf
            integral = sat(sj[S_I] + dt * uf, umax / p[W0 + 1])
            if w[1] > 0.0:
                integral = clamp_integral(integral, rest, w[1], umax)
            sj[S_I] = x1 = integral
            norm = p[DELTA] + x0 * x0 + x1 * x1 + x2 * x2
        u = sat(w[0] * x0 + w[1] * x1 + w[2] * x2 + upd, umax)
        tj[0] = w[0] * x0 + p[KPD] * e
        tj[1] = w[1] * x1
        tj[2] = w[2] * x2 + p[KDD] * ed
        tj[3] = uf
        if abs(e) > p[EDZ]:
            gain = p[ETA] * upd / norm
            leak = p[ETA] * p[LEAK]
            for i, x in enumerate((x0, x1, x2)):
                w[i] = min(max(w[i] + gain * x - leak * (w[i] - p[W0 + i]), p[WMIN]), p[WMAX])
        tj[4], tj[5], tj[6], tj[7] = w[0], w[1], w[2], u
        sj[S_UF1], sj[S_DUF] = uf, duf
        sj[S_E1], sj[S_ED] = e, ed
        duty[j] = u / umax


class FuzzyNeural(PaperController):
    """Fuzzy self-tuning with a single-node neural network and a PD tuning block (FN)."""

    name = "fn"
    parameters = PARAMETERS
    telemetry = (
        Term("p", "V"),
        Term("i", "V"),
        Term("d", "V"),
        Term("fuzzy"),
        Term("w1"),
        Term("w2"),
        Term("w3"),
        Term("u", "V"),
    )
    kernel = _step
    state_size = S_W + 3

    @classmethod
    def check(cls, params: Mapping[str, Value]) -> None:
        w0 = [params[f"w0_{i}"] for i in (1, 2, 3)]
        if not params["w_min"] <= params["w_max"]:
            raise ValueError(f"w_min ({params['w_min']}) must be <= w_max ({params['w_max']})")
        if not all(params["w_min"] <= w <= params["w_max"] for w in w0):  # type: ignore[operator]
            raise ValueError(f"w0 {w0} must lie within [w_min, w_max]")
        if params["form"] == "recommended" and not params["w0_2"] > 0:  # type: ignore[operator]
            raise ValueError(f"w0_2, the initial integral weight, must be > 0, got {w0[1]}")

    def reset(self, duty0: np.ndarray) -> None:
        super().reset(duty0)
        self.state[:, S_W : S_W + 3] = self.p[W0 : W0 + 3]
