"""Conventional PID (paper eq. 16), in the velocity form the printed equation means.

du = Kp (e - e1) + Kp T/Ti e + Kp Td (ed - ed1), u = sat(u1 + du), duty = u / u_max: storing
the saturated u is the anti-windup. e = reference - encoder angle (deg); ed, its rate,
first-order filtered (one encoder count over 1 ms is 90 deg/s); u in V.
"""

from __future__ import annotations

from collections.abc import Mapping

from lab.core.control import Parameter, Term, Value, kernel
from lab.core.paper import (
    RATE_FILTER,
    S_E1,
    S_ED,
    S_START,
    U_MAX,
    PaperController,
    filtered_error,
    sat,
)

UMAX, KP, TI, TD, TAU = range(5)  # the parameter vector: declaration order
S_U = S_START + 1


@kernel
def _step(p, s, measured_deg, reference_deg, dt, duty, terms):
    for j in range(2):
        sj, tj = s[j], terms[j]
        e, ed, first = filtered_error(sj, measured_deg[j], reference_deg[j], dt, p[TAU])
        kp = p[KP]
        du = kp * (e - sj[S_E1]) + kp * dt / p[TI] * e + kp * p[TD] * (ed - sj[S_ED])
        u = sat((sj[S_START] if first else sj[S_U]) + du, p[UMAX])
        tj[0] = kp * e
        tj[2] = kp * p[TD] * ed
        tj[1] = u - tj[0] - tj[2]
        tj[3] = u
        sj[S_E1], sj[S_ED], sj[S_U] = e, ed, u
        duty[j] = u / p[UMAX]


class Pid(PaperController):
    """Incremental (velocity-form) PID with saturation anti-windup."""

    name = "pid"
    parameters = (
        U_MAX,
        Parameter(
            "kp_v_per_deg",
            "V/deg",
            1.0,
            (-1000.0, 1000.0),
            (0.1, 20.0),
            doc="assumed; negative reverses the action (the joints run into their limits)",
        ),
        Parameter("ti_s", "s", 1.0, (1e-3, 1e3), (0.02, 20.0), doc="assumed"),
        Parameter("td_s", "s", 0.0, (0.0, 10.0), (0.0, 0.1), doc="assumed (D off)"),
        RATE_FILTER,
    )
    telemetry = (Term("p", "V"), Term("i", "V"), Term("d", "V"), Term("u", "V"))
    kernel = _step
    state_size = S_U + 1

    @classmethod
    def check(cls, params: Mapping[str, Value]) -> None:
        if params["kp_v_per_deg"] == 0:
            raise ValueError("kp_v_per_deg must be non-zero")
