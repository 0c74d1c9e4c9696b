"""A controller that fails hands the run over to the fallback, and the run goes on.

A step that raises, or returns duties that are not two finite numbers, fails at once: the
fallback gives that sample's duty. A step over its budget (``budget_s``, measured by the
daemon and passed in: this module keeps no clock) on ``overruns`` samples in a row fails
after the last of them: the fallback steps from the next sample. The fallback is ``hold``
(the last good duty, held), ``zero`` (0 on both joints) or any controller of the run, reset
to the last good duty (bumpless); a ``fallback`` event names the controller, the sample and
the reason. Duties a controller returns outside [-1, 1] are clipped to it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from lab.core.control import Controller, checked_duty
from lab.core.messages import EventKind, Notice
from lab.core.switch import Switchable
from lab.errors import one_line


class Hold(Controller):
    """The fallback ``hold``: the duty it was reset to, on every sample."""

    name = "hold"

    def reset(self, duty0: np.ndarray) -> None:
        self.duty = np.clip(np.asarray(duty0, dtype=np.float64), -1.0, 1.0)

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        return self.duty.copy()


class Zero(Hold):
    """The fallback ``zero``: no duty on either joint."""

    name = "zero"

    def reset(self, duty0: np.ndarray) -> None:
        self.duty = np.zeros(2)


FALLBACKS: Mapping[str, type[Controller]] = {"hold": Hold, "zero": Zero}
"""The fallbacks that are not controllers of the run, by name."""


class Guarded:
    """The controller of a run stepped with its failures caught (see the module docstring)."""

    def __init__(
        self,
        active: Switchable,
        fallback: str,
        budget_s: float = math.inf,
        overruns: int = 1,
    ) -> None:
        """``fallback``: hold, zero or a controller ``active`` may switch to."""
        if fallback not in FALLBACKS and fallback not in active.classes:
            choices = ", ".join([*FALLBACKS, *active.classes])
            raise ValueError(f"fallback {fallback!r} is not one of {choices}")
        self.active, self.fallback = active, fallback
        self.budget_s, self.overruns = budget_s, overruns
        self._late = 0  # overruns in a row
        self.failed: str | None = None  # the controller that failed, once one has

    def step(
        self, k: int, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float
    ) -> tuple[np.ndarray, Notice | None]:
        """The duty of sample ``k`` and a ``fallback`` event if the controller failed on it."""
        active = self.active
        try:
            returned = active.controller.step(measured_deg, reference_deg, dt)
        except Exception as exc:  # a controller's failure is the run's to survive
            reason = f"raised {one_line(exc)}"
        else:
            try:
                active.duty = checked_duty(returned)
                return active.duty, None
            except ValueError as exc:
                reason = str(exc)
        notice = self._fall(k, reason)
        active.duty = np.asarray(active.controller.step(measured_deg, reference_deg, dt), float)
        return active.duty, notice

    def timed(self, k: int, spent_s: float) -> Notice | None:
        """After sample ``k``'s step took ``spent_s``: a ``fallback`` event if that made
        ``overruns`` overruns in a row (the fallback steps from sample k + 1)."""
        self._late = self._late + 1 if spent_s > self.budget_s else 0
        if self._late < self.overruns or self.active.name in FALLBACKS:
            return None
        ms = 1e3 * self.budget_s
        return self._fall(k, f"overran its {ms:g} ms step budget {self._late} samples in a row")

    def _fall(self, k: int, reason: str) -> Notice:
        active, name = self.active, self.active.name
        self.failed, self._late = name, 0
        kind = FALLBACKS.get(self.fallback)
        active.controller = kind() if kind is not None else active.make(self.fallback)
        active.controller.reset(active.duty)
        active.name = self.fallback
        detail = {"controller": name, "reason": reason, "fallback": self.fallback}
        return Notice(EventKind.FALLBACK, k, detail)
