"""Planar kinematics of the 2-link boom/arm (paper eqs 1-12), in radians and metres.

Joint angles: q1 is the boom angle from the horizontal x axis, q2 the arm angle relative to
the boom; (x, y) is the arm tip in the boom-pivot frame (x forward, y up). Every function
takes floats or numpy arrays (broadcast together) and returns floats for floats, arrays
for arrays. The link lengths l1 (boom) and l2 (arm), m, are arguments: their values are the
configuration's (``[rig.links]``).

Inverse kinematics is written with atan2 (docs/MODEL.md section 5), equivalent to the paper's
eqs 6-12 but exact near the workspace edge, where the printed asin/atan forms lose accuracy
or the quadrant:

    c2 = (x^2 + y^2 - l1^2 - l2^2) / (2 l1 l2)                       (eq. 6)
    q2 = atan2(+sqrt(1 - c2^2), c2)       elbow branch, 0 <= q2 <= pi  (eqs 7-9)
    q1 = atan2(y, x) - atan2(l2 sin q2, l1 + l2 cos q2)                (eqs 10-12)

The reachable set is the annulus |l1 - l2| <= sqrt(x^2 + y^2) <= l1 + l2.
"""

from __future__ import annotations

from typing import Any, overload

import numpy as np
import numpy.typing as npt

from lab.errors import LabError

_EDGE_TOL = 1e-12
"""|cos q2| may exceed 1 by this much: rounding of points on the annulus edge."""
_SINGULAR_SIN = 1e-6
"""|sin q2| at or below which the Jacobian counts as singular: points within _EDGE_TOL of
the annulus edge have |sin q2| up to sqrt(2 _EDGE_TOL) = 1.4e-6."""

Array = npt.NDArray[np.float64]


class Unreachable(LabError, ValueError):
    """A point outside the reachable annulus [|l1 - l2|, l1 + l2] of the arm tip."""

    def __init__(self, where: str, x: float, y: float, l1: float, l2: float) -> None:
        self.where, self.x, self.y, self.l1, self.l2 = where, x, y, l1, l2
        super().__init__(
            f"{where}: point (x, y) = ({x:.4f}, {y:.4f}) m is unreachable: its distance "
            f"{np.hypot(x, y):.4f} m from the boom pivot is outside the reachable annulus "
            f"[{abs(l1 - l2):.4f}, {l1 + l2:.4f}] m"
        )

    def __reduce__(self) -> tuple[Any, ...]:
        return type(self), (self.where, self.x, self.y, self.l1, self.l2)


class Singular(LabError, ValueError):
    """Joint rates asked for where the Jacobian is singular (arm stretched or folded)."""

    def __init__(self, where: str, q2: float) -> None:
        self.where, self.q2 = where, q2
        super().__init__(
            f"{where}: arm angle {np.degrees(q2):.4f} deg is a kinematic singularity "
            "(arm stretched or folded): joint rates are unbounded there"
        )

    def __reduce__(self) -> tuple[Any, ...]:
        return type(self), (self.where, self.q2)


def _cos_q2(x: Any, y: Any, l1: float, l2: float) -> Any:
    return (np.square(x) + np.square(y) - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)


def reachable(x: Any, y: Any, l1: float, l2: float) -> npt.NDArray[np.bool_]:
    """Boolean mask of the points (m) inside the reachable annulus, edge included."""
    return np.asarray(np.abs(_cos_q2(x, y, l1, l2)) <= 1.0 + _EDGE_TOL)


def first_unreachable(x: Any, y: Any, l1: float, l2: float) -> tuple[int, ...] | None:
    """Index (a tuple, C order; empty for scalars) of the first point outside the annulus."""
    return _first(~reachable(x, y, l1, l2))


def first_singular(q2: Any) -> tuple[int, ...] | None:
    """Index (as first_unreachable) of the first arm angle (rad) where |sin q2| <= 1e-6."""
    return _first(np.abs(np.sin(q2)) <= _SINGULAR_SIN)


