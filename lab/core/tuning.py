"""Tuning a controller's gains on the in-process loop (``lab tune``).

The objective of a gain set is, summed over both joints, its tracking metric (max |e|, RMS e
or IAE) on the tuning trajectory divided by the configured gains' own, so 2.0 is the
configured gains and both joints weigh alike. A gain set that holds the duty at +-1 on
more of the run than allowed (:func:`allowed`) pays a penalty growing with the excess.

The validation trajectory is a constraint of the search, not only a report: a gain set that
is worse there than the configured gains on any of max |e|, RMS e and IAE of either joint,
or that :func:`verdict` refuses there, scores ``INFEASIBLE`` plus its relative excess
(:func:`excess`); its run there stops once it is certainly worse, and the share it did not
run is added (:func:`evaluate`). As the configured gains score 2.0 and are feasible, the
search returns gains below 2.0 only if they are not worse on the validation trajectory.
With deferred updating a trial replaces its parent only if its objective is not higher, so
each trial's runs stop once certainly above its parent's objective (:func:`evaluate`): the
search, its population and its result stay those of exact evaluations.
``scipy.optimize.differential_evolution`` searches the bounds (in [0, 1] coordinates,
logarithmic where the lower bound is > 0: :mod:`lab.core.bounded`), from a population that
holds the configured gains, with a fixed seed and deferred updating, so a generation is
evaluated as one batch through any ``map``: the result is the same in one process or many.

:func:`verdict` refuses gains that saturate beyond the limit, or are unstable: any error not
finite, or the RMS error over the run's last tenth (a settled hold on the steps) more than
``UNSTABLE_FACTOR`` times the configured gains' plus one encoder count.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any, Literal

import numpy as np
from scipy.optimize import differential_evolution

from lab.core import JOINTS
from lab.core.bounded import Bounded
from lab.core.control import Controller, Value, configure
from lab.core.metrics import LABELS
from lab.core.rig import RigParams, rad_per_count
from lab.core.scoring import Score, Scorer
from lab.core.trajectory import Trajectory
from lab.core.units import DEG_PER_RAD
from lab.errors import LabError

Objective = Literal["max", "rms", "iae"]
OBJECTIVES: dict[str, str] = {
    "max": "max_abs_error_deg",
    "rms": "rms_error_deg",
    "iae": "iae_deg_s",
}
SATURATION_SHARE = 0.10  # a gain set may hold |duty| = 1 this share of a run, or as the configured
UNSTABLE_FACTOR = 3.0
PENALTY = 10.0  # objective added per unit of saturated share beyond the limit
INFEASIBLE = 3.0  # objective of gains worse than the configured ones on the validation trajectory
CHECKED = ("max_abs_error_deg", "rms_error_deg", "iae_deg_s")  # not worse on validation
SURE = 1e-9  # relative margin beyond which a bound so far holds for the whole run, rounded


class TuneError(LabError, ValueError):
    """A tuning that cannot be set up: unknown gain or impossible bounds."""


def gains(
    cls: type[Controller],
    values: Mapping[str, Value],
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> list[Bounded]:
    """The parameters of ``cls`` that ``lab tune`` moves (declared tunable), within their
    declared tuning range or ``bounds`` (inside the declared bounds), checked."""
    declared = {p.name: p for p in cls.parameters}
    known = {name: r for name, p in declared.items() if (r := p.range()) is not None}
    unknown = sorted(set(bounds or {}) - set(known))
    if unknown:
        raise TuneError(
            f"unknown gain {unknown[0]!r} of {cls.name} (tuned: {', '.join(known) or 'none'})"
        )
    if not known:
        raise TuneError(f"{cls.name} declares no parameter that lab tune may change")
    out = []
    for name, default in known.items():
        low, high = (bounds or {}).get(name, default)
        try:
            g = Bounded(name, None, low, high)
            lo, hi = declared[name].bounds
            if not lo <= low < high <= hi:
                raise ValueError(f"[{low:g}, {high:g}] is outside the declared [{lo:g}, {hi:g}]")
            start = float(values[name])  # type: ignore[arg-type]
            if not low <= start <= high:
                raise ValueError(f"the configured {name} {start:g} is outside [{low:g}, {high:g}]")
            for edge in (low, high):
                apply(cls, values, [g], [edge])
        except ValueError as exc:
            raise TuneError(f"bounds of {name} cannot hold: {exc}") from None
        out.append(g)
    return out


def apply(
    cls: type[Controller],
    values: Mapping[str, Value],
    names: list[Bounded],
    xs: Iterable[float],
) -> dict[str, Value]:
    """``values`` with the gains ``names`` set to ``xs``, checked (ValueError if refused)."""
    return configure(cls, {**values, **{g.name: float(x) for g, x in zip(names, xs)}})


@dataclass(frozen=True, slots=True)
class Problem:
    """Everything one evaluation needs (picklable, so a process pool can run it)."""

    rig: RigParams
    cls: type[Controller]
    values: Mapping[str, Value]  # the configured parameters
    reference: Trajectory
    dt: float
    gains: tuple[Bounded, ...]
    objective: Objective
    baseline: Score
    validation: Trajectory
    validation_baseline: Score


def allowed(baseline: Score, j: int) -> float:
    """Share of a run joint j may spend at |duty| = 1: SATURATION_SHARE, or as much as the
    configured gains (``baseline``) do on that trajectory."""
    return max(SATURATION_SHARE, baseline.saturated[j])


def cost(problem: Problem, s: Score) -> float:
    """The objective of a score: 2.0 for the baseline's, lower is better."""
    if not s.finite:
        return math.inf
    key = OBJECTIVES[problem.objective]
    total = 0.0
    for j, name in enumerate(JOINTS):
        base = getattr(problem.baseline.metrics[name], key)
        total += getattr(s.metrics[name], key) / base if base > 0 else 0.0
        total += PENALTY * max(0.0, s.saturated[j] - allowed(problem.baseline, j))
    return total


