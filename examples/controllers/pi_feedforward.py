"""A PI controller with velocity feedforward as a numba kernel: the fast path of `lab`.

    u = Kff r_dot + Kp e + Ki integral(e),  duty = u / u_max, the integral clamped so that
    |u| <= u_max (no windup).

e = reference - encoder angle (deg); r_dot, the reference's rate (deg/s), differenced from
the reference itself. The kernel runs inside `lab sim`'s compiled loop and in the controller
daemon alike. Run it:

    lab sim --controller examples/controllers/pi_feedforward.py:PiFeedforward
"""

from __future__ import annotations

import numpy as np

import lab

# the parameter vector the kernel gets: the parameters in declaration order
U_MAX, KP, KI, KFF = range(4)
# the state per joint: stepped since the reset (0/1), integral (deg s), last reference (deg),
# the output to start from (V)
PRIMED, INTEGRAL, LAST_REF, START = range(4)


@lab.kernel
def step(p, s, measured_deg, reference_deg, dt, duty, terms):
    for j in range(2):
        e = reference_deg[j] - measured_deg[j]
        first = s[j, PRIMED] == 0.0
        rate = 0.0 if first else (reference_deg[j] - s[j, LAST_REF]) / dt
        ff = p[KFF] * rate
        if first:  # bumpless: the integral that gives the start output
            s[j, INTEGRAL] = (s[j, START] - ff - p[KP] * e) / p[KI] if p[KI] > 0 else 0.0
        else:
            s[j, INTEGRAL] += e * dt
        if p[KI] > 0:  # clamp: p e + i + ff within +-u_max
            hi = (p[U_MAX] - ff - p[KP] * e) / p[KI]
            lo = (-p[U_MAX] - ff - p[KP] * e) / p[KI]
            s[j, INTEGRAL] = min(max(s[j, INTEGRAL], lo), hi)
        u = min(max(ff + p[KP] * e + p[KI] * s[j, INTEGRAL], -p[U_MAX]), p[U_MAX])
        s[j, PRIMED], s[j, LAST_REF] = 1.0, reference_deg[j]
        terms[j, 0], terms[j, 1], terms[j, 2] = p[KP] * e, p[KI] * s[j, INTEGRAL], ff
        duty[j] = u / p[U_MAX]


class PiFeedforward(lab.KernelController):
    """PI with velocity feedforward and a clamped integral, as a numba kernel."""

    name = "pi_feedforward"
    parameters = (
        lab.Parameter("u_max_v", "V", 12.0, (0.1, 100.0)),
        lab.Parameter("kp_v_per_deg", "V/deg", 3.0, (0.0, 100.0), tune=(0.1, 20.0)),
        lab.Parameter("ki_v_per_deg_s", "V/(deg s)", 2.0, (0.0, 1000.0), tune=(0.01, 50.0)),
        lab.Parameter("kff_v_s_per_deg", "V s/deg", 1.5, (0.0, 100.0), tune=(0.0, 5.0)),
    )
    telemetry = (lab.Term("p", "V"), lab.Term("i", "V"), lab.Term("ff", "V"))
    kernel = step
    state_size = 4

    def reset(self, duty0: np.ndarray) -> None:
        self.state[:] = 0.0
        self.state[:, START] = np.clip(duty0, -1.0, 1.0) * self.params["u_max_v"]
