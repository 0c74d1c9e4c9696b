"""The closed loop: one sample, in the order every mode of lab follows.

Sample k, at sim time t = k T:
  1. the encoder reads the rig state x_k (counts, measured angles)  -> rig/state k
  2. the controller turns measured angles and reference k into duty k -> controller/command k
  3. the device zeroes duty k on a joint it drives past a soft limit (``limits.hold``)
  4. the rig holds that duty for T seconds: x_k -> x_{k+1}

On the simulated excavator (``lab.core.excavator``) ``lab sim`` runs all samples in one
jitted loop for a kernel controller (:func:`_loop`, the kernel called through a function
pointer) and in a Python loop over the same jitted steps of the rig for any other; on any
other simulated plant (``lab.core.plant``) a Python loop calls its ``read`` and ``write``.
The daemons run the same steps one sample at a time in separate processes, so a lockstep run
over zenoh gives the same samples bit for bit.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from lab.core import rig
from lab.core.control import KERNEL, Controller, KernelController, Term, checked_duty, compiled
from lab.core.excavator import Excavator
from lab.core.limits import hold
from lab.core.plant import Plant, failing
from lab.core.trajectory import Trajectory
from lab.core.units import DEG_PER_RAD
from lab.errors import LabError, one_line


class ControllerError(LabError):
    """A controller raised in the in-process loop; the run cannot go on."""

    exit_code = 1


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One controller's telemetry over a run: its terms on the samples it stepped."""

    controller: str  # its name
    terms: tuple[Term, ...]  # what values[:, :, i] is
    values: np.ndarray  # (n, 2, len(terms)); zero on the samples it did not step
    stepped: np.ndarray  # (n,) bool, the samples it stepped


@dataclass(frozen=True, slots=True)
class SimResult:
    """Every sample of a run: arrays of length n (samples) along axis 0, [boom, arm] last."""

    dt: float
    controller: str  # the name of the one the run started with
    telemetry: tuple[Telemetry, ...]  # of each controller that stepped, the first one's first
    reference: Trajectory
    counts: np.ndarray  # (n, 2) int64 encoder counts
    measured: np.ndarray  # (n, 2) rad, encoder angles
    duty: np.ndarray  # (n, 2) command, -1..1 (the rig holds it less the soft limits: truth)
    truth: np.ndarray | None  # (n, NTRUTH) ground truth before the step; None: the plant has none

    @property
    def error_deg(self) -> np.ndarray:
        """Reference minus encoder angle, degrees, shape (n, 2)."""
        return (self.reference.angle - self.measured) * DEG_PER_RAD


@numba.njit(cache=True)
def sense(
    x: np.ndarray,
    prig: np.ndarray,
    counts: np.ndarray,
    measured: np.ndarray,
    measured_deg: np.ndarray,
    truth: np.ndarray,
) -> None:
    """Steps 1 of a sample: the encoder's counts and angles (rad, and deg for the controller)
    and the truth of rig state ``x``."""
    rig.counts(x, prig, counts)
    for j in range(2):
        measured[j] = rig.counts_to_angle(counts[j], prig)
        measured_deg[j] = measured[j] * DEG_PER_RAD
    rig.truth(x, prig, truth)


@numba.njit(cache=True)
def actuate(
    x: np.ndarray,
    prig: np.ndarray,
    measured: np.ndarray,
    duty: np.ndarray,
    bounds: np.ndarray,
    applied: np.ndarray,
    dt: float,
) -> None:
    """Steps 3 and 4: the soft limits on ``duty``, then the rig holds it for dt (s)."""
    hold(measured, duty, bounds, applied)
    rig.step(x, applied, dt, prig)


@intrinsic
def _call_kernel(typingctx, address, p, s, measured_deg, reference_deg, dt, duty, terms):
    """Call the controller kernel at ``address`` (its numba entry point, :func:`_address`)."""
    sig = types.void(types.intp, *KERNEL.args)

    def codegen(context, builder, signature, args):
        fnty = context.call_conv.get_function_type(types.void, KERNEL.args).as_pointer()
        fn = builder.inttoptr(args[0], fnty)
        status, _ = context.call_conv.call_function(builder, fn, types.void, KERNEL.args, args[1:])
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return context.get_dummy_value()

    return sig, codegen


