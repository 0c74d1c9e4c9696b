"""The simulated rig's behaviour: holding, speeds, end stops, sign convention (both models)."""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
import pytest

from lab import config
from lab.core import mmp, rig

BASE = config.load_section("rig", rig.RigParams)
DT = 1e-3
DEG = math.pi / 180
MODELS = ("full", "reduced")
MID = (20 * DEG, 25 * DEG)  # near the largest lever arm of both joints


def params(model: str) -> rig.RigParams:
    return dataclasses.replace(BASE, model=model)


@numba.njit
def _run(x: np.ndarray, duties: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """One 1 ms step per row of duties, truth after each into out (kernels called jitted)."""
    for k in range(duties.shape[0]):
        rig.step(x, duties[k], 1e-3, p)
        rig.truth(x, p, out[k])


def simulate(
    model: str, q0: tuple[float, float], duty: tuple[float, float], seconds: float
) -> np.ndarray:
    """Truth after each 1 ms step, shape (n, NTRUTH)."""
    p = params(model)
    x = rig.initial_state(p, q0)
    duties = np.tile(np.array(duty, dtype=np.float64), (round(seconds / DT), 1))
    out = np.zeros((len(duties), rig.NTRUTH))
    _run(x, duties, rig.pack(p), out)
    return out


def mean_rate_deg_s(model: str, duty: float) -> np.ndarray:
    """Mean joint rates (deg/s) of both joints at constant duty, from 0.3 s (spun up) to 1.3 s."""
    out = simulate(model, MID, (duty, duty), 1.3)  # out[k]: after step k + 1
    return (out[-1, 0:2] - out[299, 0:2]) / DEG / 1.0  # over the last 1000 steps


@pytest.mark.parametrize("q0_deg", [(0, 0), (20, 60), (45, 60), (-15, -20), (70, 85)])
def test_full_model_holds_at_rest(q0_deg: tuple[float, float]) -> None:
    """Zero duty for 3 s: no jump at the start, creep within docs/MODEL.md section 1's 0.05 mm/s."""
    q0 = (q0_deg[0] * DEG, q0_deg[1] * DEG)
    start = rig.Rig(params("full"), q0).truth()
    out = simulate("full", q0, (0.0, 0.0), 3.0)
    stroke = out[:, 4:6] - start[4:6]
    assert np.abs(stroke[:50]).max() < 5e-6  # m, first 50 ms
    assert np.abs(stroke).max() < 0.05e-3 * 3.0  # m
    assert np.abs(out[:, 0:2] - start[0:2]).max() < 0.09 * DEG  # within one encoder count


def test_reduced_model_holds_at_rest() -> None:
    out = simulate("reduced", MID, (0.0, 0.0), 1.0)
    np.testing.assert_allclose(out[:, 0:2], np.tile(MID, (len(out), 1)), atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_full_duty_speeds_match_model_md(model: str) -> None:
    """docs/MODEL.md section 1: 6.6-7.5 deg/s extending, 10-11 deg/s retracting
    (load-dependent, so 5 % / 15 %)."""
    extend, retract = mean_rate_deg_s(model, 1.0), -mean_rate_deg_s(model, -1.0)
    assert np.all((extend >= 6.6 * 0.95) & (extend <= 7.5 * 1.05)), extend
    assert np.all((retract >= 10.0 * 0.85) & (retract <= 11.0 * 1.15)), retract


@pytest.mark.parametrize("duty", [1.0, -1.0])
def test_reduced_and_full_agree_on_speeds(duty: float) -> None:
    full, reduced = mean_rate_deg_s("full", duty), mean_rate_deg_s("reduced", duty)
    np.testing.assert_allclose(full, reduced, rtol=0.12)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize(("q0_deg", "duty"), [((60, 80), 1.0), ((-10, -15), -1.0)])
def test_end_stops_stop_the_joint_inside_the_stroke(
    model: str, q0_deg: tuple[float, float], duty: float
) -> None:
    out = simulate(model, (q0_deg[0] * DEG, q0_deg[1] * DEG), (duty, duty), 4.0)
    stroke = BASE.mmp.stroke_m
    assert out[:, 4:6].min() > -1e-3 and out[:, 4:6].max() < stroke + 1e-3
    limits = np.array(rig.joint_limits(BASE))
    end = limits[:, 1] if duty > 0 else limits[:, 0]
    np.testing.assert_allclose(out[-1, 0:2], end, atol=0.5 * DEG)  # resting on the stop
    assert np.abs(out[-500:, 2:4]).max() < 0.01 * DEG


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("duty", [0.5, -0.5])
def test_positive_duty_extends_and_raises_the_joint(model: str, joint: int, duty: float) -> None:
    d = [0.0, 0.0]
    d[joint] = duty
    start = rig.Rig(params(model), MID).truth()
    end = simulate(model, MID, (d[0], d[1]), 0.5)[-1]
    assert np.sign(end[4 + joint] - start[4 + joint]) == np.sign(duty)  # stroke
    assert np.sign(end[joint] - start[joint]) == np.sign(duty)  # angle
    assert abs(end[1 - joint] - start[1 - joint]) < 0.09 * DEG  # the other joint stays


def test_full_model_starts_holding_gravity_on_the_cap_side() -> None:
    t = rig.Rig(params("full"), (0.0, 0.0)).truth()
    assert t[6] > 0.05e6 and t[8] == 0.0  # boom: PA holds, PB at tank
    assert np.all(t[2:4] == 0.0) and np.all(t[10:16] == 0.0)


def test_initial_state_outside_the_stroke_is_refused() -> None:
    with pytest.raises(ValueError, match="outside the stroke"):
        rig.initial_state(BASE, (80 * DEG, 0.0))


def test_joint_limits_are_model_md_end_stop_ranges() -> None:
    np.testing.assert_allclose(
        np.degrees(rig.joint_limits(BASE)), [[-19.5, 77.7], [-24.1, 88.8]], atol=0.1
    )


@pytest.mark.parametrize("model", MODELS)
def test_runs_are_bit_identical(model: str) -> None:
    """Same inputs, same outputs: two runs stepped from Python, and one jitted loop."""
    duties = np.random.default_rng(7).uniform(-1, 1, (300, 2))
    runs = []
    for _ in range(2):
        r = rig.Rig(params(model), MID)
        rows = []
        for d in duties:
            r.step(d, DT)
            rows.append(r.truth())
        runs.append(np.array(rows))
    p = params(model)
    jitted = np.zeros((len(duties), rig.NTRUTH))
    _run(rig.initial_state(p, MID), duties, rig.pack(p), jitted)
    assert np.array_equal(runs[0], runs[1])
    assert np.array_equal(runs[0], jitted)


def test_output_off_zeroes_the_pwm_stage_and_moves_nothing() -> None:
    """What the device leaves behind when it stops, however it stops."""
    plant = rig.Rig(BASE, MID)
    plant.step((0.5, -0.5), DT)
    np.testing.assert_array_equal(plant.truth()[14:16], [6.0, -6.0])
    before = plant.x.copy()
    plant.output_off()
    np.testing.assert_array_equal(plant.truth()[14:16], [0.0, 0.0])
    changed = np.flatnonzero(plant.x != before)
    np.testing.assert_array_equal(changed, [rig.X_V, rig.X_V + 1])


@pytest.mark.parametrize(
    ("yf", "g"),
    [
        ((0.0, 0.0), (80.0, 80.0)),  # both stuck
        ((3e-4, -1e-4), (80.0, 95.0)),  # both inside the tanh band
        ((2e-3, 5e-5), (80.0, 80.0)),  # one at the band's edge
        ((1e-1, 1e-6), (80.0, 80.0)),  # one sliding clear, one stuck
    ],
)
def test_the_implicit_seal_friction_solves_its_equation_from_a_cold_or_a_warm_start(
    yf: tuple[float, float], g: tuple[float, float]
) -> None:
    """The friction Newton starts from the previous substep's root when it has one: from
    there or from nothing, it finds the root of A (y - yf) + g tanh(y / v_eps) + sv y = 0."""
    p, base = rig.pack(BASE), rig.OFF_MMP
    eps, sv = p[base + mmp.M_VEPS], p[base + mmp.M_SV]
    a11, a12, a22 = 4e6, 1e6, 2e6  # N s/m: a mass matrix in piston coordinates over a substep
    cold = np.full(2, np.nan)
    forces = mmp.implicit_seal_friction(p, base, a11, a12, a22, *yf, *g, cold)
    y = cold.copy()
    warm = 1.5 * y + eps  # a start away from the root, as the previous substep's may be
    again = mmp.implicit_seal_friction(p, base, a11, a12, a22, *yf, *g, warm)
    np.testing.assert_allclose(again, forces, rtol=0, atol=1e-6)
    np.testing.assert_allclose(warm, y, rtol=0, atol=1e-9 * eps)
    residual = (
        a11 * (y[0] - yf[0]) + a12 * (y[1] - yf[1]) + g[0] * math.tanh(y[0] / eps) + sv * y[0],
        a12 * (y[0] - yf[0]) + a22 * (y[1] - yf[1]) + g[1] * math.tanh(y[1] / eps) + sv * y[1],
    )
    np.testing.assert_allclose(residual, 0.0, rtol=0, atol=1e-6 * max(g))
    for j in range(2):
        assert forces[j] == pytest.approx(g[j] * math.tanh(y[j] / eps) + sv * y[j], abs=1e-9)
