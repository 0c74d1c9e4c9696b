"""Fitting the rig model to a recorded run, duty -> encoder angle (``lab identify``).

Output error with the simulation kernels as the model: ``rig.step`` is driven open loop by
the recorded duty from rest at the first measured angle, and ``scipy.optimize.least_squares``
(trust region reflective, bounded) moves the chosen parameters to minimise measured minus
model joint angle over the first ``fit_fraction`` of the record. The model's angle is its
true one, not its encoder count, so the cost is smooth in the parameters. Each joint's
residual is divided by the spread (standard deviation) of its measured angle, so both joints
weigh alike and the cost is the sum of their squared NRMSEs.

Parameters are fitted in [0, 1] coordinates of their bounds (logarithmic where the lower
bound is > 0, so leakages of 1e-13 and a bulk modulus of 7e8 take comparable steps).
Confidence: the covariance s^2 (J^T J)^-1 of the linearised problem at the optimum, with
s^2 = sum r^2 / (m - n); the residuals of neighbouring samples are correlated, so the
intervals it gives are a lower bound on the true uncertainty.

With ``horizon_s`` > 0 the model is put back at the measured angle every horizon_s (its
speed and the rest of its state carried on), so it predicts horizon_s ahead rather than
integrating the whole record: a reduced model of the full rig has no load-dependent speed,
and its small speed errors, integrated over 30 s, drift the angle more than they say of the
fit (BENCHMARKS.md has both). NRMSE of a part: RMS(measured - model) / std(measured) over
its samples, per joint, with the model run over the whole record (the held-out part
continues from the fit part's state).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from scipy.optimize import least_squares

from lab.core import JOINTS, rig
from lab.core.bounded import Bounded
from lab.core.mmp import MmpParams
from lab.core.reduced import FIELDS_REDUCED
from lab.core.rig import RigParams
from lab.errors import LabError

Model = Literal["full", "reduced"]
DEFAULT_PARAMS: dict[str, tuple[str, ...]] = {
    "reduced": ("gain_extend_m_s_v", "gain_retract_m_s_v", "time_constant_s", "shift_deadzone_v"),
    "full": ("internal_leak_m3_s_pa", "seal_viscous_n_s_m", "bulk_modulus_pa"),
}
"""What each model fits unless told: reduced, per joint ([rig.reduced] keys); full, shared by
both joints ([rig.mmp] keys)."""
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "shift_deadzone_v": (0.0, 3.0),
    "creep_m_s": (-1e-3, 1e-3),
    "bulk_modulus_pa": (2e8, 1.2e9),  # above 1.3e9 the default substep is refused
}
"""Bounds of parameters the rule below does not suit; any other: [start / 10, start * 10]."""


class IdentifyError(LabError, ValueError):
    """A fit that cannot be set up: unknown parameter, impossible bounds, unusable record."""


@dataclass(frozen=True, slots=True)
class Parameter(Bounded):
    """One fitted value: a [rig.reduced] key of one joint (joint 0 boom, 1 arm) or a
    [rig.mmp] key (joint None: both MMPs are one type); bounds in the key's unit."""

    @property
    def label(self) -> str:
        return self.name if self.joint is None else f"{JOINTS[self.joint]} {self.name}"

    def value(self, params: RigParams) -> float:
        if self.joint is None:
            return float(getattr(params.mmp, self.name))
        return float(getattr(params.reduced, self.name)[self.joint])


