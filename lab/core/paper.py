"""What the paper's three controllers share: their first state entries and the filtered
error rate, saturation and anti-windup in their kernels, the output limit and the rate
filter among their parameters, and a bumpless reset.

Units follow the paper: the error e in degrees (reference minus encoder angle), the output
u in volts, saturated at +-u_max; the duty is u / u_max. The error rate is the first-order
filtered difference quotient (time constant ``derivative_filter_s``), since one encoder
count over 1 ms is 90 deg/s.
"""

from __future__ import annotations

import numba
import numpy as np

from lab.core.control import KernelController, Parameter

U_MAX = Parameter("u_max_v", "V", 12.0, (0.1, 100.0), doc="paper: DC 12 V supply")
"""The output limit, first of every built-in's parameters (p[0] in its kernel)."""
RATE_FILTER = Parameter("derivative_filter_s", "s", 0.02, (0.0, 10.0), doc="assumed")
"""The time constant of the error-rate filter."""


@numba.njit(cache=True)
def sat(v: float, limit: float) -> float:
    """v clamped to [-limit, limit]."""
    return min(max(v, -limit), limit)


@numba.njit(cache=True)
def clamp_integral(integral: float, rest: float, gain: float, umax: float) -> float:
    """Anti-windup: the integral at most what brings gain * integral + rest to +-umax."""
    return min(max(integral, (-umax - rest) / gain), (umax - rest) / gain)


S_PRIMED, S_E1, S_ED, S_START = range(4)
"""The first state entries per joint of every built-in: stepped since the reset (0/1), the
last error (deg), its filtered rate (deg/s), the output to start from (V)."""


@numba.njit(cache=True)
def filtered_error(
    s: np.ndarray, measured_deg: float, reference_deg: float, dt: float, tau_s: float
) -> tuple[float, float, bool]:
    """(e, ed, first): the error (deg), its rate filtered at time constant tau_s (deg/s),
    and whether this is the first step since the reset. Updates nothing but S_PRIMED and,
    on the first step, S_E1; the caller stores e and ed once the step is done."""
    e = reference_deg - measured_deg
    first = s[S_PRIMED] == 0.0
    if first:
        s[S_E1] = e
        s[S_PRIMED] = 1.0
    ed = s[S_ED] + dt / (tau_s + dt) * ((e - s[S_E1]) / dt - s[S_ED])
    return e, ed, first


class PaperController(KernelController):
    """A built-in: its state starts with S_PRIMED, S_E1, S_ED, S_START; its first parameter
    is U_MAX. A reset clears the state and starts from duty0 (bumpless)."""

    def reset(self, duty0: np.ndarray) -> None:
        self.state[:] = 0.0
        self.state[:, S_START] = np.clip(duty0, -1, 1) * self.p[0]
