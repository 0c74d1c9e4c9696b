"""The paper's result, reproduced in simulation with the default gains and the full model."""

from __future__ import annotations

import numpy as np
import pytest

from lab.core.loop import SimResult, simulate
from lab.runplan import plan

PAPER_FN_MAX_DEG = 0.6


def _run(trajectory: str) -> dict[str, SimResult]:
    p = plan("pid", trajectory)
    return {
        c: simulate(p.config.rig, p.controllers[c].make(), p.reference, p.dt)
        for c in ("pid", "fpid", "fn")
    }


@pytest.fixture(scope="module")
def circle() -> dict[str, SimResult]:
    return _run("circle")


@pytest.fixture(scope="module")
def steps() -> dict[str, SimResult]:
    return _run("steps")


def test_circle_ranks_pid_fpid_fn_on_both_joints(circle: dict[str, SimResult]) -> None:
    worst = {k: np.max(np.abs(r.error_deg), axis=0) for k, r in circle.items()}
    assert np.all(worst["pid"] > worst["fpid"])
    assert np.all(worst["fpid"] > worst["fn"])
    assert np.all(worst["fn"] <= PAPER_FN_MAX_DEG)


def _overshoot_deg(r: SimResult) -> np.ndarray:
    """Largest excursion past the target after any step, per joint, degrees."""
    ref, meas = r.reference.angle, r.measured
    starts = np.flatnonzero(np.any(np.diff(ref, axis=0) != 0, axis=1)) + 1
    ends = np.append(starts[1:], len(ref))
    worst = np.zeros(2)
    for a, b in zip(starts, ends):
        direction = np.sign(ref[a] - ref[a - 1])
        worst = np.maximum(worst, np.max(direction * (meas[a:b] - ref[a]), axis=0))
    return np.degrees(worst)


def test_steps_fuzzy_controllers_overshoot_less_than_pid(steps: dict[str, SimResult]) -> None:
    over = {k: _overshoot_deg(r) for k, r in steps.items()}
    assert np.all(over["fpid"] < over["pid"])
    assert np.all(over["fn"] < over["pid"])


def test_steps_all_controllers_settle(steps: dict[str, SimResult]) -> None:
    """By the end of each 15 s hold every controller is within 0.2 deg (about two counts)."""
    for r in steps.values():
        ref, err = r.reference.angle, np.abs(r.error_deg)
        starts = np.flatnonzero(np.any(np.diff(ref, axis=0) != 0, axis=1)) + 1
        for end in np.append(starts, len(ref)):
            assert np.all(err[end - 500 : end] < 0.2)
