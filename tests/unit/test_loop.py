"""The closed loop: one sample at a time from Python equals the jitted batch loop, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from lab.core import rig
from lab.core.control import Controller, KernelController, Parameter, Term, kernel
from lab.core.loop import ControllerError, Run, simulate
from lab.core.units import DEG_PER_RAD
from lab.runplan import plan

BUILTINS = ["pid", "fpid", "fn"]


class Proportional(Controller):
    """Plain Python: duty = kp e, the error as its one term."""

    name = "proportional"
    parameters = (Parameter("kp_per_deg", "1/deg", 0.5, (0.0, 10.0)),)
    telemetry = (Term("e", "deg"),)

    def reset(self, duty0: np.ndarray) -> None:
        pass

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        self.terms[:, 0] = reference_deg - measured_deg
        return np.clip(self.params["kp_per_deg"] * self.terms[:, 0], -1.0, 1.0)


def _make(name: str, p) -> Controller:
    return Proportional() if name == "proportional" else p.controller.make()


@pytest.mark.parametrize("name", [*BUILTINS, "proportional"])
@pytest.mark.parametrize("model", ["full", "reduced"])
def test_stepwise_equals_batch(name: str, model: str) -> None:
    p = plan(name if name in BUILTINS else "pid", "circle", model, duration_s=0.5)
    batch = simulate(p.config.rig, _make(name, p), p.reference, p.dt)
    plant = rig.Rig(p.config.rig, tuple(p.reference.angle[0]))
    controller = _make(name, p)
    for k in range(len(p.reference)):
        counts = plant.counts()
        np.testing.assert_array_equal(counts, batch.counts[k])
        np.testing.assert_array_equal(plant.truth(), batch.truth[k])
        duty = controller.step(
            plant.angles() * DEG_PER_RAD, p.reference.angle[k] * DEG_PER_RAD, p.dt
        )
        np.testing.assert_array_equal(duty, batch.duty[k])
        np.testing.assert_array_equal(controller.terms, batch.telemetry[0].values[k])
        plant.step(duty, p.dt)


def test_rig_starts_at_rest_at_the_first_reference() -> None:
    p = plan("pid", "steps", "full", duration_s=0.01)
    r = simulate(p.config.rig, p.controller.make(), p.reference, p.dt)
    np.testing.assert_allclose(r.truth[0, 0:2], p.reference.angle[0])
    np.testing.assert_array_equal(r.truth[0, 2:4], 0.0)


@pytest.mark.parametrize("name", [*BUILTINS, "proportional"])
def test_a_run_in_spans_equals_one_call(name: str) -> None:
    p = plan(name if name in BUILTINS else "pid", "steps", "full", duration_s=0.5)
    whole = simulate(p.config.rig, _make(name, p), p.reference, p.dt)
    run = Run(p.config.rig, _make(name, p), p.reference, p.dt)
    for until in (1, 1, 137, 138, 400, 10**9):
        run.advance(until)
        assert run.done == min(until, len(p.reference))
    for field in ("counts", "measured", "duty", "truth"):
        np.testing.assert_array_equal(getattr(run.result, field), getattr(whole, field))
    np.testing.assert_array_equal(run.result.telemetry[0].values, whole.telemetry[0].values)


@kernel
def _overdriven(p, s, measured_deg, reference_deg, dt, duty, terms):
    """Duty 1.5 on both joints, then NaN from sample p[0] on (s counts the samples)."""
    s[0, 0] += 1.0
    for j in range(2):
        duty[j] = np.nan if s[0, 0] > p[0] else 1.5
        terms[j, 0] = s[0, 0]


class Overdriven(KernelController):
    name = "overdriven"
    parameters = (Parameter("nan_after", "", 50.0, (0.0, 1e9)),)
    telemetry = (Term("n"),)
    kernel = _overdriven
    state_size = 1

    def reset(self, duty0: np.ndarray) -> None:
        self.state[:] = 0.0


def test_a_kernel_s_duties_are_clipped_and_a_non_finite_one_stops_the_run() -> None:
    p = plan("pid", "steps", "reduced", duration_s=0.2)
    run = Run(p.config.rig, Overdriven(), p.reference, p.dt)
    with pytest.raises(ControllerError, match="overdriven failed at sample 50: returned"):
        run.advance(len(p.reference))
    assert run.done == 50
    np.testing.assert_array_equal(run.result.duty[:50], 1.0)
    clipped = Run(p.config.rig, Overdriven({"nan_after": 1e9}), p.reference, p.dt)
    clipped.advance(len(p.reference))
    np.testing.assert_array_equal(clipped.result.duty, 1.0)