def parameters(
    start: RigParams,
    model: Model,
    names: tuple[str, ...] | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
) -> list[Parameter]:
    """The parameters a fit of ``model`` moves, with their bounds, checked against ``start``.

    Raises IdentifyError for an unknown name, a bound on no fitted parameter, or bounds that
    cannot hold: low >= high, the start value outside them, or a bound the rig refuses.
    """
    known = (
        FIELDS_REDUCED
        if model == "reduced"
        else tuple(f.name for f in dataclasses.fields(MmpParams))
    )
    chosen = names or DEFAULT_PARAMS[model]
    for name in (*chosen, *(bounds or {})):
        if name not in known:
            raise IdentifyError(
                f"unknown parameter {name!r} of the {model} model (known: {', '.join(known)})"
            )
    extra = sorted(set(bounds or {}) - set(chosen))
    if extra:
        raise IdentifyError(f"a bound on {extra[0]!r}, which is not fitted")
    joints: tuple[int | None, ...] = (0, 1) if model == "reduced" else (None,)
    out = []
    for name in chosen:
        for j in joints:
            x0 = Parameter(name, j, 0.0, 1.0).value(start)
            low, high = (bounds or {}).get(name) or DEFAULT_BOUNDS.get(name) or (x0 / 10, x0 * 10)
            try:
                p = Parameter(name, j, low, high)
            except ValueError as exc:
                raise IdentifyError(str(exc)) from None
            if not low <= x0 <= high:
                raise IdentifyError(
                    f"{p.label}: its start {x0:g} is outside the bounds [{low:g}, {high:g}]"
                )
            for edge in (low, high):
                try:
                    apply(start, [p], [edge])
                except ValueError as exc:
                    raise IdentifyError(
                        f"{p.label}: the bound {edge:g} cannot hold: {exc}"
                    ) from None
            out.append(p)
    return out


def apply(start: RigParams, params: list[Parameter], values: list[float] | np.ndarray) -> RigParams:
    """``start`` with each parameter set to its value (ValueError if the rig refuses one)."""
    reduced = {name: list(getattr(start.reduced, name)) for name in FIELDS_REDUCED}
    mmp: dict[str, float] = {}
    for p, v in zip(params, values):
        if p.joint is None:
            mmp[p.name] = float(v)
        else:
            reduced[p.name][p.joint] = float(v)
    return dataclasses.replace(
        start,
        mmp=dataclasses.replace(start.mmp, **mmp),
        reduced=dataclasses.replace(start.reduced, **{k: (v[0], v[1]) for k, v in reduced.items()}),
    )


@numba.njit(cache=True)
def _open_loop(
    x: np.ndarray,
    p: np.ndarray,
    duty: np.ndarray,
    dt: float,
    anchor: np.ndarray,
    every: int,
    out: np.ndarray,
) -> None:
    """The model's joint angles (rad) before each sample's step, holding duty[k] over it;
    every ``every`` samples (0: never) each joint is put at its anchor angle, if finite."""
    for k in range(duty.shape[0]):
        if every > 0 and k > 0 and k % every == 0:
            for j in range(2):
                if math.isfinite(anchor[k, j]):
                    rig.place(x, p, j, anchor[k, j])
        out[k, 0], out[k, 1] = x[rig.X_Q], x[rig.X_Q + 1]
        rig.step(x, duty[k], dt, p)


def simulate(
    params: RigParams,
    duty: np.ndarray,
    angle: np.ndarray,
    dt: float,
    every: int = 0,
) -> np.ndarray:
    """Joint angles (n, 2) rad of the rig driven open loop by duty (n, 2) from rest at the
    measured angle[0] (rad), put back at the measured angle every ``every`` samples (0: never)."""
    x = rig.initial_state(params, (float(angle[0, 0]), float(angle[0, 1])))
    out = np.empty((len(duty), 2))
    _open_loop(
        x,
        rig.pack(params),
        np.ascontiguousarray(duty, dtype=np.float64),
        dt,
        np.ascontiguousarray(angle, dtype=np.float64),
        every,
        out,
    )
    return out


@dataclass(frozen=True, slots=True)
class Fitted:
    """One parameter after the fit: start and fitted values, its 1-sigma from the Jacobian."""

    parameter: Parameter
    start: float
    value: float
    sigma: float  # inf where the record does not determine it

    @property
    def at_bound(self) -> bool:
        return self.parameter.at_bound(self.value)


@dataclass(frozen=True, slots=True)
class Identified:
    """What :func:`identify` found: the fitted rig, parameters and NRMSE per joint."""

    model: Model
    rig: RigParams
    fitted: list[Fitted]
    nrmse_fit: dict[str, float]  # by joint, the fit part
    nrmse_held_out: dict[str, float]  # by joint, the held-out part
    fit_samples: int
    held_out_samples: int
    evaluations: int  # model runs, Jacobian columns included

    def override(self) -> dict[str, dict[str, object]]:
        """The TOML table that ``--config`` takes: the model and every fitted value."""
        table: dict[str, object] = {"model": self.model}
        names = dict.fromkeys(f.parameter.name for f in self.fitted)
        if self.model == "reduced":
            table["reduced"] = {n: list(getattr(self.rig.reduced, n)) for n in names}
        else:
            table["mmp"] = {n: getattr(self.rig.mmp, n) for n in names}
        return {"rig": table}


