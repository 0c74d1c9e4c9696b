"""The closed loop: one sample, in the order every mode of lab follows.

Sample k, at sim time t = k T:
  1. the encoder reads the rig state x_k (counts, measured angles)  -> rig/state k
  2. the controller turns measured angles and reference k into duty k -> controller/command k
  3. the device zeroes duty k on a joint it drives past a soft limit (``limits.hold``)
  4. the rig holds that duty for T seconds: x_k -> x_{k+1}

``lab sim`` runs all samples in one jitted loop (:func:`simulate`); the daemons run the same
kernels one sample at a time in separate processes, so a lockstep run over zenoh gives the
same samples bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from lab.core import controllers as ctl
from lab.core import rig
from lab.core.limits import hold
from lab.core.trajectory import Trajectory
from lab.core.units import DEG_PER_RAD


@dataclass(frozen=True, slots=True)
class SimResult:
    """Every sample of a run: arrays of length n (samples) along axis 0, [boom, arm] last."""

    dt: float
    kind: ctl.Kind
    reference: Trajectory
    counts: np.ndarray  # (n, 2) int64 encoder counts
    measured: np.ndarray  # (n, 2) rad, encoder angles
    duty: np.ndarray  # (n, 2) command, -1..1 (the rig holds it less the soft limits: truth)
    terms: np.ndarray  # (n, 2, NTERMS) controller telemetry
    truth: np.ndarray  # (n, NTRUTH) simulator ground truth before the step

    @property
    def error_deg(self) -> np.ndarray:
        """Reference minus encoder angle, degrees, shape (n, 2)."""
        return (self.reference.angle - self.measured) * DEG_PER_RAD


@numba.njit(cache=True)
def _run(
    x: np.ndarray,
    prig: np.ndarray,
    kind: int,
    pc: np.ndarray,
    sc: np.ndarray,
    ref: np.ndarray,
    dt: float,
    bounds: np.ndarray,
    counts: np.ndarray,
    measured: np.ndarray,
    duty: np.ndarray,
    terms: np.ndarray,
    truth: np.ndarray,
) -> None:
    applied = np.zeros(2)
    for k in range(ref.shape[0]):
        rig.counts(x, prig, counts[k])
        for j in range(2):
            measured[k, j] = rig.counts_to_angle(counts[k, j], prig)
        rig.truth(x, prig, truth[k])
        ctl.step_kernel(kind, pc, sc, measured[k], ref[k], dt, duty[k], terms[k])
        hold(measured[k], duty[k], bounds, applied)
        rig.step(x, applied, dt, prig)


class Run:
    """A run advanced span by span: the rig and controller state carry over, so any split
    into spans gives the samples of one :func:`simulate` call bit for bit."""

    def __init__(
        self,
        rig_params: rig.RigParams,
        controllers: ctl.ControllersConfig,
        kind: ctl.Kind,
        reference: Trajectory,
        dt: float,
    ) -> None:
        """The rig at rest at the reference's first sample, nothing run yet."""
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        n = len(reference)
        q0 = (float(reference.angle[0, 0]), float(reference.angle[0, 1]))
        self._x = rig.initial_state(rig_params, q0)
        self._prig = rig.pack(rig_params)
        self._controller = ctl.make(kind, controllers)
        self._ref = np.ascontiguousarray(reference.angle, dtype=np.float64)
        self._bounds = rig.soft_bounds(rig_params)
        self.done = 0  # samples run so far
        self.result = SimResult(  # filled up to ``done``
            dt,
            kind,
            reference,
            np.zeros((n, 2), dtype=np.int64),
            np.zeros((n, 2)),
            np.zeros((n, 2)),
            np.zeros((n, 2, ctl.NTERMS)),
            np.zeros((n, rig.NTRUTH)),
        )

    def advance(self, until: int) -> None:
        """Run the samples from ``done`` up to ``until`` (at most the reference's length)."""
        k0, k1 = self.done, min(until, len(self._ref))
        r = self.result
        _run(
            self._x,
            self._prig,
            int(r.kind),
            self._controller.params,
            self._controller.state,
            self._ref[k0:k1],
            r.dt,
            self._bounds,
            r.counts[k0:k1],
            r.measured[k0:k1],
            r.duty[k0:k1],
            r.terms[k0:k1],
            r.truth[k0:k1],
        )
        self.done = max(k0, k1)


def simulate(
    rig_params: rig.RigParams,
    controllers: ctl.ControllersConfig,
    kind: ctl.Kind,
    reference: Trajectory,
    dt: float,
) -> SimResult:
    """Run the whole reference in one process; the rig starts at rest at its first sample."""
    run = Run(rig_params, controllers, kind, reference, dt)
    run.advance(len(reference))
    return run.result


def warm_up(rig_params: rig.RigParams, controllers: ctl.ControllersConfig) -> None:
    """Compile (or load from numba's cache) the loop on zero samples, so a timed run excludes it."""
    controller = ctl.make(ctl.Kind.PID, controllers)
    _run(
        rig.initial_state(rig_params, (0.0, 0.0)),
        rig.pack(rig_params),
        0,
        controller.params,
        controller.state,
        np.zeros((0, 2)),
        1e-3,
        rig.soft_bounds(rig_params),
        np.zeros((0, 2), dtype=np.int64),
        np.zeros((0, 2)),
        np.zeros((0, 2)),
        np.zeros((0, 2, ctl.NTERMS)),
        np.zeros((0, rig.NTRUTH)),
    )
