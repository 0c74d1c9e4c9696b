"""Forward/inverse kinematics of the 2-link arm (lab.core.kinematics)."""

import math
import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lab.config import load_section
from lab.core.kinematics import (
    Singular,
    Unreachable,
    fk,
    ik,
    jacobian,
    joint_rates,
    reachable,
)
from lab.core.rig import RigParams
from lab.errors import LabError

LINKS = load_section("rig", RigParams).links
L1, L2 = LINKS.boom_length_m, LINKS.arm_length_m  # m, the default rig's (paper section 5)
R_MIN, R_MAX = abs(L1 - L2), L1 + L2


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_fk_known_poses() -> None:
    assert fk(0.0, 0.0, L1, L2) == pytest.approx((R_MAX, 0.0), abs=1e-15)
    assert fk(math.pi / 2, 0.0, L1, L2) == pytest.approx((0.0, R_MAX), abs=1e-15)
    assert fk(0.0, math.pi / 2, L1, L2) == pytest.approx((L1, L2), abs=1e-15)
    assert fk(0.0, math.pi / 2, l1=1.0, l2=2.0) == pytest.approx((1.0, 2.0), abs=1e-15)


@given(
    r=st.floats(R_MIN, R_MAX),
    a=st.floats(-math.pi, math.pi),
)
def test_fk_of_ik_is_the_point(r: float, a: float) -> None:
    x, y = r * math.cos(a), r * math.sin(a)
    q1, q2 = ik(x, y, L1, L2)
    assert 0.0 <= q2 <= math.pi
    assert fk(q1, q2, L1, L2) == pytest.approx((x, y), abs=1e-12)


@given(
    q1=st.floats(-math.pi, math.pi),
    q2=st.floats(1e-3, math.pi - 1e-3),
)
def test_ik_of_fk_is_the_angles_on_the_elbow_branch(q1: float, q2: float) -> None:
    p1, p2 = ik(*fk(q1, q2, L1, L2), L1, L2)
    assert _wrap(p1 - q1) == pytest.approx(0.0, abs=1e-9)
    assert p2 == pytest.approx(q2, abs=1e-9)


def test_ik_is_exact_on_the_workspace_edges() -> None:
    assert ik(R_MAX, 0.0, L1, L2) == (0.0, 0.0)
    assert ik(0.0, R_MAX, L1, L2) == pytest.approx((math.pi / 2, 0.0), abs=1e-15)
    assert ik(R_MIN, 0.0, L1, L2) == pytest.approx((0.0, math.pi), abs=1e-15)
    x, y = fk(0.3, 1e-7, L1, L2)  # almost stretched: the asin form of eq. 12 loses digits here
    assert fk(*ik(x, y, L1, L2), L1, L2) == pytest.approx((x, y), abs=1e-13)


def test_scalars_give_floats_and_arrays_give_arrays() -> None:
    assert all(isinstance(v, float) for v in ik(0.6, 0.4, L1, L2) + fk(0.2, 0.3, L1, L2))
    q1 = np.linspace(0.0, 1.0, 5)
    x, y = fk(q1, 0.5, L1, L2)  # broadcast with a scalar
    assert isinstance(x, np.ndarray) and x.shape == y.shape == (5,)
    p1, p2 = ik(x, y, L1, L2)
    np.testing.assert_allclose(p1, q1, atol=1e-12)
    np.testing.assert_allclose(p2, 0.5, atol=1e-12)
    grid = np.full((2, 3), 0.5)
    assert ik(grid, grid, L1, L2)[0].shape == (2, 3)


@pytest.mark.parametrize("x, y", [(1.0, 0.0), (0.0, -0.95), (0.1, 0.1), (0.0, 0.0)])
def test_unreachable_point_names_it_and_the_annulus(x: float, y: float) -> None:
    with pytest.raises(Unreachable) as info:
        ik(x, y, L1, L2)
    message = str(info.value)
    assert f"({x:.4f}, {y:.4f}) m" in message
    assert f"[{R_MIN:.4f}, {R_MAX:.4f}] m" in message
    assert isinstance(info.value, LabError) and isinstance(info.value, ValueError)
    assert str(pickle.loads(pickle.dumps(info.value))) == message


def test_unreachable_array_names_the_first_offending_index() -> None:
    x = np.array([0.6, 0.7, 1.2, 0.05])
    with pytest.raises(Unreachable, match=r"^ik at index 2: point \(x, y\) = \(1\.2000, 0\.1000\)"):
        ik(x, np.full(4, 0.1), L1, L2)
    with pytest.raises(Unreachable, match=r"^ik at index \(1, 0\):"):
        ik(np.array([[0.6, 0.6], [2.0, 0.6]]), 0.0, L1, L2)
    np.testing.assert_array_equal(reachable(x, 0.1, L1, L2), [True, True, False, False])


def test_jacobian_matches_finite_differences_of_fk() -> None:
    q1 = np.linspace(-1.0, 1.5, 7)
    q2 = np.linspace(0.2, 2.5, 7)
    h = 1e-6
    dq1 = np.array(fk(q1 + h, q2, L1, L2)) - np.array(fk(q1 - h, q2, L1, L2))
    dq2 = np.array(fk(q1, q2 + h, L1, L2)) - np.array(fk(q1, q2 - h, L1, L2))
    numeric = np.stack([dq1.T, dq2.T], axis=-1) / (2 * h)
    assert jacobian(q1, q2, L1, L2).shape == (7, 2, 2)
    np.testing.assert_allclose(jacobian(q1, q2, L1, L2), numeric, atol=1e-8)


def test_joint_rates_invert_the_jacobian() -> None:
    q1, q2 = np.array([0.1, 0.5, -0.3]), np.array([0.4, 1.2, 2.9])
    xd, yd = np.array([0.01, -0.02, 0.005]), np.array([0.03, 0.0, -0.01])
    q1d, q2d = joint_rates(q1, q2, xd, yd, L1, L2)
    tip = np.einsum("nij,nj->ni", jacobian(q1, q2, L1, L2), np.stack([q1d, q2d], axis=1))
    np.testing.assert_allclose(tip, np.stack([xd, yd], axis=1), atol=1e-15)


def test_joint_rates_refuse_a_singular_pose() -> None:
    with pytest.raises(Singular, match=r"^joint rates at index 1: arm angle 0\.0000 deg"):
        joint_rates(np.zeros(3), np.array([0.5, 0.0, math.pi]), 0.01, 0.0, L1, L2)
