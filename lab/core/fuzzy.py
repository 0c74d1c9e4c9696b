"""Mamdani fuzzy inference of the paper's fuzzy block (section 4.1, Table 2, Figs 5-6).

Inputs ``e`` (error) and ``de`` (error rate) and the output ``u`` live on the normalised,
dimensionless universe [-1, 1] (the controllers scale by K1, K2, alpha, beta). Each carries
the same 7 triangular sets NL..PL, centres j/3 (j = -3..3), half-width 1/3; NL and PL are
shoulders (grade 1 beyond their centre), which on the clipped universe means a half
triangle. Inference: min for AND and implication, max aggregation, centroid over [-1, 1].
"""

from __future__ import annotations

import math

import numba
import numpy as np

SET_NAMES: tuple[str, ...] = ("NL", "NM", "NS", "ZR", "PS", "PM", "PL")
NL, NM, NS, ZR, PS, PM, PL = range(7)
CENTRES: np.ndarray = np.arange(-3, 4) / 3.0
HALF_WIDTH = 1.0 / 3.0
OUTPUT_BOUND = 8.0 / 9.0
"""Largest |infer(e, de)|: the centroid of the PL half triangle on [2/3, 1]."""

RULE_TABLE: np.ndarray = np.array(
    [
        # e:  NL  NM  NS  ZR  PS  PM  PL
        [ZR, PS, PM, PL, PL, PL, PL],  # de = PL
        [NS, ZR, PS, PM, PL, PL, PL],  # de = PM
        [NM, NS, ZR, PS, PM, PL, PL],  # de = PS
        [NL, NM, NS, ZR, PS, PM, PL],  # de = ZR
        [NL, NL, NM, NS, ZR, PS, PM],  # de = NS
        [NL, NL, NL, NM, NS, ZR, PS],  # de = NM
        [NL, NL, NL, NL, NM, NS, ZR],  # de = NL
    ],
    dtype=np.int64,
)
"""Table 2 as printed: rows de PL..NL, columns e NL..PL, entries output set indices
(NL = 0 .. PL = 6). Rule (e is set i, de is set j) reads ``RULE_TABLE[PL - j, i]``."""
RULE_TABLE.flags.writeable = False


@numba.njit(cache=True)
def _fuzzify(x: float) -> tuple[int, float]:
    """Grades of a clipped input x in [-1, 1]: set k gets 1 - m, set k + 1 gets m, others 0."""
    s = (x + 1.0) * 3.0
    k = min(math.floor(s), PL - 1)
    return k, s - k


@numba.njit(cache=True)
def memberships(x: float) -> np.ndarray:
    """Grades of the 7 sets NL..PL at x (clipped to [-1, 1]), as in Figs 5-6."""
    grades = np.zeros(7)
    k, m = _fuzzify(min(max(x, -1.0), 1.0))
    grades[k] = 1.0 - m
    grades[k + 1] = m
    return grades


@numba.njit(cache=True)
def _segment(t0: float, f0: float, t1: float, f1: float) -> tuple[float, float]:
    """Exact integrals of f and t*f for f linear from (t0, f0) to (t1, f1)."""
    w = t1 - t0
    return 0.5 * w * (f0 + f1), w * (f0 * (2.0 * t0 + t1) + f1 * (t0 + 2.0 * t1)) / 6.0


@numba.njit(cache=True)
def _interval(a: float, b: float) -> tuple[float, float]:
    """Exact integrals of g and t*g over t in [0, 1] for g = max(min(a, 1 - t), min(b, t)).

    That is the aggregate between two adjacent output centres, in units of the set
    spacing, with the left set cut at a and the right one at b. min(a, 1 - t) falls and
    min(b, t) rises, so g is the first up to their crossing tc and the second after it;
    each has a single kink (at 1 - a and at b), so g is linear between 5 known points.
    """
    tc = min(a, 0.5) if a <= b else 1.0 - min(b, 0.5)
    t1 = min(max(1.0 - a, 0.0), tc)
    t3 = min(max(b, tc), 1.0)
    gc = min(a, 1.0 - tc)
    area0, mom0 = _segment(0.0, a, t1, min(a, 1.0 - t1))
    area1, mom1 = _segment(t1, min(a, 1.0 - t1), tc, gc)
    area2, mom2 = _segment(tc, gc, t3, min(b, t3))
    area3, mom3 = _segment(t3, min(b, t3), 1.0, b)
    return area0 + area1 + area2 + area3, mom0 + mom1 + mom2 + mom3


@numba.njit(cache=True)
def _centroid(e: float, de: float) -> float:
    """Mamdani output for clipped inputs (the four rules that can fire, exact centroid)."""
    ke, me = _fuzzify(e)
    kd, md = _fuzzify(de)
    levels = np.zeros(7)
    for i in range(2):
        grade_e = me if i else 1.0 - me
        for j in range(2):
            grade_d = md if j else 1.0 - md
            out = RULE_TABLE[PL - (kd + j), ke + i]
            levels[out] = max(levels[out], min(grade_e, grade_d))
    area = 0.0
    moment = 0.0
    for n in range(6):
        if levels[n] > 0.0 or levels[n + 1] > 0.0:
            area_t, moment_t = _interval(levels[n], levels[n + 1])
            area += area_t
            moment += CENTRES[n] * area_t + HALF_WIDTH * moment_t
    return moment / area


@numba.njit(cache=True)
def infer(e: float, de: float) -> float:
    """Crisp fuzzy output u in [-OUTPUT_BOUND, OUTPUT_BOUND] for normalised e and de.

    Inputs outside [-1, 1] are clipped; a NaN input gives NaN. The centroid is exact
    (analytic integration of the piecewise-linear aggregate between its breakpoints, no
    sampling), to floating-point rounding. The rule base is odd and symmetric in e and de;
    the result is made so bit for bit by evaluating on the half plane e + de > 0 and
    mirroring (u = 0 on e + de = 0, where the exact value is 0).
    """
    if math.isnan(e) or math.isnan(de):
        return math.nan
    e = min(max(e, -1.0), 1.0)
    de = min(max(de, -1.0), 1.0)
    s = e + de
    if s > 0.0:
        return _centroid(e, de)
    if s < 0.0:
        return -_centroid(-e, -de)
    return 0.0
