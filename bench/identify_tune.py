"""Identification and tuning on the simulated rig, where the truth is known (issue 11).

1. A 60 s PRBS excitation (PID closed loop) on a reduced rig unlike the default, identified
   as reduced from the default values: the recovered gains and time constants against the
   configured ones.
2. The same excitation on the full model, identified as reduced: NRMSE on the fit half and
   the held-out half, with the model put back at the measured angle every 5 s and in free
   run; then PID, FPID and FN on the circle on the identified reduced rig (the ranking).
3. `lab tune` of PID and FPID on the full-model circle (objective max |e|, seed 0), not
   worse on the steps (a constraint of the search): before and after on both trajectories,
   beside FN's configured gains.

Times: the identification of a 60 s record, and a tune of ``--evaluations`` gain sets on
every CPU, against one model run, or one steps and one circle run, timed beside (the
ratio). The runs are in process (``loop.simulate``), which gives the lockstep recordings'
samples bit for bit.

    python bench/identify_tune.py [--evaluations 100] [--out DIR]
    python bench/identify_tune.py --seconds 6 --evaluations 6 --duration 1   # tiny
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from lab import config, runplan
from lab.core import identify, loop, scoring, tuning

TRUTH = {
    "gain_extend_m_s_v": (2.3e-3, 1.6e-3),
    "gain_retract_m_s_v": (2.6e-3, 3.5e-3),
    "time_constant_s": (0.045, 0.02),
    "shift_deadzone_v": (0.3, 0.1),
}


def excitation(rig: config.RigParams | None, seconds: float) -> loop.SimResult:
    p = runplan.plan("pid", "prbs", duration_s=seconds)
    return loop.simulate(rig or p.config.rig, p.controller.make(), p.reference, p.dt)


def fit(run: loop.SimResult, horizon_s: float) -> tuple[identify.Identified, float]:
    start = config.load().rig
    params = identify.parameters(start, "reduced")
    t0 = time.perf_counter()
    found = identify.identify(
        start, "reduced", run.duty, run.measured, run.dt, params, 0.5, horizon_s
    )
    return found, time.perf_counter() - t0


def pct(d: dict[str, float]) -> str:
    return " / ".join(f"{100 * v:.2f} %" for v in d.values())


def recovery(seconds: float) -> None:
    default = config.load().rig
    truth = dataclasses.replace(
        default, model="reduced", reduced=dataclasses.replace(default.reduced, **TRUTH)
    )
    found, _ = fit(excitation(truth, seconds), 5.0)
    print(f"1. reduced rig identified as reduced ({seconds:g} s PRBS, start: the default values)")
    for f in found.fitted:
        true = f.parameter.value(truth)
        print(
            f"   {f.parameter.label:26s} true {true:.4g}  fitted {f.value:.4g}"
            f" +- {1.96 * f.sigma:.2g}  error {100 * (f.value / true - 1):+.2f} %"
        )
    print(f"   NRMSE fit {pct(found.nrmse_fit)}, held out {pct(found.nrmse_held_out)}")


def full_as_reduced(seconds: float, out: Path) -> None:
    run = excitation(None, seconds)
    reduced = dataclasses.replace(config.load().rig, model="reduced")
    one = time.perf_counter()
    identify.simulate(reduced, run.duty, run.measured, run.dt)
    one = time.perf_counter() - one
    print(f"2. full model identified as reduced ({seconds:g} s PRBS, boom / arm)")
    for horizon in (5.0, 0.0):
        found, wall = fit(run, horizon)
        how = f"put back every {horizon:g} s" if horizon else "free run"
        print(
            f"   {how:20s} NRMSE fit {pct(found.nrmse_fit)}, held out {pct(found.nrmse_held_out)};"
            f" {found.evaluations} model runs in {wall:.2f} s ({found.evaluations / wall:.0f}/s,"
            f" {seconds * found.evaluations / wall:.0f} s of record per s), {wall / one:.0f}x one"
            f" model run ({one * 1e3:.1f} ms)"
        )
        if horizon:
            path = out / "identified.toml"
            path.write_text(config.dumps(found.override(), "bench/identify_tune.py"))
    table = []
    for c in ("pid", "fpid", "fn"):
        p = runplan.plan(c, "circle", config_path=out / "identified.toml")
        r = loop.simulate(p.config.rig, p.controller.make(), p.reference, p.dt)
        e = abs(r.error_deg).max(axis=0)
        table.append((c, e))
        print(
            f"   {c:5s} on the circle, identified reduced rig: max |e| {e[0]:.3f} / {e[1]:.3f} deg"
        )
    order = [" > ".join(c for c, _ in sorted(table, key=lambda t: -t[1][j])) for j in range(2)]
    print(f"   ranking by max |e|, boom: {order[0]}; arm: {order[1]}")


def tune(kind: str, evaluations: int, workers: int, duration: float | None, out: Path) -> None:
    tuned_on = runplan.plan(kind, "circle", duration_s=duration)
    checked_on = runplan.plan(kind, "steps", duration_s=duration)
    cfg, chosen = tuned_on.config, tuned_on.controller
    cls = chosen.found.cls
    one = time.perf_counter()
    base = {
        p.trajectory: scoring.score(cfg.rig, cls(chosen.values), p.reference, p.dt)
        for p in (tuned_on, checked_on)
    }
    one = time.perf_counter() - one  # a gain set: a steps run, then a circle run if not worse
    names = tuning.gains(cls, chosen.values)
    problem = tuning.Problem(
        cfg.rig,
        cls,
        chosen.values,
        tuned_on.reference,
        tuned_on.dt,
        tuple(names),
        "max",
        base["circle"],
        checked_on.reference,
        base["steps"],
    )
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers) as pool:
        result = tuning.tune(problem, evaluations, 0, pool.map)
    wall = time.perf_counter() - t0
    after = {
        p.trajectory: scoring.score(cfg.rig, cls(result.config), p.reference, p.dt)
        for p in (tuned_on, checked_on)
    }
    refused = [w for t in base if (w := tuning.verdict(cfg.rig, base[t], after[t]))]
    if not result.improved:
        refused.append("no gain set better on the circle and not worse on the steps")
    print(
        f"3. {kind}: {result.evaluations} gain sets in {wall:.1f} s on {workers} processes"
        f" ({result.evaluations / wall:.2f}/s; one steps and one circle run alone {one:.2f} s:"
        f" {result.evaluations * one / wall:.2f}x)"
    )
    print(
        "   gains "
        + ", ".join(f"{k} {chosen.values[k]:.4g} -> {v:.4g}" for k, v in result.values.items())
    )
    for t in base:
        for key in ("max_abs_error_deg", "rms_error_deg", "iae_deg_s"):
            b = [getattr(m, key) for m in base[t].metrics.values()]
            a = [getattr(m, key) for m in after[t].metrics.values()]
            print(
                f"   {t:6s} {key:18s} configured {b[0]:.3f} / {b[1]:.3f}"
                f"  tuned {a[0]:.3f} / {a[1]:.3f}"
            )
    worse = tuning.worse(base["steps"], after["steps"])
    print(f"   worse than configured on the steps: {'; '.join(worse) or 'none'}")
    print(f"   refused: {'; '.join(refused) or 'no'}")
    (out / f"tuned_{kind}.toml").write_text(
        config.dumps({"controllers": {kind: result.values}}, "bench/identify_tune.py")
    )


def fn_reference(duration: float | None) -> None:
    for t in ("circle", "steps"):
        p = runplan.plan("fn", t, duration_s=duration)
        s = scoring.score(p.config.rig, p.controller.make(), p.reference, p.dt)
        for key in ("max_abs_error_deg", "rms_error_deg", "iae_deg_s"):
            b, a = (getattr(m, key) for m in s.metrics.values())
            print(f"   fn (configured) {t:6s} {key:18s} {b:.3f} / {a:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluations", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=60.0, help="excitation length, s")
    parser.add_argument("--duration", type=float, default=None, help="tuning runs, s")
    parser.add_argument("--out", type=Path, default=None, help="keep the TOML files here")
    parser.add_argument("--only", choices=("identify", "tune"), default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        out = args.out or Path(scratch)
        out.mkdir(parents=True, exist_ok=True)
        workers = len(os.sched_getaffinity(0))
        if args.only != "tune":
            recovery(args.seconds)
            full_as_reduced(args.seconds, out)
        if args.only != "identify":
            for kind in ("pid", "fpid"):
                tune(kind, args.evaluations, workers, args.duration, out)
            fn_reference(args.duration)


if __name__ == "__main__":
    main()
