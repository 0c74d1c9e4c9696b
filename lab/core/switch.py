"""The controller that runs, switchable while the loop goes.

Switch requests (``lab switch``) queue up as they come (:meth:`Switchable.request`); between
two samples (:meth:`Switchable.apply`) the newest one takes effect: a fresh controller of
that kind starts from the last duty (``reset(duty)``, bumpless). A request that names no
controller is refused.
"""

from __future__ import annotations

import numpy as np

from lab.core import controllers as ctl
from lab.core.messages import EventKind, Notice


class Switchable:
    """The active controller of a run and the switch requests waiting for the next sample."""

    def __init__(self, kind: ctl.Kind, cfg: ctl.ControllersConfig) -> None:
        self.cfg = cfg
        self.controller = ctl.make(kind, cfg)
        self.duty = np.zeros(2)  # the last step's output
        self._pending: list[ctl.Kind] = []

    def request(self, name: object) -> Notice | None:
        """Queue a switch to controller ``name`` (pid, fpid, fn; any case); a
        ``switch_refused`` event if it names none."""
        key = str(name).upper()
        if key not in ctl.Kind.__members__:
            return Notice(EventKind.SWITCH_REFUSED, 0, {"error": f"unknown controller {name!r}"})
        self._pending.append(ctl.Kind[key])
        return None

    def apply(self, k: int) -> Notice | None:
        """Before sample ``k``: switch to the newest request, if it changes the controller;
        a ``switched`` event if it did."""
        if not self._pending:
            return None
        kind = self._pending[-1]
        self._pending.clear()
        if kind == self.controller.kind:
            return None
        self.controller = ctl.make(kind, self.cfg)
        self.controller.reset(self.duty)
        return Notice(EventKind.SWITCHED, k, {"controller": kind.name.lower()})

    def step(self, measured: np.ndarray, reference: np.ndarray, dt: float) -> np.ndarray:
        """Duty [boom, arm] in [-1, 1] of the active controller (see ``Controller.step``)."""
        self.duty = self.controller.step(measured, reference, dt)
        return self.duty