def excess(rig: RigParams, baseline: Score, s: Score) -> float:
    """How far ``s`` is beyond the configured gains' ``baseline`` on the validation trajectory:
    the relative excess of each of ``CHECKED`` per joint, of the saturated share over
    :func:`allowed` and of the final tenth's RMS error over :func:`verdict`'s bound, summed;
    0.0 if not worse on any, inf if not finite."""
    if not s.finite:
        return math.inf
    total = 0.0
    for j, name in enumerate(JOINTS):
        for key in CHECKED:
            total += _beyond(getattr(s.metrics[name], key), getattr(baseline.metrics[name], key))
        total += max(0.0, s.saturated[j] - allowed(baseline, j))
        total += _beyond(s.tail_rms_deg[j], _settle_bound(rig, baseline, j))
    return total


def _beyond(value: float, limit: float) -> float:
    """Relative excess of value over limit (>= 0), inf beyond a limit of 0."""
    if value <= limit:
        return 0.0
    return (value - limit) / limit if limit > 0 else math.inf


def worse(baseline: Score, s: Score) -> list[str]:
    """The metrics of ``CHECKED`` (per joint) on which ``s`` is worse than ``baseline``."""
    return [
        f"{name} {LABELS[key]} {getattr(s.metrics[name], key):.3f}"
        f" > {getattr(baseline.metrics[name], key):.3f}"
        for name in JOINTS
        for key in CHECKED
        if getattr(s.metrics[name], key) > getattr(baseline.metrics[name], key)
    ]


def evaluate(problem: Problem, u: np.ndarray, cap: float = math.inf) -> float:
    """The objective of the gains at unit coordinates u (inf if the controller refuses them):
    exact if it is at most ``cap``, else some value above ``cap`` (:func:`tune` gives each
    trial its parent's objective: a trial above it loses, whatever its value)."""
    try:
        values = apply(
            problem.cls,
            problem.values,
            list(problem.gains),
            [g.from_unit(float(x)) for g, x in zip(problem.gains, u)],
        )
    except ValueError:
        return math.inf
    tuned = Scorer(problem.rig, problem.cls(values), problem.reference, problem.dt)
    checked = Scorer(problem.rig, problem.cls(values), problem.validation, problem.dt)
    base = problem.validation_baseline
    value = None  # the cost on the tuning trajectory once its run ends or passes the cap
    while not checked.finished:
        lower = excess(problem.rig, base, checked.advance())
        if not checked.finished and lower > SURE:  # certainly worse: stop, count the rest
            return INFEASIBLE + lower + (1.0 - checked.share)
        # Below INFEASIBLE, a trial above the cap on the tuning trajectory loses, feasible
        # or not: that run goes on in step, and whichever settles the trial ends both.
        if cap < INFEASIBLE and value is None:
            value = _tuning(problem, tuned, cap, checked.share)
            if value is not None and value > cap:
                return value
    if lower > 0.0:
        return INFEASIBLE + lower
    return _tuning(problem, tuned, cap, 1.0) if value is None else value


def _tuning(problem: Problem, tuned: Scorer, cap: float, until: float) -> float | None:
    """Run ``tuned`` on up to the share ``until``: its cost if it ended, or a bound of it above
    ``cap``; None if neither yet."""
    while tuned.share < until:
        c = cost(problem, tuned.advance())
        if tuned.finished or _above(c, cap):
            return c
    return None


