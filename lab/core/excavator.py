"""The simulated excavator as a plant: ``lab.core.rig`` (``[rig] model`` full or reduced)
behind :class:`lab.core.plant.Plant`, found by name (``excavator``) as any plant is.

The in-process loop (``lab.core.loop``) runs its kernels directly, without a Python call a
sample (:attr:`Excavator.sim` holds the state and parameter vectors), so ``lab sim`` gives the
same samples through this plant as a lockstep run of the device does.
"""

from __future__ import annotations

import numpy as np

from lab.core import rig
from lab.core.plant import Plant


class Excavator(Plant):
    """The simulated mini excavator: two MMP-driven joints ([rig] model: full or reduced)."""

    name = "excavator"
    simulated = True
    has_truth = True

    def limits(self) -> np.ndarray:
        """[rig.limits]' joint ranges within the angles its soft stroke range reaches."""
        return rig.soft_bounds(self.rig)

    def configure(self, q0: tuple[float, float], dt: float) -> None:
        self.sim = rig.Rig(self.rig, q0)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.sim.encoder()

    def write(self, duty: np.ndarray, dt: float) -> None:
        self.sim.step(duty, dt)

    def off(self) -> None:
        self.sim.output_off()

    def truth(self) -> np.ndarray:
        return self.sim.truth()
