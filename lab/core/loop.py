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


def simulate(
    rig_params: rig.RigParams,
    controllers: ctl.ControllersConfig,
    kind: ctl.Kind,
    reference: Trajectory,
    dt: float,
) -> SimResult:
    """Run the whole reference in one process; the rig starts at rest at its first sample."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    n = len(reference)
    x = rig.initial_state(rig_params, (float(reference.angle[0, 0]), float(reference.angle[0, 1])))
    controller = ctl.make(kind, controllers)
    counts = np.zeros((n, 2), dtype=np.int64)
    measured = np.zeros((n, 2))
    duty = np.zeros((n, 2))
    terms = np.zeros((n, 2, ctl.NTERMS))
    truth = np.zeros((n, rig.NTRUTH))
    _run(
        x,
        rig.pack(rig_params),
        int(kind),
        controller.params,
        controller.state,
        np.ascontiguousarray(reference.angle, dtype=np.float64),
        dt,
        rig.soft_bounds(rig_params),
        counts,
        measured,
        duty,
        terms,
        truth,
    )
    return SimResult(dt, kind, reference, counts, measured, duty, terms, truth)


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
