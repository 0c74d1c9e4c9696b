"""A gain set's score on one trajectory: of the whole run, or bounded from below partway.

A run that is certainly worse than a bound need not run to its end: max |e|, RMS e and IAE of
a whole run, and its share of samples at |duty| = 1, are at least what the samples so far
give with the rest counted as 0. :class:`Scorer` runs span by span and gives that lower
bound after each span, and at the end what :func:`score` gives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lab.core import JOINTS, loop
from lab.core.control import Controller
from lab.core.metrics import JointMetrics, tracking
from lab.core.plant import Plant
from lab.core.rig import RigParams
from lab.core.trajectory import Trajectory
from lab.core.units import DEG_PER_RAD

SATURATED = 1.0 - 1e-9  # |duty| at or above this counts as saturated
SPAN_S = 1.0  # a run is tested against its bound after each span of this length, s


@dataclass(frozen=True, slots=True)
class Score:
    """One gain set on one trajectory: metrics per joint, share of samples at |duty| = 1
    per joint, and the RMS error (deg) over the run's last tenth per joint."""

    metrics: dict[str, JointMetrics]
    saturated: tuple[float, float]
    tail_rms_deg: tuple[float, float]

    @property
    def finite(self) -> bool:
        return all(math.isfinite(v) for m in self.metrics.values() for v in m.as_dict().values())


def score(
    rig: Plant | RigParams, controller: Controller, reference: Trajectory, dt: float
) -> Score:
    """Run ``controller`` on ``reference`` in process (on a simulated plant, unconfigured, or
    the excavator of a [rig] table) and score it."""
    return _whole(loop.simulate(rig, controller, reference, dt))


class Scorer:
    """A run scored span by span (``loop.Run``: the samples of one ``loop.simulate`` bit for
    bit): after each span the lower bound of its score so far, at its end its score."""

    def __init__(
        self, rig: RigParams, controller: Controller, reference: Trajectory, dt: float
    ) -> None:
        self._run = loop.Run(rig, controller, reference, dt)
        self._n, self._span = len(reference), max(1, round(SPAN_S / dt))
        self._tally = _Tally(self._n, dt)

    @property
    def share(self) -> float:
        """The share of the samples run so far (0..1)."""
        return self._run.done / self._n

    @property
    def finished(self) -> bool:
        return self._run.done >= self._n

    def advance(self) -> Score:
        """Run one more span; return the whole run's score if that was the last one, else the
        lower bound of it so far (the rest of the run without error or saturation, tail 0)."""
        run = self._run
        k0 = run.done
        run.advance(k0 + self._span)
        r, k1 = run.result, run.done
        self._tally.add(r.reference.angle[k0:k1] - r.measured[k0:k1], r.duty[k0:k1])
        return _whole(r) if self.finished else self._tally.bound()


def _whole(result: loop.SimResult) -> Score:
    e = result.error_deg
    tail = e[-max(1, len(e) // 10) :]
    sat = np.mean(np.abs(result.duty) >= SATURATED, axis=0)
    rms = np.sqrt(np.mean(tail * tail, axis=0))
    return Score(
        tracking(e, result.dt), (float(sat[0]), float(sat[1])), (float(rms[0]), float(rms[1]))
    )


class _Tally:
    """Running sums of a run per joint, each only growing: max |e|, the sums of e^2 and |e|
    (deg), and the samples at |duty| = 1."""

    def __init__(self, n: int, dt: float) -> None:
        self._n, self._dt = n, dt
        self._max = np.zeros(2)
        self._sq = np.zeros(2)
        self._abs = np.zeros(2)
        self._saturated = np.zeros(2)

    def add(self, error_rad: np.ndarray, duty: np.ndarray) -> None:
        e = np.abs(error_rad) * DEG_PER_RAD
        np.maximum(self._max, e.max(axis=0), out=self._max)
        self._sq += np.sum(e * e, axis=0)
        self._abs += np.sum(e, axis=0)
        self._saturated += np.sum(np.abs(duty) >= SATURATED, axis=0)

    def bound(self) -> Score:
        """The whole run's score if the samples not run had no error and no saturation."""
        metrics = {
            name: JointMetrics(
                max_abs_error_deg=float(self._max[j]),
                rms_error_deg=math.sqrt(self._sq[j] / self._n),
                iae_deg_s=float(self._abs[j]) * self._dt,
                p2p_error_deg=0.0,
            )
            for j, name in enumerate(JOINTS)
        }
        share = self._saturated / self._n
        return Score(metrics, (float(share[0]), float(share[1])), (0.0, 0.0))