if numba.config.DISABLE_JIT:  # interpreted (bench/sim_speed.py's baseline): a plain call

    def _call_kernel(kernel, p, s, measured_deg, reference_deg, dt, duty, terms):
        kernel(p, s, measured_deg, reference_deg, dt, duty, terms)


def _loop_py(x, prig, address, pc, sc, ref_deg, dt, bounds, counts, measured, duty, terms, truth):
    applied, measured_deg = np.zeros(2), np.zeros(2)
    for k in range(ref_deg.shape[0]):
        sense(x, prig, counts[k], measured[k], measured_deg, truth[k])
        _call_kernel(address, pc, sc, measured_deg, ref_deg[k], dt, duty[k], terms[k])
        for j in range(2):
            if not np.isfinite(duty[k, j]):
                return k  # the rig does not take it
            duty[k, j] = min(max(duty[k, j], -1.0), 1.0)
        actuate(x, prig, measured[k], duty[k], bounds, applied, dt)
    return -1


_F1, _F2, _F3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]


@functools.cache
def _loop() -> Any:
    """The jitted loop of a kernel controller (compiled, or loaded from the cache, on first use):
    the samples of a span, until the first whose duty is not finite (its index; -1: none)."""
    signature = types.int64(
        _F1,
        _F1,
        types.intp,
        _F1,
        _F2,
        _F2,
        types.float64,
        _F2,
        types.int64[:, ::1],
        _F2,
        _F2,
        _F3,
        _F2,
    )
    return numba.njit(signature, cache=True)(_loop_py)


@functools.cache
def _address(kernel: Any) -> int:
    """The entry point of a compiled controller kernel, which the loop calls directly (passing
    the kernel itself would cost numba's slow argument typing, ~0.1 ms a call)."""
    if numba.config.DISABLE_JIT:
        return kernel  # what the interpreted _call_kernel takes
    result = compiled(kernel).get_compile_result(KERNEL)
    return int(result.library.get_pointer_to_function(result.fndesc.llvm_func_name))