def _above(value: float, cap: float) -> bool:
    """Whether value is above cap by more than any rounding of the runs' sums."""
    return value > cap + SURE * max(1.0, abs(cap))


@dataclass(frozen=True, slots=True)
class Tuned:
    """What :func:`tune` found: the gains, their objective and how many gain sets it tried.
    A cost below 2.0 is better than the configured gains on the tuning trajectory and not
    worse on the validation one (:attr:`improved`); else these are the configured gains."""

    config: dict[str, Value]  # every parameter of the controller, the tuned ones set
    values: dict[str, float]  # the tuned ones
    cost: float
    evaluations: int
    generations: int

    @property
    def improved(self) -> bool:
        return self.cost < 2.0


Mapper = Callable[..., Iterator[float]]  # map(function, *iterables), or a process pool's


def population(evaluations: int, dims: int) -> tuple[int, int]:
    """(population multiplier, generations after the first) spending about ``evaluations``."""
    multiplier = max(2, min(5, evaluations // (4 * dims)))
    return multiplier, max(0, evaluations // (multiplier * dims) - 1)


def tune(
    problem: Problem,
    evaluations: int,
    seed: int,
    mapper: Mapper = map,
    progress: Callable[[int, int, float], None] | None = None,
) -> Tuned:
    """Differential evolution over ``problem.gains`` within about ``evaluations`` gain sets
    (each a run on both trajectories, stopped where the outcome is certain: :func:`evaluate`).

    ``mapper`` evaluates a generation (``map``, or a process pool's); ``progress`` is called
    after each generation with (generation, generations, best cost so far).
    """
    x0 = [g.to_unit(float(problem.values[g.name])) for g in problem.gains]  # type: ignore[arg-type]
    multiplier, generations = population(evaluations, len(problem.gains))
    caps: list[float] = []  # trial i's cap: member i's objective (none for the first population)
    done = 0

    def batch(func: Callable[[Any], float], xs: Iterable[np.ndarray]) -> list[float]:
        """Evaluate a batch as scipy's ``func`` (``evaluate`` without a cap) would, trial i of a
        generation with member i's objective as its cap (deferred updating: trial i competes
        with member i alone)."""
        xs = list(xs)
        values = list(mapper(partial(evaluate, problem), xs, caps or [math.inf] * len(xs)))
        if not caps:  # the first population: until a generation says who is where, its worst
            caps[:] = [max(values)] * len(values)
        return values

    def callback(intermediate_result: Any) -> None:
        nonlocal done
        done += 1
        caps[:] = [float(e) for e in intermediate_result.population_energies]
        if progress is not None:
            progress(done, generations, float(intermediate_result.fun))

    result = differential_evolution(
        partial(evaluate, problem),
        [(0.0, 1.0)] * len(problem.gains),
        x0=x0,
        seed=seed,
        popsize=multiplier,
        maxiter=generations,
        polish=False,
        updating="deferred",
        workers=batch,
        callback=callback,
    )
    if result.fun < 2.0:
        values = [g.from_unit(float(x)) for g, x in zip(problem.gains, result.x)]
    else:  # none better, or none not worse on the validation trajectory: the configured gains
        values = [float(problem.values[g.name]) for g in problem.gains]  # type: ignore[arg-type]
    config = apply(problem.cls, problem.values, list(problem.gains), values)
    return Tuned(
        config,
        {g.name: v for g, v in zip(problem.gains, values)},
        float(result.fun),
        int(result.nfev),
        done,
    )


def verdict(rig: RigParams, baseline: Score, tuned: Score) -> str:
    """Why tuned gains are refused on a trajectory ("" if they are not); ``baseline`` is the
    configured gains' score there."""
    if not tuned.finite:
        return "the errors are not finite (unstable)"
    for j, name in enumerate(JOINTS):
        if tuned.saturated[j] > allowed(baseline, j):
            return (
                f"{name}: the duty is saturated {100 * tuned.saturated[j]:.1f} % of the run"
                f" (at most {100 * allowed(baseline, j):.1f} %)"
            )
        if tuned.tail_rms_deg[j] > _settle_bound(rig, baseline, j):
            return (
                f"{name}: unstable, RMS error {tuned.tail_rms_deg[j]:.3f} deg over the last"
                f" tenth of the run (the configured gains: {baseline.tail_rms_deg[j]:.3f} deg)"
            )
    return ""


def _settle_bound(rig: RigParams, baseline: Score, j: int) -> float:
    """The largest RMS error (deg) over the last tenth of a run that still counts as settled."""
    return UNSTABLE_FACTOR * baseline.tail_rms_deg[j] + rad_per_count(rig) * DEG_PER_RAD
