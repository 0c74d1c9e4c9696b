"""Speed of lab.core.fuzzy.infer against scikit-fuzzy on the same rule base and points.

Usage: python bench/fuzzy_speed.py [--points N] [--repeats R] [--seed S] [--json]

Both run in this process on the same random points. Times are the median over R
repeats, per evaluation. skfuzzy runs one evaluation per compute() (how a 1 kHz
controller would use it, cache off so every point is computed) and, for reference,
all points in one array-mode compute(). Ours runs from Python and inside a jitted loop.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from collections.abc import Callable

import numba
import numpy as np
import skfuzzy
from harness import emit, row
from skfuzzy import control as skctrl

from lab.core.fuzzy import CENTRES, HALF_WIDTH, PL, RULE_TABLE, SET_NAMES, infer

N_UNIVERSE = 1201  # centres and midpoints on the grid


def skfuzzy_system() -> skctrl.ControlSystem:
    """Table 2 in skfuzzy.control: same sets (trimf, shoulders), min/max, centroid."""
    universe = np.linspace(-1.0, 1.0, N_UNIVERSE)
    e = skctrl.Antecedent(universe, "e")
    de = skctrl.Antecedent(universe, "de")
    u = skctrl.Consequent(universe, "u", defuzzify_method="centroid")
    for var in (e, de, u):
        for k, name in enumerate(SET_NAMES):
            c = CENTRES[k]
            corners = [c - HALF_WIDTH if k > 0 else -1.0, c, c + HALF_WIDTH if k < PL else 1.0]
            var[name] = skfuzzy.trimf(universe, corners)
    rules = [
        skctrl.Rule(e[SET_NAMES[i]] & de[SET_NAMES[j]], u[SET_NAMES[RULE_TABLE[PL - j, i]]])
        for i in range(7)
        for j in range(7)
    ]
    return skctrl.ControlSystem(rules)


def skfuzzy_scalar(system: skctrl.ControlSystem, e: np.ndarray, de: np.ndarray) -> np.ndarray:
    sim = skctrl.ControlSystemSimulation(system, cache=False)
    out = np.empty(e.size)
    for k in range(e.size):
        sim.input["e"] = e[k]
        sim.input["de"] = de[k]
        sim.compute()
        out[k] = sim.output["u"]
    return out


def skfuzzy_array(system: skctrl.ControlSystem, e: np.ndarray, de: np.ndarray) -> np.ndarray:
    sim = skctrl.ControlSystemSimulation(system, cache=False)
    sim.input["e"] = e
    sim.input["de"] = de
    sim.compute()
    return np.asarray(sim.output["u"])


def ours_python(e: np.ndarray, de: np.ndarray) -> np.ndarray:
    return np.array([infer(a, b) for a, b in zip(e.tolist(), de.tolist())])


@numba.njit(cache=True)
def ours_jitted(e: np.ndarray, de: np.ndarray) -> np.ndarray:
    out = np.empty(e.size)
    for k in range(e.size):
        out[k] = infer(e[k], de[k])
    return out


def per_eval_s(
    fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
    e: np.ndarray,
    de: np.ndarray,
    repeats: int,
    tile: int = 1,
) -> tuple[float, np.ndarray]:
    """Median seconds per evaluation over repeats (points tiled to lengthen short runs)."""
    e_run, de_run = np.tile(e, tile), np.tile(de, tile)
    out = fn(e_run, de_run)  # warm-up (jit compile, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(e_run, de_run)
        times.append((time.perf_counter() - t0) / e_run.size)
    return statistics.median(times), out[: e.size]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=50, help="random (e, de) points")
    parser.add_argument("--repeats", type=int, default=5, help="repeats; the median is kept")
    parser.add_argument("--seed", type=int, default=0, help="numpy RNG seed")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    # scikit-fuzzy 0.5 calls np.maximum(a, b, out) positionally, deprecated in numpy 2.
    warnings.filterwarnings("ignore", "Passing more than 2 positional", DeprecationWarning)

    e, de = np.random.default_rng(args.seed).uniform(-1.0, 1.0, size=(2, args.points))
    system = skfuzzy_system()
    tile = max(1, 200_000 // args.points)
    evaluators: list[tuple[str, Callable[[np.ndarray, np.ndarray], np.ndarray], int]] = [
        ("skfuzzy, one compute() per point", lambda a, b: skfuzzy_scalar(system, a, b), 1),
        ("skfuzzy, one array compute()", lambda a, b: skfuzzy_array(system, a, b), 1),
        ("ours, infer() called from Python", ours_python, tile),
        ("ours, infer() in a jitted loop", ours_jitted, tile),
    ]
    results = [(name, *per_eval_s(fn, e, de, args.repeats, n)) for name, fn, n in evaluators]
    base_s, base_u = results[0][1], results[0][2]
    gaps = [float(np.max(np.abs(u - base_u))) for _, _, u in results]
    if args.json:
        rows = [
            row(
                f"fuzzy inference per call, {name[6:]}",
                f"{t * 1e6:.3f} us",
                f"scikit-fuzzy {base_s * 1e3:.1f} ms",
                f"{base_s / t:.0f}x",
            )
            for name, t, _ in results[2:]
        ]
        emit(rows, seconds={name: t for name, t, _ in results}, largest_difference=max(gaps))
        return
    print(
        f"{args.points} random points in [-1, 1]^2, median of {args.repeats} repeats, "
        f"skfuzzy universe of {N_UNIVERSE} points"
    )
    print(f"{'evaluator':34s} {'time/eval':>12s} {'speed-up':>10s} {'max |u - u_sk|':>15s}")
    for (name, t, _), gap in zip(results, gaps):
        print(f"{name:34s} {t * 1e6:9.3f} us {base_s / t:9.0f}x {gap:15.2e}")
    print(
        "speed-up and u_sk are relative to skfuzzy, one compute() per point; "
        f"target >= 1000x: {'met' if base_s / results[2][1] >= 1000 else 'NOT met'} "
        "from Python"
    )


if __name__ == "__main__":
    main()
