"""A pip-installable controller for lab: ``pip install examples/plugin``, then
``lab sim --controller bang_bang``."""

from __future__ import annotations

import numpy as np

import lab


class BangBang(lab.Controller):
    """Bang-bang with a dead band: full duty towards the reference outside +-band_deg."""

    name = "bang_bang"
    parameters = (
        lab.Parameter("band_deg", "deg", 0.3, (0.0, 10.0), tune=(0.05, 2.0)),
        lab.Parameter("duty", "", 0.6, (0.0, 1.0), tune=(0.1, 1.0)),
    )
    telemetry = (lab.Term("e", "deg"),)

    def reset(self, duty0: np.ndarray) -> None:
        pass

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        e = reference_deg - measured_deg
        self.terms[:, 0] = e
        return np.where(np.abs(e) > self.params["band_deg"], np.sign(e) * self.params["duty"], 0.0)
