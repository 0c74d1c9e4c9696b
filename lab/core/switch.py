"""The controller that runs, switchable and settable while the loop goes.

Switch requests (``lab switch``) and parameter sets (``lab set``, ``lab params load``) queue
up as they come; between two samples the newest switch takes effect (:meth:`Switchable.apply`:
a fresh controller of that name starts from the last duty, ``reset(duty)``, bumpless), then
every set waiting (:meth:`Switchable.apply_sets`: all values at that one sample, the state
kept). A request that names no controller of the run, or a value its controller refuses, is
refused when it comes, and changes nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from lab.core.control import Controller, Value, configure
from lab.core.messages import EventKind, Notice

ACTIVE = ""
"""The name a set gives for "the controller that runs now"."""


class Switchable:
    """The active controller of a run, the values of every controller it may switch to, and
    the requests waiting for the next sample."""

    def __init__(
        self,
        classes: Mapping[str, type[Controller]],
        name: str,
        values: Mapping[str, Mapping[str, Value]] | None = None,
    ) -> None:
        """``classes``: every controller the run may use, by name; ``values``: their
        parameters (checked; a controller without any takes its defaults)."""
        self.classes = classes
        self.values = {n: dict(configure(c, (values or {}).get(n, {}))) for n, c in classes.items()}
        self.name = name
        self.controller = self.make(name)
        self.duty = np.zeros(2)  # the last step's output
        self._pending: list[str] = []
        self._sets: dict[str, dict[str, Value]] = {}  # controller: the values it will take

    def make(self, name: str) -> Controller:
        """A fresh controller ``name`` with the run's values for it."""
        return self.classes[name](self.values[name])

    def request(self, name: object) -> Notice | None:
        """Queue a switch to controller ``name``; a ``switch_refused`` event if the run has
        none of that name."""
        if not isinstance(name, str) or name not in self.classes:
            known = ", ".join(self.classes)
            error = f"unknown controller {name!r} (known: {known})"
            return Notice(EventKind.SWITCH_REFUSED, 0, {"error": error})
        self._pending.append(name)
        return None

    def request_set(self, tables: object) -> Notice | None:
        """Queue ``tables`` ({controller or ACTIVE: {parameter: value}}) for the next sample;
        a ``set_refused`` event naming the first problem if any table cannot be taken."""
        if not isinstance(tables, Mapping) or not tables:
            return _refused("a set needs a table of values per controller")
        merged = dict(self._sets)
        for key, table in tables.items():
            name = self.name if key == ACTIVE else key
            if name not in self.classes:
                return _refused(f"unknown controller {name!r} (known: {', '.join(self.classes)})")
            if not isinstance(table, Mapping) or not table:
                return _refused(f"{name}: expected a table of values")
            before = merged.get(name, self.values[name])
            try:
                merged[name] = configure(self.classes[name], {**before, **table})
            except ValueError as exc:
                return _refused(f"{name}.{exc}")
        self._sets = merged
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
        self.controller = self.make(name)
        self.controller.reset(self.duty)
        self.name = name
        return Notice(EventKind.SWITCHED, k, {"controller": name})

    def apply_sets(self, k: int) -> Notice | None:
        """Before sample ``k``: take every set waiting, all at once; a ``params`` event with
        each changed value, old and new, by controller (None if nothing was waiting)."""
        if not self._sets:
            return None
        changed: dict[str, dict[str, Any]] = {}
        for name, values in self._sets.items():
            old = self.values[name]
            changed[name] = {p: {"old": old[p], "new": v} for p, v in values.items() if old[p] != v}
            self.values[name] = dict(values)
            if name == self.name:
                self.controller.set(values)
        self._sets = {}
        return Notice(EventKind.PARAMS, k, {"changed": changed})

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        """Duty [boom, arm] in [-1, 1] of the active controller (see ``Controller.step``)."""
        self.duty = self.controller.step(measured_deg, reference_deg, dt)
        return self.duty


def _refused(error: str) -> Notice:
    return Notice(EventKind.SET_REFUSED, 0, {"error": error})
