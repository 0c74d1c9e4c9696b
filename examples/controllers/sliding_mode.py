"""A sliding-mode controller in plain Python: no numba, one file, for `lab`.

    s = de/dt + lambda e,  duty = sat(s / phi)  per joint: towards the reference.

e = reference - encoder angle (deg), its rate filtered over ``filter_s``; the boundary layer
``phi`` (deg/s) keeps it from chattering on the 0.09 deg encoder. Run it:

    lab sim --controller examples/controllers/sliding_mode.py:SlidingMode
"""

from __future__ import annotations

import numpy as np

import lab


class SlidingMode(lab.Controller):
    """Sliding mode with a boundary layer: duty = sat((de/dt + lambda e) / phi)."""

    name = "sliding_mode"
    parameters = (
        lab.Parameter("lambda_per_s", "1/s", 20.0, (0.1, 100.0), tune=(1.0, 50.0)),
        lab.Parameter("phi_deg_s", "deg/s", 10.0, (0.1, 1000.0), tune=(1.0, 100.0)),
        lab.Parameter("filter_s", "s", 0.02, (0.0, 1.0)),
    )
    telemetry = (lab.Term("s", "deg/s"), lab.Term("e_rate", "deg/s"))

    def reset(self, duty0: np.ndarray) -> None:
        self.last_e: np.ndarray | None = None
        self.rate = np.zeros(2)

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        e = reference_deg - measured_deg
        if self.last_e is not None:
            a = dt / (self.params["filter_s"] + dt)
            self.rate += a * ((e - self.last_e) / dt - self.rate)
        self.last_e = e
        s = self.rate + self.params["lambda_per_s"] * e
        self.terms[:, 0], self.terms[:, 1] = s, self.rate
        return np.clip(s / self.params["phi_deg_s"], -1.0, 1.0)
