"""The trivial plain-Python controller that bench/controller_speed.py measures: proportional,
one line of numpy per step, and optionally a busy wait that stands in for a costlier step.

    duty = clip(kp e + bias, -1, 1)  per joint, e = reference - encoder angle (deg);

the bias is set on the first step after a reset so that it outputs ``duty0`` (bumpless).
``spin_us`` > 0 spins that long in each step (what a step of that cost does to the realtime
loop). Run it:

    lab sim --controller bench/plain_controller.py:Proportional
    lab up --controller bench/plain_controller.py:Proportional --config FILE.toml
        # FILE.toml: [controllers.proportional] spin_us = 200
"""

from __future__ import annotations

import time

import numpy as np

import lab


class Proportional(lab.Controller):
    """P control with a bumpless bias: duty = clip(kp e + bias)."""

    name = "proportional"
    parameters = (
        lab.Parameter("kp_per_deg", "1/deg", 0.1, (0.0, 100.0), doc="duty per degree of error"),
        lab.Parameter(
            "spin_us", "us", 0.0, (0.0, 1e5), doc="busy wait in each step (bench: a costlier step)"
        ),
    )
    telemetry = (lab.Term("e", "deg"),)

    def reset(self, duty0: np.ndarray) -> None:
        self.duty0 = np.clip(np.asarray(duty0, dtype=np.float64), -1.0, 1.0)
        self.bias: np.ndarray | None = None

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        e = reference_deg - measured_deg
        kp = self.params["kp_per_deg"]
        if self.bias is None:
            self.bias = self.duty0 - kp * e
        self.terms[:, 0] = e
        spin_ns = int(self.params["spin_us"] * 1000.0)
        if spin_ns:
            until = time.perf_counter_ns() + spin_ns
            while time.perf_counter_ns() < until:
                pass
        return np.clip(kp * e + self.bias, -1.0, 1.0)
