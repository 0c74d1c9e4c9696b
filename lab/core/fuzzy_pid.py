"""Fuzzy PID (paper eq. 17): the Table 2 fuzzy block with a PI block on its output.

uF = infer(sat(K1 e), sat(K2 ed)), IF += T uF, u = alpha IF + beta uF, duty = u / u_max; the
anti-windup clamps IF to what brings u to +-u_max, so saturation never winds it up. e in deg,
ed its filtered rate (deg/s), u in V.
"""

from __future__ import annotations

from lab.core.control import Parameter, Term, kernel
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

UMAX, K1, K2, ALPHA, BETA, TAU = range(6)  # the parameter vector: declaration order
S_I = S_START + 1


@kernel
def _step(p, s, measured_deg, reference_deg, dt, duty, terms):
    umax, alpha, beta = p[UMAX], p[ALPHA], p[BETA]
    for j in range(2):
        sj, tj = s[j], terms[j]
        e, ed, first = filtered_error(sj, measured_deg[j], reference_deg[j], dt, p[TAU])
        uf = infer(sat(p[K1] * e, 1.0), sat(p[K2] * ed, 1.0))
        if first:
            sj[S_I] = (sj[S_START] - beta * uf) / alpha - dt * uf
        sj[S_I] = clamp_integral(sj[S_I] + dt * uf, beta * uf, alpha, umax)
        u = sat(alpha * sj[S_I] + beta * uf, umax)
        tj[0], tj[1], tj[2], tj[3] = beta * uf, alpha * sj[S_I], uf, u
        sj[S_E1], sj[S_ED] = e, ed
        duty[j] = u / umax


class FuzzyPid(PaperController):
    """Fuzzy PID of eq. 17: the Table 2 fuzzy block with a PI block on its output."""

    name = "fpid"
    parameters = (
        U_MAX,
        Parameter(
            "k1_per_deg",
            "1/deg",
            0.5,
            (1e-6, 100.0),
            (0.05, 5.0),
            doc="assumed: e saturates at 2 deg",
        ),
        Parameter(
            "k2_s_per_deg",
            "s/deg",
            0.05,
            (1e-6, 100.0),
            (0.005, 0.5),
            doc="assumed: the error rate saturates at 20 deg/s",
        ),
        Parameter("alpha", "V/s", 6.0, (1e-6, 1e3), (0.5, 100.0), doc="assumed: integral gain"),
        Parameter("beta", "V", 5.4, (0.0, 1e3), (0.5, 12.0), doc="assumed: proportional gain"),
        RATE_FILTER,
    )
    telemetry = (Term("p", "V"), Term("i", "V"), Term("fuzzy"), Term("u", "V"))
    kernel = _step
    state_size = S_I + 1
