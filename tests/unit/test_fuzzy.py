"""Fuzzy block (paper section 4.1): agreement with scikit-fuzzy and behavioural properties."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
import skfuzzy
from hypothesis import given
from hypothesis import strategies as st
from skfuzzy import control as skctrl

from lab.core.fuzzy import (
    CENTRES,
    HALF_WIDTH,
    OUTPUT_BOUND,
    PL,
    RULE_TABLE,
    SET_NAMES,
    infer,
    memberships,
)

# scikit-fuzzy 0.5 calls np.maximum(a, b, out) positionally, which numpy 2 deprecates.
pytestmark = pytest.mark.filterwarnings(
    "ignore:Passing more than 2 positional arguments to np.maximum:DeprecationWarning"
)

# Centres j/3 and the midpoints between them lie on this grid, so skfuzzy's sampled
# sets are the exact triangles.
N_UNIVERSE = 1201
N_POINTS = 400
SK_TOLERANCE = 0.02  # 1 % of the output range [-1, 1]

unit = st.floats(-1.0, 1.0)
wide = st.floats(-3.0, 3.0)


def set_params(k: int) -> list[float]:
    """trimf corners of set k on [-1, 1]; the outer sets are shoulders."""
    c = CENTRES[k]
    return [c - HALF_WIDTH if k > 0 else -1.0, c, c + HALF_WIDTH if k < PL else 1.0]


def output_set(i: int, j: int) -> int:
    """Output set of the rule (e is set i, de is set j), read from Table 2."""
    return int(RULE_TABLE[PL - j, i])


@pytest.fixture(scope="module")
def universe() -> np.ndarray:
    return np.linspace(-1.0, 1.0, N_UNIVERSE)


@pytest.fixture(scope="module")
def skfuzzy_system(universe: np.ndarray) -> skctrl.ControlSystem:
    """The same 7 sets and 49 rules in skfuzzy.control (Mamdani min/max, centroid)."""
    e = skctrl.Antecedent(universe, "e")
    de = skctrl.Antecedent(universe, "de")
    u = skctrl.Consequent(universe, "u", defuzzify_method="centroid")
    for var in (e, de, u):
        for k, name in enumerate(SET_NAMES):
            var[name] = skfuzzy.trimf(universe, set_params(k))
    rules = [
        skctrl.Rule(e[SET_NAMES[i]] & de[SET_NAMES[j]], u[SET_NAMES[output_set(i, j)]])
        for i in range(7)
        for j in range(7)
    ]
    return skctrl.ControlSystem(rules)


def skfuzzy_infer(system: skctrl.ControlSystem, e: np.ndarray, de: np.ndarray) -> np.ndarray:
    """skfuzzy outputs at many points in one array-mode compute."""
    sim = skctrl.ControlSystemSimulation(system, cache=False)
    sim.input["e"] = e
    sim.input["de"] = de
    sim.compute()
    return np.asarray(sim.output["u"])


def test_rule_table_is_saturated_sum() -> None:
    assert RULE_TABLE.shape == (7, 7)
    assert RULE_TABLE.dtype.kind == "i"
    for i in range(7):
        for j in range(7):
            assert output_set(i, j) - 3 == min(max((i - 3) + (j - 3), -3), 3)


def test_memberships_match_skfuzzy_trimf(universe: np.ndarray) -> None:
    ours = np.array([memberships(x) for x in universe])
    theirs = np.stack([skfuzzy.trimf(universe, set_params(k)) for k in range(7)], axis=1)
    np.testing.assert_allclose(ours, theirs, atol=1e-12)
    np.testing.assert_allclose(ours.sum(axis=1), 1.0, atol=1e-12)


def test_memberships_outside_universe_are_shoulders() -> None:
    assert memberships(-1.7)[0] == 1.0 and memberships(-1.7).sum() == 1.0
    assert memberships(2.5)[PL] == 1.0 and memberships(2.5).sum() == 1.0


def test_agrees_with_skfuzzy(skfuzzy_system: skctrl.ControlSystem) -> None:
    points = np.random.default_rng(20240611).uniform(-1.0, 1.0, size=(N_POINTS, 2))
    theirs = skfuzzy_infer(skfuzzy_system, points[:, 0], points[:, 1])
    ours = np.array([infer(e, de) for e, de in points])
    assert np.max(np.abs(ours - theirs)) <= SK_TOLERANCE


def test_centroid_is_exact() -> None:
    """Against a plain Mamdani on a 60001-point grid (trapezoid error ~1e-9)."""
    grid = np.linspace(-1.0, 1.0, 60001)
    sets = np.stack([skfuzzy.trimf(grid, set_params(k)) for k in range(7)])
    for e, de in np.random.default_rng(7).uniform(-1.0, 1.0, size=(40, 2)):
        ge = [skfuzzy.interp_membership(grid, sets[k], e) for k in range(7)]
        gd = [skfuzzy.interp_membership(grid, sets[k], de) for k in range(7)]
        levels = np.zeros(7)
        for i in range(7):
            for j in range(7):
                o = output_set(i, j)
                levels[o] = max(levels[o], min(ge[i], gd[j]))
        aggregate = np.max(np.minimum(levels[:, None], sets), axis=0)
        reference = np.trapezoid(grid * aggregate, grid) / np.trapezoid(aggregate, grid)
        assert infer(e, de) == pytest.approx(reference, abs=1e-7)


def test_origin_is_zero() -> None:
    assert infer(0.0, 0.0) == 0.0


def test_corners_are_outer_centroids() -> None:
    assert infer(1.0, 1.0) == pytest.approx(OUTPUT_BOUND, abs=1e-15)
    assert infer(-1.0, -1.0) == pytest.approx(-OUTPUT_BOUND, abs=1e-15)


@given(wide, wide)
def test_odd_symmetry(e: float, de: float) -> None:
    assert infer(-e, -de) == -infer(e, de)


@given(wide, wide)
def test_symmetric_in_e_and_de(e: float, de: float) -> None:
    assert infer(de, e) == infer(e, de)


@given(wide, wide)
def test_bounded_by_outer_centroids(e: float, de: float) -> None:
    assert abs(infer(e, de)) <= OUTPUT_BOUND + 1e-15


@given(unit, unit, st.floats(-1.0 / 6.0, 1.0 / 6.0))
def test_monotone_in_e_near_zero_rate(e1: float, e2: float, de: float) -> None:
    lo, hi = min(e1, e2), max(e1, e2)
    assert infer(hi, de) >= infer(lo, de) - 1e-12  # allowance for rounding only


def test_not_monotone_where_rules_saturate(skfuzzy_system: skctrl.ControlSystem) -> None:
    """For de = PL every rule with e >= ZR gives PL, but the cut level dips between the
    e sets, so max-min Mamdani dips too; skfuzzy shows the same (monotone only for
    |de| <= 1/6)."""
    e = np.array([0.0, 1.0 / 6.0, 1.0 / 3.0])
    ours = np.array([infer(x, 1.0) for x in e])
    np.testing.assert_allclose(ours, skfuzzy_infer(skfuzzy_system, e, np.ones(3)), atol=1e-6)
    assert ours[1] < ours[0] - 0.01 and ours[2] > ours[1] + 0.01


@given(st.floats(allow_nan=False), st.floats(allow_nan=False))
def test_clips_inputs(e: float, de: float) -> None:
    assert infer(e, de) == infer(min(max(e, -1.0), 1.0), min(max(de, -1.0), 1.0))


def test_nan_in_nan_out() -> None:
    assert math.isnan(infer(math.nan, 0.2)) and math.isnan(infer(0.2, math.nan))


@numba.njit
def _infer_jitted(e: np.ndarray, de: np.ndarray) -> np.ndarray:
    out = np.empty(e.size)
    for k in range(e.size):
        out[k] = infer(e[k], de[k])
    return out


def test_same_bits_from_jitted_code() -> None:
    e, de = np.random.default_rng(3).uniform(-1.2, 1.2, size=(2, 200))
    from_python = np.array([infer(a, b) for a, b in zip(e, de)])
    np.testing.assert_array_equal(_infer_jitted(e, de), from_python)
