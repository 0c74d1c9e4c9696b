"""Accuracy and cost of the full rig model's integration substep, against a fine reference.

Usage: python bench/rig_substep.py [--reference-us 2] [--substeps-us 50,25,10] [--repeats 3]

The baseline is the same model integrated at --reference-us (2 us: 25x finer than the
default 50 us). Each scenario runs at every substep and prints the largest difference of
the true joint angles (deg) from the baseline's, over every 1 ms sample, and the cost of a
1 ms step (median over --repeats, us) with its ratio to the default substep's:

- hold: duty 0 for 3 s from the circle's start (sticking seals, gravity load)
- full duty: +1 on both joints for 1.5 s (into the end stops)
- stick-slip: 1 V on both joints for 3 s, open loop (near the seals' breakaway)
- PID circle: the closed loop, PID on the first 4 s of the circle (encoder feedback)

A substep the configuration refuses (beyond the stability of the stiffest mode) says so.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from lab import config
from lab.core import loop, rig
from lab.core.pid import Pid
from lab.core.units import DEG_PER_RAD
from lab.runplan import plan


def open_loop(
    params: rig.RigParams, q0: tuple[float, float], duty: float, seconds: float, dt: float
) -> np.ndarray:
    """True joint angles (n, 2) rad of the rig held at ``duty`` on both joints."""
    plant = rig.Rig(params, q0)
    n = round(seconds / dt)
    out = np.empty((n, 2))
    for k in range(n):
        plant.step((duty, duty), dt)
        out[k] = plant.truth()[:2]
    return out


def closed_loop(params: rig.RigParams, cfg: config.LabConfig, ref, dt: float) -> np.ndarray:
    result = loop.simulate(params, Pid(), ref, dt)
    return result.truth[:, :2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference-us", type=float, default=2.0)
    parser.add_argument("--substeps-us", default="50,25,10")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    p = plan("pid", "circle", "full", 4.0)
    cfg, dt, ref = p.config, p.dt, p.reference
    q0 = (float(ref.angle[0, 0]), float(ref.angle[0, 1]))
    volt = 1.0 / cfg.rig.pwm.supply_v
    scenarios = {
        "hold": lambda prm: open_loop(prm, q0, 0.0, 3.0, dt),
        "full duty": lambda prm: open_loop(prm, q0, 1.0, 1.5, dt),
        "stick-slip": lambda prm: open_loop(prm, q0, volt, 3.0, dt),
        "PID circle": lambda prm: closed_loop(prm, cfg, ref, dt),
    }
    default_us = cfg.rig.substep_s * 1e6
    substeps = [float(s) for s in args.substeps_us.split(",")]
    if default_us not in substeps:
        substeps.insert(0, default_us)
    loop.warm_up(cfg.rig, Pid())

    def with_substep(us: float) -> rig.RigParams:
        return dataclasses.replace(cfg.rig, substep_s=us * 1e-6)

    print(f"full model, baseline: the same model at {args.reference_us:g} us substeps")
    heads = ("max |dq| deg", "us per step", "cost / default")
    print(f"{'scenario':12} {'substep':>8} {heads[0]:>13} {heads[1]:>12} {heads[2]:>15}")
    for name, run in scenarios.items():
        baseline = run(with_substep(args.reference_us))
        costs: dict[float, float] = {}
        rows = []
        for us in substeps:
            try:
                params = with_substep(us)
            except ValueError as exc:
                rows.append(f"{name:12} {us:6g}us  refused: {exc}")
                continue
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                q = run(params)
                times.append((time.perf_counter() - t0) / len(q) * 1e6)
            costs[us] = statistics.median(times)
            err = float(np.max(np.abs(q - baseline))) * DEG_PER_RAD
            rows.append((name, us, err))
        for row in rows:
            if isinstance(row, str):
                print(row)
                continue
            name_, us, err = row
            ratio = costs[us] / costs[default_us]
            print(f"{name_:12} {us:6g}us {err:13.2e} {costs[us]:12.1f} {ratio:14.2f}x")


if __name__ == "__main__":
    main()
