"""The rig's parameters, encoder and PWM stage, and its truth and state interface."""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
import pytest

from lab import config
from lab.core import messages, rig
from lab.errors import ConfigError

BASE = config.load_section("rig", rig.RigParams)
DEG = math.pi / 180


def test_config_builds_from_default_toml() -> None:
    assert BASE.model in ("full", "reduced")
    assert BASE.encoder.counts_per_rev == 4000
    assert rig.pack(BASE).shape == (rig.NP,)
    assert rig.initial_state(BASE, (0.0, 0.0)).shape == (rig.NX,)
    assert BASE.links.boom_length_m == 0.61 and BASE.links.arm_mass_kg == 1.348  # paper


@pytest.mark.parametrize(
    ("table", "field", "value"),
    [
        ("mmp", "bore_m", 0.02),  # not wider than the rod
        ("mmp", "bulk_modulus_pa", 0.0),
        ("mmp", "seal_static_n", 50.0),  # below the Coulomb level
        ("mmp", "resistance_ohm", math.nan),
        ("links", "boom_mass_kg", -1.0),
        ("boom", "offset_deg", 180.0),
        ("arm", "retracted_length_m", 0.3),  # shorter than a - b
        ("reduced", "time_constant_s", 0.0),
        ("encoder", "counts_per_rev", 0),
        ("pwm", "duty_resolution", 0.6),
        ("pwm", "deadband_v", 12.0),
    ],
)
def test_out_of_range_parameters_are_refused(table: str, field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(getattr(BASE, table), **{field: value})


def test_rig_level_checks() -> None:
    with pytest.raises(ValueError, match="substep_s"):
        dataclasses.replace(BASE, substep_s=1e-3)
    with pytest.raises(ValueError, match="dead-volume chamber"):  # too stiff an oil for the substep
        dataclasses.replace(
            BASE, substep_s=1e-4, mmp=dataclasses.replace(BASE.mmp, bulk_modulus_pa=1.2e9)
        )
    with pytest.raises(ValueError, match="boom"):  # the stroke no longer fits the mount
        dataclasses.replace(BASE, boom=dataclasses.replace(BASE.boom, retracted_length_m=0.5))


def test_bad_config_table_gives_config_error() -> None:
    table = config.raw()["rig"]
    table["mmp"] = dict(table["mmp"], stroke_m=-0.3)
    with pytest.raises(ConfigError, match=r"rig\.mmp"):
        config.build(rig.RigParams, table, "rig")
    with pytest.raises(ConfigError, match="model"):
        config.build(rig.RigParams, dict(table, model="medium"), "rig")


@numba.njit
def _counts_and_angles(x: np.ndarray, p: np.ndarray, out: np.ndarray) -> tuple[float, float]:
    rig.counts(x, p, out)
    return rig.counts_to_angle(out[0], p), rig.counts_to_angle(out[1], p)


@pytest.mark.parametrize("model", ["full", "reduced"])
def test_encoder_quantises_to_0_09_deg(model: str) -> None:
    p = dataclasses.replace(BASE, model=model)
    q = rig.rad_per_count(p)
    assert q == pytest.approx(0.09 * DEG)
    x = rig.initial_state(p, (0.0, 0.0))
    out = np.zeros(2, dtype=np.int64)
    for angle, count in [
        (0.0, 0),
        (0.49 * q, 0),
        (0.51 * q, 1),
        (-0.51 * q, -1),
        (100.2 * q, 100),
        (-700.7 * q, -701),
    ]:
        x[rig.X_Q : rig.X_Q + 2] = angle, -angle
        a0, a1 = _counts_and_angles(x, rig.pack(p), out)
        assert list(out) == [count, -count]
        assert (a0, a1) == (count * q, -count * q)


def test_rig_angles_are_the_encoder_angles() -> None:
    r = rig.Rig(BASE, (12.34 * DEG, -5.67 * DEG))
    np.testing.assert_array_equal(r.angles(), r.counts() * rig.rad_per_count(BASE))
    assert np.all(
        np.abs(r.angles() - np.array([12.34, -5.67]) * DEG) <= rig.rad_per_count(BASE) / 2
    )


@pytest.mark.parametrize("model", ["full", "reduced"])
@pytest.mark.parametrize(
    ("duty", "volts"),
    [
        (0.0, 0.0),
        (0.04, 0.0),  # 0.48 V: inside the 0.5 V cut-off
        (-0.04, 0.0),
        (0.05, 0.6),  # the smallest duty through the deadband
        (0.123, 1.44),  # rounded to 1 %
        (-0.126, -1.56),
        (0.995, 12.0),
        (1.7, 12.0),  # clipped
        (-3.0, -12.0),
        (math.nan, 0.0),
    ],
)
def test_pwm_stage_clips_rounds_and_cuts_off(model: str, duty: float, volts: float) -> None:
    r = rig.Rig(dataclasses.replace(BASE, model=model), (0.0, 0.0))
    r.step((duty, 0.0), 1e-3)
    assert r.truth()[14] == pytest.approx(volts, abs=1e-12)
    assert r.truth()[15] == 0.0


def test_continuous_pwm_without_deadband() -> None:
    pwm = dataclasses.replace(BASE.pwm, duty_resolution=0.0, deadband_v=0.0)
    r = rig.Rig(dataclasses.replace(BASE, pwm=pwm), (0.0, 0.0))
    r.step((0.0123, -0.001), 1e-3)
    np.testing.assert_allclose(r.truth()[14:16], [0.1476, -0.012], rtol=1e-12)


def test_truth_of_the_reduced_model_has_no_hydraulics() -> None:
    r = rig.Rig(dataclasses.replace(BASE, model="reduced"), (0.3, 0.6))
    for _ in range(200):
        r.step((0.8, -0.8), 1e-3)
    t = r.truth()
    assert len(t) == rig.NTRUTH == 2 * len(messages.TRUTH_VALUES)
    assert np.all(t[6:14] == 0.0)
    assert t[2] > 0 > t[3] and t[4] > 0 and t[5] > 0
    np.testing.assert_array_equal(t[0:2], r.x[rig.X_Q : rig.X_Q + 2])


def test_truth_of_the_full_model_reports_the_hydraulics() -> None:
    r = rig.Rig(BASE, (0.3, 0.6))
    for _ in range(300):
        r.step((1.0, -1.0), 1e-3)
    t = r.truth()
    assert t[10] > 300 and t[11] < -300  # motor speeds, rad/s
    assert t[14] == 12.0 and t[15] == -12.0
    assert 0 < abs(t[12]) <= 30.0 and 0 < abs(t[13]) <= 30.0  # within the current limit
    assert t[6] > t[8]  # boom extending: the cap side drives


def test_non_positive_dt_is_refused() -> None:
    r = rig.Rig(BASE, (0.0, 0.0))
    with pytest.raises(ValueError, match="dt"):
        r.step((0.0, 0.0), 0.0)
