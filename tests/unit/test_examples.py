"""The example controllers under examples/controllers, through the loop as any user's: each
tracks the circle, and the numba one's compiled loop equals its steps one at a time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lab.core.loop import simulate
from lab.core.units import DEG_PER_RAD
from lab.plugins import resolve
from lab.runplan import plan

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "controllers"
SPECS = {
    "sliding_mode": f"{EXAMPLES / 'sliding_mode.py'}:SlidingMode",
    "pi_feedforward": f"{EXAMPLES / 'pi_feedforward.py'}:PiFeedforward",
}


@pytest.mark.parametrize("name", SPECS)
def test_an_example_tracks_the_circle(name: str) -> None:
    p = plan(SPECS[name], "circle", "reduced", 10.0)
    assert p.controller.name == name
    r = simulate(p.config.rig, p.controller.make(), p.reference, p.dt)
    assert np.abs(r.error_deg).max() < 1.0
    assert np.all(np.abs(r.duty) <= 1.0) and r.telemetry[0].values.shape[2] == len(
        p.controller.found.cls.telemetry
    )


def test_the_numba_example_is_a_kernel_that_equals_its_steps() -> None:
    found = resolve(SPECS["pi_feedforward"])
    assert "numba" in type(found.cls.kernel).__module__
    p = plan(SPECS["pi_feedforward"], "steps", "reduced", 1.0)
    batch = simulate(p.config.rig, p.controller.make(), p.reference, p.dt)
    c = p.controller.make()
    for k in range(len(p.reference)):
        duty = c.step(batch.measured[k] * DEG_PER_RAD, p.reference.angle[k] * DEG_PER_RAD, p.dt)
        np.testing.assert_array_equal(duty, batch.duty[k])
        np.testing.assert_array_equal(c.terms, batch.telemetry[0].values[k])


@pytest.mark.parametrize("name", SPECS)
def test_an_example_starts_from_the_duty_it_is_reset_to(name: str) -> None:
    c = resolve(SPECS[name]).cls()
    for _ in range(200):
        c.step(np.zeros(2), np.array([2.0, -1.0]), 1e-3)
    c.reset(np.array([0.3, -0.2]))
    duty = c.step(np.zeros(2), np.array([2.0, -1.0]), 1e-3)
    if name == "pi_feedforward":  # bumpless by construction
        np.testing.assert_allclose(duty, [0.3, -0.2], atol=1e-12)
    else:  # a sliding mode has no integral to start from: it outputs its law
        assert np.all(np.abs(duty) <= 1.0)