def _first(mask: Any) -> tuple[int, ...] | None:
    mask = np.asarray(mask)
    if not mask.any():
        return None
    return tuple(int(i) for i in np.unravel_index(int(np.argmax(mask)), mask.shape))


def _where(name: str, index: tuple[int, ...]) -> str:
    return name if not index else f"{name} at index {index[0] if len(index) == 1 else index}"


@overload
def fk(q1: float, q2: float, l1: float, l2: float) -> tuple[float, float]: ...
@overload
def fk(q1: Array, q2: Array | float, l1: float, l2: float) -> tuple[Array, Array]: ...
@overload
def fk(q1: float, q2: Array, l1: float, l2: float) -> tuple[Array, Array]: ...
def fk(q1: Any, q2: Any, l1: float, l2: float) -> tuple[Any, Any]:
    """Arm-tip position (x, y) in m of the joint angles q1, q2 in rad (paper eq. 5)."""
    q12 = np.add(q1, q2)
    return l1 * np.cos(q1) + l2 * np.cos(q12), l1 * np.sin(q1) + l2 * np.sin(q12)


@overload
def ik(x: float, y: float, l1: float, l2: float) -> tuple[float, float]: ...
@overload
def ik(x: Array, y: Array | float, l1: float, l2: float) -> tuple[Array, Array]: ...
@overload
def ik(x: float, y: Array, l1: float, l2: float) -> tuple[Array, Array]: ...
def ik(x: Any, y: Any, l1: float, l2: float) -> tuple[Any, Any]:
    """Joint angles (q1, q2) in rad, elbow branch q2 in [0, pi], of the arm tip (x, y) in m.

    Raises Unreachable naming the first point outside the annulus (and its index for arrays).
    """
    bad = first_unreachable(x, y, l1, l2)
    if bad is not None:
        xb, yb = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        raise Unreachable(_where("ik", bad), float(xb[bad]), float(yb[bad]), l1, l2)
    c2 = np.clip(_cos_q2(x, y, l1, l2), -1.0, 1.0)
    s2 = np.sqrt((1.0 - c2) * (1.0 + c2))
    q1 = np.arctan2(y, x) - np.arctan2(l2 * s2, l1 + l2 * c2)
    return q1, np.arctan2(s2, c2)


def jacobian(q1: Any, q2: Any, l1: float, l2: float) -> Array:
    """d(x, y)/d(q1, q2) in m/rad, of shape broadcast(q1, q2).shape + (2, 2)."""
    q12 = np.add(q1, q2)
    s1, c1, s12, c12 = np.broadcast_arrays(np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12))
    row_x = np.stack([-l1 * s1 - l2 * s12, -l2 * s12], axis=-1)
    row_y = np.stack([l1 * c1 + l2 * c12, l2 * c12], axis=-1)
    return np.stack([row_x, row_y], axis=-2)


def joint_rates(q1: Any, q2: Any, xd: Any, yd: Any, l1: float, l2: float) -> tuple[Any, Any]:
    """Joint rates (rad/s), q_dot = J(q)^-1 (xd, yd), of the tip velocity (xd, yd) in m/s.

    Closed-form inverse with det J = l1 l2 sin q2; raises Singular naming the first sample
    where |sin q2| <= 1e-6 (q2 = 0 or pi: there the tip cannot move radially).
    """
    bad = first_singular(q2)
    if bad is not None:
        raise Singular(_where("joint rates", bad), float(np.broadcast_to(q2, np.shape(q2))[bad]))
    s2 = np.sin(q2)
    q12 = np.add(q1, q2)
    c1, s1, c12, s12 = np.cos(q1), np.sin(q1), np.cos(q12), np.sin(q12)
    q1d = (c12 * xd + s12 * yd) / (l1 * s2)
    q2d = -((l1 * c1 + l2 * c12) * xd + (l1 * s1 + l2 * s12) * yd) / (l1 * l2 * s2)
    return q1d, q2d