class Run:
    """A run advanced span by span: the rig and controller state carry over, so any split
    into spans gives the samples of one :func:`simulate` call bit for bit; between two spans
    another controller may take over (:meth:`switch`)."""

    def __init__(
        self,
        plant: Plant | rig.RigParams,
        controller: Controller,
        reference: Trajectory,
        dt: float,
    ) -> None:
        """``plant`` (unconfigured; a [rig] table: the simulated excavator) configured and
        active at the reference's first sample, nothing run yet; ``controller`` as it is (a
        fresh one is reset to output zero). ValueError for a plant that is not simulated."""
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        plant = Excavator(plant) if isinstance(plant, rig.RigParams) else plant
        if not plant.simulated:
            raise ValueError(f"plant {plant.name} is not simulated: its time does not wait")
        n = len(reference)
        q0 = (float(reference.angle[0, 0]), float(reference.angle[0, 1]))
        with failing(plant):
            plant.configure(q0, dt)
            plant.activate()
        self._plant = plant
        self._excavator = isinstance(plant, Excavator)
        if self._excavator:  # its kernels, called from the loop directly
            self._x, self._prig = plant.sim.x, plant.sim.p
        self._ref_deg = np.ascontiguousarray(reference.angle * DEG_PER_RAD, dtype=np.float64)
        self._bounds = plant.limits()
        self._telemetry: dict[str, Telemetry] = {}
        self.done = 0  # samples run so far
        self._dt, self._first, self._reference = dt, controller.name, reference
        self._counts = np.zeros((n, 2), dtype=np.int64)
        self._measured, self._duty = np.zeros((n, 2)), np.zeros((n, 2))
        self._truth = np.zeros((n, rig.NTRUTH)) if plant.has_truth else None
        self.switch(controller)

    @property
    def result(self) -> SimResult:
        """The samples, filled up to ``done``."""
        return SimResult(
            self._dt,
            self._first,
            tuple(self._telemetry.values()),
            self._reference,
            self._counts,
            self._measured,
            self._duty,
            self._truth,
        )

    def switch(self, controller: Controller) -> None:
        """Step ``controller`` (as it is: reset it first for a bumpless switch) from sample
        ``done`` on."""
        self.controller = controller
        if controller.name not in self._telemetry:
            n, nt = len(self._ref_deg), len(controller.telemetry)
            self._telemetry[controller.name] = Telemetry(
                controller.name,
                controller.telemetry,
                np.zeros((n, 2, nt)),
                np.zeros(n, dtype=bool),
            )

    def advance(self, until: int) -> None:
        """Run the samples from ``done`` up to ``until`` (at most the reference's length).

        ControllerError if the controller raises or returns anything but two finite duties
        (they are clipped to [-1, 1])."""
        k0, k1 = self.done, min(until, len(self._ref_deg))
        c, dt, tel = self.controller, self._dt, self._telemetry[self.controller.name]
        counts, measured, duty, truth = self._counts, self._measured, self._duty, self._truth
        tel.stepped[k0:k1] = True
        if not self._excavator:
            self._advance_plant(k0, k1)
        elif isinstance(c, KernelController):
            try:
                bad = _loop()(
                    self._x,
                    self._prig,
                    _address(type(c).kernel),
                    c.p,
                    c.state,
                    self._ref_deg[k0:k1],
                    dt,
                    self._bounds,
                    counts[k0:k1],
                    measured[k0:k1],
                    duty[k0:k1],
                    tel.values[k0:k1],
                    truth[k0:k1],
                )
            except Exception as exc:  # a kernel that raises (numba's ZeroDivisionError...)
                raise _failed(c, k0, one_line(exc)) from None
            if bad >= 0:
                self.done = k0 + bad
                raise _failed(c, k0 + bad, f"returned {duty[k0 + bad]!r}, not two finite duties")
        else:
            applied, measured_deg = np.zeros(2), np.zeros(2)
            for k in range(k0, k1):
                sense(self._x, self._prig, counts[k], measured[k], measured_deg, truth[k])
                duty[k] = _stepped(c, k, measured_deg.copy(), self._ref_deg[k], dt)
                tel.values[k] = c.terms
                actuate(self._x, self._prig, measured[k], duty[k], self._bounds, applied, dt)
        self.done = max(k0, k1)

    def _advance_plant(self, k0: int, k1: int) -> None:
        """:meth:`advance` on a plant other than the excavator: its read and write a sample."""
        c, dt, plant = self.controller, self._dt, self._plant
        tel = self._telemetry[c.name]
        applied = np.zeros(2)
        for k in range(k0, k1):
            with failing(plant):
                self._counts[k], self._measured[k] = plant.read()
                if self._truth is not None:
                    self._truth[k] = plant.truth()
            measured_deg = self._measured[k] * DEG_PER_RAD
            self._duty[k] = _stepped(c, k, measured_deg, self._ref_deg[k], dt)
            tel.values[k] = c.terms
            hold(self._measured[k], self._duty[k], self._bounds, applied)
            with failing(plant):
                plant.write(applied, dt)
            self.done = k + 1


def _stepped(
    c: Controller, k: int, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float
) -> np.ndarray:
    """Sample ``k``'s duty from a controller's Python step, checked; ControllerError, one
    line, if it raises or returns anything but two finite duties (clipped to [-1, 1])."""
    try:
        returned = c.step(measured_deg, reference_deg, dt)
    except Exception as exc:  # the controller's own failure, in one line
        raise _failed(c, k, one_line(exc)) from None
    try:
        return checked_duty(returned)
    except ValueError as exc:
        raise _failed(c, k, str(exc)) from None


def _failed(c: Controller, k: int, why: str) -> ControllerError:
    return ControllerError(
        f"controller {c.name} failed at sample {k}: {why} (lab up runs on with [run] fallback)"
    )


def simulate(
    plant: Plant | rig.RigParams, controller: Controller, reference: Trajectory, dt: float
) -> SimResult:
    """Run the whole reference in one process; the plant starts at its first sample (``Run``)."""
    run = Run(plant, controller, reference, dt)
    run.advance(len(reference))
    return run.result


def warm_up(rig_params: rig.RigParams, controller: Controller) -> None:
    """Compile (or load from numba's cache) the loop of ``controller`` on zero samples, so a
    timed run excludes it."""
    if isinstance(controller, KernelController):
        _loop()
        return
    x = rig.initial_state(rig_params, (0.0, 0.0))
    prig, z = rig.pack(rig_params), np.zeros(2)
    sense(x, prig, np.zeros(2, np.int64), z, np.zeros(2), np.zeros(rig.NTRUTH))
    actuate(x, prig, z, z, rig.soft_bounds(rig_params), np.zeros(2), 1e-3)
