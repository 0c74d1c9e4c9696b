"""The closed loop: one sample at a time from Python equals the jitted batch loop, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from lab.core import controllers as ctl
from lab.core import rig
from lab.core.loop import Run, simulate
from lab.runplan import plan


@pytest.mark.parametrize("kind", list(ctl.Kind), ids=lambda k: k.name.lower())
@pytest.mark.parametrize("model", ["full", "reduced"])
def test_stepwise_equals_batch(kind: ctl.Kind, model: str) -> None:
    p = plan(kind.name.lower(), "circle", model, duration_s=0.5)
    batch = simulate(p.config.rig, p.config.controllers, kind, p.reference, p.dt)
    plant = rig.Rig(p.config.rig, tuple(p.reference.angle[0]))
    controller = ctl.make(kind, p.config.controllers)
    for k in range(len(p.reference)):
        counts = plant.counts()
        np.testing.assert_array_equal(counts, batch.counts[k])
        np.testing.assert_array_equal(plant.truth(), batch.truth[k])
        duty = controller.step(plant.angles(), p.reference.angle[k], p.dt)
        np.testing.assert_array_equal(duty, batch.duty[k])
        np.testing.assert_array_equal(controller.terms, batch.terms[k])
        plant.step(duty, p.dt)


def test_rig_starts_at_rest_at_the_first_reference() -> None:
    p = plan("pid", "steps", "full", duration_s=0.01)
    r = simulate(p.config.rig, p.config.controllers, ctl.Kind.PID, p.reference, p.dt)
    np.testing.assert_allclose(r.truth[0, 0:2], p.reference.angle[0])
    np.testing.assert_array_equal(r.truth[0, 2:4], 0.0)


@pytest.mark.parametrize("kind", list(ctl.Kind), ids=lambda k: k.name.lower())
def test_a_run_in_spans_equals_one_call(kind: ctl.Kind) -> None:
    p = plan(kind.name.lower(), "steps", "full", duration_s=0.5)
    whole = simulate(p.config.rig, p.config.controllers, kind, p.reference, p.dt)
    run = Run(p.config.rig, p.config.controllers, kind, p.reference, p.dt)
    for until in (1, 1, 137, 138, 400, 10**9):
        run.advance(until)
        assert run.done == min(until, len(p.reference))
    for field in ("counts", "measured", "duty", "terms", "truth"):
        np.testing.assert_array_equal(getattr(run.result, field), getattr(whole, field))
