"""Soft limits in the loop of `lab sim` (the device applies the same kernel): a wrong-signed
gain, a reference at the margin and full duty into each limit stop the joints at their soft
limits, never at the end stops; the limits come from [rig.limits], checked once."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numba
import numpy as np
import pytest

from lab import config
from lab.core import rig
from lab.core.limits import hold
from lab.core.loop import SimResult, simulate
from lab.core.pid import Pid
from lab.errors import ConfigError
from lab.runplan import plan

DEG = math.pi / 180
COAST = 1.5 * DEG  # how far a joint runs on past a soft limit once its duty is zeroed, at most
MODELS = ("full", "reduced")


def end_stops(params: rig.RigParams) -> np.ndarray:
    return np.array(rig.joint_limits(params))


def held(r: SimResult, params: rig.RigParams) -> np.ndarray:
    """(n - 1, 2): where the rig got 0 V for a duty that would have driven it."""
    p = rig.pack(params)
    asked = np.vectorize(lambda d: rig.pwm_voltage(p, rig.OFF_SENS, d))(r.duty[:-1])
    return (asked != 0.0) & (r.truth[1:, 14:16] == 0.0)


def assert_within_the_soft_limits(r: SimResult, params: rig.RigParams) -> None:
    """No joint past a soft limit by more than COAST, none on an end stop."""
    q, bounds, stops = r.truth[:, 0:2], rig.soft_bounds(params), end_stops(params)
    assert np.all(q >= bounds[:, 0] - COAST) and np.all(q <= bounds[:, 1] + COAST)
    assert np.all(q > stops[:, 0] + 0.5 * DEG) and np.all(q < stops[:, 1] - 0.5 * DEG)


@pytest.mark.parametrize("model", MODELS)
def test_a_wrong_signed_gain_stops_at_the_soft_limits(model: str) -> None:
    p = plan("pid", "circle", model, duration_s=6.0)
    r = simulate(p.config.rig, Pid({"kp_v_per_deg": -1.0}), p.reference, p.dt)
    assert_within_the_soft_limits(r, p.config.rig)
    bounds = rig.soft_bounds(p.config.rig)
    end = r.truth[-1, 0:2]  # away from the circle: the boom down, the arm up, onto the limits
    assert bounds[0, 0] - COAST <= end[0] <= bounds[0, 0]
    assert bounds[1, 1] <= end[1] <= bounds[1, 1] + COAST
    np.testing.assert_array_equal(r.truth[-1, 14:16], 0.0)  # held there, at 0 V
    assert held(r, p.config.rig).any(axis=0).all()


def margin_reference(tmp_path: Path, side: str) -> Path:
    """A 10 deg step of both joints onto the margin inside their upper or lower soft limits."""
    bounds = np.degrees(rig.soft_bounds(config.load().rig))
    margin = config.load().trajectory.limit_margin_deg
    target = bounds[:, 1] - margin if side == "upper" else bounds[:, 0] + margin
    start = target - 10.0 if side == "upper" else target + 10.0
    rows = [(0.0, *start), (0.5, *target), (12.0, *target)]
    path = tmp_path / f"{side}.csv"
    path.write_text("t,boom_deg,arm_deg\n" + "".join(f"{t},{b},{a}\n" for t, b, a in rows))
    return path


@pytest.mark.parametrize("side", ["upper", "lower"])
@pytest.mark.parametrize("kind", ["pid", "fpid", "fn"])
def test_a_reference_at_the_margin_is_tracked_within_the_soft_limits(
    tmp_path: Path, side: str, kind: str
) -> None:
    p = plan(kind, str(margin_reference(tmp_path, side)))
    r = simulate(p.config.rig, p.controller.make(), p.reference, p.dt)
    assert_within_the_soft_limits(r, p.config.rig)
    assert np.abs(r.error_deg[-1]).max() < 0.5  # settled onto the reference, limits or not
    if kind == "pid":  # it overshoots a step by more than the margin: the limits hold it
        assert held(r, p.config.rig).any(axis=0).all()


@numba.njit
def _full_duty(x: np.ndarray, p: np.ndarray, duty: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """The true angles of 4 s of constant ``duty`` through the soft limits (as the loop does)."""
    out, counts = np.zeros((4000, 2)), np.zeros(2, np.int64)
    measured, applied = np.zeros(2), np.zeros(2)
    for k in range(4000):
        rig.counts(x, p, counts)
        for j in range(2):
            measured[j] = rig.counts_to_angle(counts[j], p)
        hold(measured, duty, bounds, applied)
        rig.step(x, applied, 1e-3, p)
        out[k] = x[0:2]
    return out


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("duty", [1.0, -1.0])
def test_full_duty_into_the_soft_limits_never_reaches_the_end_stops(
    model: str, duty: float
) -> None:
    """The most any controller can ask: 12 V from 10 deg inside a soft limit, on both joints."""
    params = dataclasses.replace(config.load().rig, model=model)
    bounds = rig.soft_bounds(params)
    start = bounds[:, 1] - 10 * DEG if duty > 0 else bounds[:, 0] + 10 * DEG
    x = rig.initial_state(params, (float(start[0]), float(start[1])))
    q = _full_duty(x, rig.pack(params), np.full(2, duty), bounds)
    side = 1 if duty > 0 else 0
    limit, stop = bounds[:, side], end_stops(params)[:, side]
    overshoot = (q - limit) * np.sign(duty)
    assert overshoot[-1].min() >= 0  # it got there
    assert overshoot.max() <= COAST < ((stop - limit) * np.sign(duty)).min() - 0.5 * DEG


def test_soft_bounds_are_the_narrower_of_the_angle_and_stroke_ranges() -> None:
    base = config.load().rig
    wide = dataclasses.replace(base.limits, boom_deg=(-30.0, 100.0), arm_deg=(-30.0, 100.0))
    params = dataclasses.replace(base, limits=wide)
    lo, hi = wide.stroke_m
    expected = [[m.angle_at_stroke(lo), m.angle_at_stroke(hi)] for m in (base.boom, base.arm)]
    np.testing.assert_array_equal(rig.soft_bounds(params), expected)
    narrow = dataclasses.replace(base.limits, boom_deg=(10.0, 20.0))
    np.testing.assert_allclose(
        rig.soft_bounds(dataclasses.replace(base, limits=narrow))[0],
        [
            10 * DEG,
            20 * DEG,
        ],
    )


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            "stroke_m = [-0.001, 0.29]",
            r"limits\.stroke_m .* must lie within the stroke \[0, 0\.3\]",
        ),
        ("stroke_m = [0.01, 0.31]", r"must lie within the stroke"),
        ("boom_deg = [76.0, 80.0]", r"the boom's soft angle and stroke ranges do not meet"),
        ("arm_deg = [10.0, 5.0]", r"arm_deg must be finite \(min, max\) with min < max"),
        ("arm_deg = [10.0]", r"rig\.limits\.arm_deg: expected 2 values"),
    ],
)
def test_bad_soft_limits_are_one_config_error(tmp_path: Path, table: str, message: str) -> None:
    path = tmp_path / "limits.toml"
    path.write_text(f"[rig.limits]\n{table}\n")
    with pytest.raises(ConfigError, match=message):
        config.load(path)
