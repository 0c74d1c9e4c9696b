"""The controller that runs, switchable while the loop goes.

Switch requests (``lab switch``) queue up as they come (:meth:`Switchable.request`); between
two samples (:meth:`Switchable.apply`) the newest one takes effect: a fresh controller of
that name starts from the last duty (``reset(duty)``, bumpless). A request that names no
controller of the run is refused.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from lab.core.control import Controller
from lab.core.messages import EventKind, Notice


class Switchable:
    """The active controller of a run and the switch requests waiting for the next sample."""

    def __init__(self, makers: Mapping[str, Callable[[], Controller]], name: str) -> None:
        """``makers``: a fresh controller by name, for every controller the run may use."""
        self.makers = makers
        self.name = name
        self.controller = makers[name]()
        self.duty = np.zeros(2)  # the last step's output
        self._pending: list[str] = []

    def request(self, name: object) -> Notice | None:
        """Queue a switch to controller ``name``; a ``switch_refused`` event if the run has
        none of that name."""
        if not isinstance(name, str) or name not in self.makers:
            known = ", ".join(self.makers)
            error = f"unknown controller {name!r} (known: {known})"
            return Notice(EventKind.SWITCH_REFUSED, 0, {"error": error})
        self._pending.append(name)
        return None

    def apply(self, k: int) -> Notice | None:
        """Before sample ``k``: switch to the newest request, if it changes the controller;
        a ``switched`` event if it did."""
        if not self._pending:
            return None
        name = self._pending[-1]
        self._pending.clear()
        if name == self.name:
            return None
        self.controller = self.makers[name]()
        self.controller.reset(self.duty)
        self.name = name
        return Notice(EventKind.SWITCHED, k, {"controller": name})

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        """Duty [boom, arm] in [-1, 1] of the active controller (see ``Controller.step``)."""
        self.duty = self.controller.step(measured_deg, reference_deg, dt)
        return self.duty
