"""Controllers: limits, anti-windup, bumpless start, and step tracking on the simulated rig."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lab import config
from lab.core import controllers as ctl
from lab.core.controllers import Kind

CFG = config.load_section("controllers", ctl.ControllersConfig)
DT = 1e-3
DEG = np.pi / 180


@pytest.fixture(params=list(Kind), ids=lambda k: k.name.lower())
def kind(request: pytest.FixtureRequest) -> Kind:
    return request.param


def test_zero_error_gives_zero_output(kind: Kind) -> None:
    c = ctl.make(kind, CFG)
    for _ in range(100):
        duty = c.step(np.array([0.1, 0.2]), np.array([0.1, 0.2]), DT)
    assert np.all(duty == 0.0)


def test_output_sign_follows_error(kind: Kind) -> None:
    c = ctl.make(kind, CFG)
    for _ in range(2):  # the first step after a reset holds the start output
        duty = c.step(np.zeros(2), np.array([1 * DEG, -1 * DEG]), DT)
    assert duty[0] > 0 > duty[1]


def test_output_stays_within_limits(kind: Kind) -> None:
    c = ctl.make(kind, CFG)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        duty = c.step(rng.normal(0, 0.5, 2), rng.normal(0, 0.5, 2), DT)
        assert np.all(np.abs(duty) <= 1.0)


def _samples_to_reverse(kind: Kind, saturated_s: float) -> int:
    c = ctl.make(kind, CFG)
    for _ in range(int(saturated_s / DT)):
        duty = c.step(np.zeros(2), np.full(2, 20 * DEG), DT)
    np.testing.assert_allclose(duty, 1.0)
    for k in range(5000):
        if np.all(c.step(np.zeros(2), np.full(2, -5 * DEG), DT) < 0):
            return k + 1
    raise AssertionError("the output never reversed")


def test_anti_windup(kind: Kind) -> None:
    """Saturating for 10 s winds nothing up: the output reverses as fast as after 3 s."""
    short, long = _samples_to_reverse(kind, 3.0), _samples_to_reverse(kind, 10.0)
    assert long <= short + 1
    assert short < 1000


@pytest.mark.parametrize("start", [-0.4, 0.0, 0.7])
def test_reset_starts_from_the_given_output(kind: Kind, start: float) -> None:
    """The first step after reset(duty0) outputs duty0: a runtime switch is bumpless."""
    c = ctl.make(kind, CFG)
    for _ in range(300):
        c.step(np.zeros(2), np.array([3 * DEG, -2 * DEG]), DT)
    c.reset(np.array([start, -start]))
    duty = c.step(np.array([0.01, 0.02]), np.array([0.0, 0.03]), DT)
    # PID adds its integral increment Kp T/Ti e of the first sample: under 1e-3 of full scale.
    tol = 1e-3 if kind is Kind.PID else 1e-12
    np.testing.assert_allclose(duty, [start, -start], atol=tol)


def test_terms_describe_the_output(kind: Kind) -> None:
    c = ctl.make(kind, CFG)
    for _ in range(2):
        duty = c.step(np.zeros(2), np.array([0.5 * DEG, 0.2 * DEG]), DT)
    terms = c.terms
    np.testing.assert_allclose(terms[:, ctl.T_ERR], [0.5 * DEG, 0.2 * DEG])
    np.testing.assert_allclose(terms[:, ctl.T_VOLT], duty * CFG.u_max_v)
    parts = terms[:, ctl.T_P] + terms[:, ctl.T_I] + terms[:, ctl.T_D]
    np.testing.assert_allclose(parts, terms[:, ctl.T_VOLT], atol=1e-12)


def test_fn_weights_learn_and_stay_bounded() -> None:
    c = ctl.make(Kind.FN, CFG)
    w0 = np.array(CFG.fn.w0)
    for _ in range(3000):
        c.step(np.zeros(2), np.array([1.5 * DEG, -1.5 * DEG]), DT)
    w = c.terms[:, ctl.T_W : ctl.T_W + 3]
    assert not np.allclose(w, w0)
    assert np.all((w >= CFG.fn.w_min) & (w <= CFG.fn.w_max))


def test_fn_literal_form_is_selectable() -> None:
    cfg = dataclasses.replace(CFG, fn=dataclasses.replace(CFG.fn, form="literal"))
    rec, lit = ctl.make(Kind.FN, CFG), ctl.make(Kind.FN, cfg)
    ref = np.array([1 * DEG, 1 * DEG])
    for _ in range(200):
        a, b = rec.step(np.zeros(2), ref, DT), lit.step(np.zeros(2), ref, DT)
    assert not np.allclose(a, b)
    dw = lit.terms[0, ctl.T_W : ctl.T_W + 3] - np.array(CFG.fn.w0)
    np.testing.assert_allclose(dw, dw[0])  # the literal reading moves all three weights alike
    assert dw[0] != 0


def test_dt_must_be_positive(kind: Kind) -> None:
    with pytest.raises(ValueError, match="dt must be > 0"):
        ctl.make(kind, CFG).step(np.zeros(2), np.zeros(2), 0.0)


@pytest.mark.parametrize(
    ("section", "field", "value", "message"),
    [
        ("pid", "kp_v_per_deg", 0.0, "kp_v_per_deg must be finite and non-zero"),
        ("fpid", "alpha", -1.0, "alpha must be > 0"),
        ("fn", "w_max", -1.0, "w_min"),
    ],
)
def test_gain_range_checks(section: str, field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(getattr(CFG, section), **{field: value})
