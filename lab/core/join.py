"""The controller's join of state and reference by sample index, without its bus and clock.

The trajectory daemon publishes references ahead of the rig; the controller keeps them by
sample index as they arrive (:meth:`ReferenceJoin.add`) and, on state k, takes reference k
(:meth:`ReferenceJoin.take`), dropping the older ones it no longer needs. Reference k is due
``timeout_s`` after state k arrived (:meth:`ReferenceJoin.due`, :meth:`ReferenceJoin.check`;
times are integer ns on a steady clock, passed in).
"""

from __future__ import annotations

import numpy as np

from lab.errors import LabError


class MissingReference(LabError):
    """The reference of a sample never arrived."""


class ReferenceJoin:
    """References by sample index, each taken by the state of the same sample."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._refs: dict[int, np.ndarray] = {}
        self._taken = -1  # the last sample taken: references at or before it are not needed
        self._k = -1
        self._deadline_ns = 0

    def __len__(self) -> int:
        """References held."""
        return len(self._refs)

    def add(self, sample: int, angle: tuple[float, float]) -> None:
        """Reference ``sample`` arrived: joint angles (rad); kept unless it is already past."""
        if sample > self._taken:
            self._refs[sample] = np.array(angle)

    def due(self, k: int, now_ns: int) -> None:
        """State ``k`` arrived at ``now_ns``: its reference is due within ``timeout_s``."""
        self._k = k
        self._deadline_ns = now_ns + int(self.timeout_s * 1e9)

    def take(self, k: int) -> np.ndarray | None:
        """Reference ``k`` (angles, rad) if it is here, and the older ones dropped; else None."""
        if k not in self._refs:
            return None
        if k - self._taken <= len(self._refs):  # the usual next sample: only the gap to drop
            for old in range(self._taken + 1, k):
                self._refs.pop(old, None)
        else:
            for old in [i for i in self._refs if i < k]:
                del self._refs[old]
        self._taken = max(self._taken, k)
        return self._refs.pop(k)

    def check(self, now_ns: int) -> None:
        """MissingReference if the reference of the awaited sample is overdue at ``now_ns``."""
        if now_ns > self._deadline_ns and self._k not in self._refs:
            raise MissingReference(f"no reference for sample {self._k} within {self.timeout_s:g} s")