def nrmse(measured: np.ndarray, model: np.ndarray) -> dict[str, float]:
    """RMS(measured - model) / std(measured) per joint over the rows where measured is finite."""
    out = {}
    for j, name in enumerate(JOINTS):
        ok = np.isfinite(measured[:, j])
        m, e = measured[ok, j], measured[ok, j] - model[ok, j]
        spread = float(np.std(m))
        out[name] = float(np.sqrt(np.mean(e * e)) / spread) if spread > 0 else math.inf
    return out


def identify(
    start: RigParams,
    model: Model,
    duty: np.ndarray,
    angle: np.ndarray,
    dt: float,
    params: list[Parameter],
    fit_fraction: float = 0.5,
    horizon_s: float = 0.0,
    max_evaluations: int = 200,
) -> Identified:
    """Fit ``params`` of ``start`` (as ``model``) to a record: duty (n, 2) in [-1, 1] held
    over each sample of dt s, angle (n, 2) rad the encoder angles before each sample's step
    (NaN where missing). The first fit_fraction of the samples fit; the rest are held out;
    horizon_s: how often the model is put back at the measured angle, s (0: never).
    """
    start = dataclasses.replace(start, model=model)
    n = len(duty)
    n_fit = round(n * fit_fraction)
    if not (0.0 < fit_fraction < 1.0 and 2 * len(params) < n_fit < n):
        raise IdentifyError(
            f"{n} samples cannot be split {fit_fraction:g} fit / held out"
            f" for {len(params)} parameters"
        )
    if not horizon_s >= 0:
        raise IdentifyError(f"the horizon must be >= 0 s, got {horizon_s}")
    every = round(horizon_s / dt)
    if not all(math.isfinite(a) for a in angle[0]):
        raise IdentifyError("the record's first sample has no encoder angle")
    measured = angle[:n_fit]
    ok = np.isfinite(measured)
    scale = np.array([np.std(measured[ok[:, j], j]) for j in range(2)])
    if not np.all(scale > 0):
        raise IdentifyError("a joint does not move in the fit part: nothing to fit")
    fit_duty = duty[:n_fit]
    runs = 0

    def residuals(u: np.ndarray) -> np.ndarray:
        nonlocal runs
        runs += 1
        values = [p.from_unit(float(ui)) for p, ui in zip(params, u)]
        r = (
            measured - simulate(apply(start, params, values), fit_duty, measured, dt, every)
        ) / scale
        return np.where(ok, r, 0.0).ravel()

    u0 = np.clip([p.to_unit(p.value(start)) for p in params], 0.0, 1.0)
    sol = least_squares(
        residuals, u0, bounds=(0.0, 1.0), method="trf", diff_step=1e-3, max_nfev=max_evaluations
    )
    dof = max(int(ok.sum()) - len(params), 1)
    s2 = 2.0 * float(sol.cost) / dof
    jtj = sol.jac.T @ sol.jac
    try:
        cov_u = s2 * np.linalg.inv(jtj) if np.linalg.cond(jtj) < 1e14 else None
    except np.linalg.LinAlgError:
        cov_u = None
    values = [p.from_unit(float(u)) for p, u in zip(params, sol.x)]
    fitted = [
        Fitted(
            p,
            p.value(start),
            v,
            math.inf
            if cov_u is None
            else math.sqrt(max(cov_u[i, i], 0.0)) * p.slope(float(sol.x[i])),
        )
        for i, (p, v) in enumerate(zip(params, values))
    ]
    result_rig = apply(start, params, values)
    model_angle = simulate(result_rig, duty, angle, dt, every)
    return Identified(
        model,
        result_rig,
        fitted,
        nrmse(angle[:n_fit], model_angle[:n_fit]),
        nrmse(angle[n_fit:], model_angle[n_fit:]),
        n_fit,
        n - n_fit,
        runs,
    )
