"""The built-in controllers' own kernels against the shared kernel they replaced, and what a
plain-Python controller costs a sample.

Kernels: for each built-in (pid, fpid, fn) and rig model, the per-sample cost of
``lab.core.loop.simulate`` timed as `lab sim` times it (after ``warm_up``: no compilation;
the controller made before the clock starts), in this checkout ("new": each controller's
kernel called from the jitted loop through a function pointer) and in the checkout given by
``--baseline-checkout`` ("old": e.g. a git worktree of 602c9a9, one kernel shared by the three,
called directly). Each measurement is a fresh process (PYTHONPATH = its checkout) timing at
least ``--inner`` runs and ``--min-s`` seconds and keeping their median; the two checkouts
alternate A B A B, ``--repeats`` processes each. Prints the medians, the real-time factors
(sim time / wall time) and new/old (target: each built-in's real-time factor within 5 % of the
old kernel's), the median and range of the ratios of adjacent A B pairs, and new/old over
the quiet processes alone: those during whose timed runs other processes used less than 0.15
of a CPU (/proc/stat; on a 2-CPU machine a busy other CPU makes a run 1.4x slower, so each
process first waits up to ``--quiet-wait-s`` for a quiet moment). The verdict takes the quiet
ratio when each side has 3 quiet processes or more, else the ratio of all the medians.
``--span N`` times the runs in ``Run.advance`` calls of N samples instead (lab tune's Scorer
advances 1000 at a time). Without a baseline checkout it prints this checkout's figures alone.

Plain Python: the Python loop over the jitted rig steps (``Run.advance`` for a plain
``lab.Controller``) with a trivial proportional controller (bench/plain_controller.py) and
examples/controllers/sliding_mode.py's SlidingMode, against the kernel path (pid), in us per
sample; pid's kernel driven through the same Python loop (the same samples: the loop's own
cost); and each step() alone, in us per call, on the inputs of a pid run.

Realtime (``--realtime N``): N rounds of `lab up --mode realtime --no-record` per controller
of ``--realtime-controllers`` (fpid, SlidingMode, the proportional one), interleaved, and the
proportional one spinning each ``--spin-us`` in its step: late commands (over the device's
0.8 ms deadline) per sample, median over the rounds. A step over ``[run] step_budget`` (0.5 ms)
``overruns`` (5) times in a row hands the run over to ``[run] fallback``: such runs are marked
and left out of the medians while a round without one is there.

    python bench/controller_speed.py [--baseline-checkout PATH] [--repeats 5] [--inner 3]
        [--min-s 0.5] [--quiet-wait-s 5] [--trajectory circle] [--duration S] [--span N]
        [--controllers pid,fpid,fn] [--models full,reduced] [--python-duration 10]
        [--realtime 0] [--realtime-duration 10] [--spin-us 100,300] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from harness import ROOT, emit, lab_env, row

BENCH = Path(__file__).resolve().parent
BUILTINS = ("pid", "fpid", "fn")
MODELS = ("full", "reduced")
TARGET = 0.05  # each built-in's real-time factor within 5 % of the old kernel's
QUIET = 0.15  # a measurement is quiet if other processes used less than this of a CPU
TICK = os.sysconf("SC_CLK_TCK")
SLIDING = ROOT / "examples" / "controllers" / "sliding_mode.py"
PROPORTIONAL = BENCH / "plain_controller.py"


# ---- the workers: one process each, in the checkout on PYTHONPATH ------------------------


def _lab_from(checkout: str) -> None:
    """Exit unless ``lab`` is imported from ``checkout`` (PYTHONPATH before the venv's lab)."""
    import lab

    where = Path(lab.__file__).resolve()
    if not where.is_relative_to(Path(checkout).resolve()):
        sys.exit(f"controller_speed: lab imported from {where}, not from {checkout}")


def _busy_s() -> float:
    """CPU seconds the whole machine has been busy (all CPUs, /proc/stat), 0 elsewhere."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return 0.0
    user, nice, system, _idle, _iowait, irq, softirq, steal = map(int, fields[:8])
    return (user + nice + system + irq + softirq + steal) / TICK


def _others_load(seconds: float) -> float:
    """How many CPUs other processes kept busy over the next ``seconds`` (this one sleeps)."""
    b0, t0 = _busy_s(), time.perf_counter()
    time.sleep(seconds)
    return max(0.0, _busy_s() - b0) / (time.perf_counter() - t0)


def _wait_quiet(limit_s: float) -> None:
    """Wait (up to ``limit_s``) for a 0.2 s stretch in which other processes used less than
    QUIET of a CPU: the two CPUs of this machine slow each other down (a busy one makes a run
    on the other 1.4x slower), so a run started in a quiet moment is more often a quiet run."""
    until = time.monotonic() + limit_s
    while time.monotonic() < until and _others_load(0.2) >= QUIET:
        pass


def _worker_kernel(args: argparse.Namespace) -> dict:
    """Per-sample us of ``--inner`` timed simulate runs of one built-in on one model."""
    import numpy as np

    from lab import runplan
    from lab.core import loop

    p = runplan.plan(args.controller, args.trajectory, args.model, args.duration, None)
    rig_params, n = p.config.rig, len(p.reference)
    old = hasattr(p, "kind")  # the shared kernel (602c9a9): Run(rig, controllers, kind, ...)
    loop.warm_up(rig_params, p.config.controllers if old else p.controller.make())
    span = args.span or n

    def timed() -> tuple[float, Any]:
        """One run timed as `lab sim` times simulate (a Run, then one advance; the new API's
        controller made before the clock, as `lab sim` does), or in advances of ``--span``
        samples (as lab tune's Scorer)."""
        c = None if old else p.controller.make()
        t1 = time.perf_counter()
        if old:
            run = loop.Run(rig_params, p.config.controllers, p.kind, p.reference, p.dt)
        else:
            run = loop.Run(rig_params, c, p.reference, p.dt)
        while run.done < n:
            run.advance(run.done + span)
        return time.perf_counter() - t1, run.result

    timed()  # untimed: the first call's dispatch, page faults
    _wait_quiet(args.quiet_wait_s)
    us = []
    b0, c0, t0 = _busy_s(), time.process_time(), time.perf_counter()
    while len(us) < args.inner or sum(us) * n * 1e-6 < args.min_s:
        seconds, result = timed()
        us.append(seconds / n * 1e6)
    wall, own = time.perf_counter() - t0, time.process_time() - c0
    # the CPUs other processes kept busy meanwhile (None: too short for /proc/stat's ticks)
    others = max(0.0, _busy_s() - b0 - own) / wall if wall >= 0.25 else None
    err = np.abs(result.error_deg).max(axis=0)
    # what one Run.advance costs on top of its samples: advances of none
    run = loop.Run(
        *((rig_params, p.config.controllers, p.kind) if old else (rig_params, p.controller.make())),
        p.reference,
        p.dt,
    )
    calls = []
    for _ in range(300):
        t1 = time.perf_counter()
        run.advance(0)
        calls.append(time.perf_counter() - t1)
    return {
        "us": us,
        "others": others,
        "samples": n,
        "max_error_deg": [float(e) for e in err],
        "call_us": statistics.median(calls) * 1e6,
    }


def _worker_python(args: argparse.Namespace) -> dict:
    """Per-sample us of the kernel path and of the Python loop with each plain controller,
    and each step() alone, on one model."""
    import numpy as np
    from plain_controller import Proportional

    import lab
    from lab import plugins, runplan
    from lab.core import loop
    from lab.core.units import DEG_PER_RAD

    class ViaPython(lab.Controller):
        """A kernel controller seen as a plain one: the Python loop, the same samples."""

        name = "via_python"

        def __init__(self, inner: lab.KernelController) -> None:
            self.inner, self.telemetry = inner, inner.telemetry
            super().__init__()

        def reset(self, duty0: np.ndarray) -> None:
            self.inner.reset(duty0)

        def step(self, measured_deg, reference_deg, dt):
            duty = self.inner.step(measured_deg, reference_deg, dt)
            self.terms = self.inner.terms
            return duty

    p = runplan.plan("pid", args.trajectory, args.model, args.duration, None)
    rig_params, ref, dt, n = p.config.rig, p.reference, p.dt, len(p.reference)
    makers = {
        "pid": p.controller.make,
        "pid_via_python": lambda: ViaPython(p.controller.make()),
        "proportional": Proportional,
    }
    if SLIDING.is_file():
        makers["sliding_mode"] = plugins.resolve(f"{SLIDING}:SlidingMode").cls
    for make in makers.values():
        loop.warm_up(rig_params, make())
    loop.simulate(rig_params, makers["pid"](), ref, dt)  # untimed
    sample_us: dict[str, list[float]] = {name: [] for name in makers}
    step_us: dict[str, list[float]] = {name: [] for name in makers if name != "pid_via_python"}
    duty = {}
    for _ in range(args.inner):  # the controllers in turn, each run
        _wait_quiet(args.quiet_wait_s)
        for name, make in makers.items():
            c = make()
            t0 = time.perf_counter()
            result = loop.simulate(rig_params, c, ref, dt)
            sample_us[name].append((time.perf_counter() - t0) / n * 1e6)
            duty[name] = result.duty
    pid_run = loop.simulate(rig_params, makers["pid"](), ref, dt)
    measured = np.ascontiguousarray(pid_run.measured * DEG_PER_RAD)
    reference = np.ascontiguousarray(ref.angle * DEG_PER_RAD)
    for _ in range(args.inner):
        _wait_quiet(args.quiet_wait_s)
        for name in step_us:
            c = makers[name]()
            step = c.step
            t0 = time.perf_counter()
            for k in range(n):
                step(measured[k], reference[k], dt)
            step_us[name].append((time.perf_counter() - t0) / n * 1e6)
    return {
        "samples": n,
        "sample_us": {k: statistics.median(v) for k, v in sample_us.items()},
        "step_us": {k: statistics.median(v) for k, v in step_us.items()},
        "same_samples": bool(np.array_equal(duty["pid"], duty["pid_via_python"])),
    }


def _worker(args: argparse.Namespace) -> None:
    _lab_from(args.checkout)
    out = _worker_kernel(args) if args.worker == "kernel" else _worker_python(args)
    sys.stdout.write(json.dumps(out) + "\n")


# ---- the parent -----------------------------------------------------------------------


def _spawn(checkout: Path, args: argparse.Namespace, *extra: str) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--checkout", str(checkout)]
    cmd += ["--trajectory", args.trajectory, "--inner", str(args.inner)]
    cmd += ["--min-s", str(args.min_s), "--quiet-wait-s", str(args.quiet_wait_s)]
    cmd += ["--span", str(args.span), *extra]
    env = lab_env()
    paths = [str(checkout), *os.environ.get("PYTHONPATH", "").split(os.pathsep)]
    env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    done = subprocess.run(cmd, cwd=checkout, env=env, stdout=subprocess.PIPE, text=True)
    if done.returncode != 0:
        sys.exit(f"controller_speed: the worker in {checkout} exited with {done.returncode}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def kernels(args: argparse.Namespace) -> list[dict]:
    """Each built-in on each model: per-process medians (us per sample) of each checkout."""
    sides = {"new": ROOT}
    if args.baseline_checkout is not None:
        sides["old"] = args.baseline_checkout
    out = []
    for model in args.models:
        for name in args.controllers:
            extra = ["--worker", "kernel", "--controller", name, "--model", model]
            if args.duration is not None:
                extra += ["--duration", str(args.duration)]
            runs: dict[str, list[float]] = {side: [] for side in sides}
            calls: dict[str, list[float]] = {side: [] for side in sides}
            others: dict[str, list[float | None]] = {side: [] for side in sides}
            errs: dict[str, list[float]] = {}
            for _ in range(args.repeats):  # A B A B
                for side, checkout in sides.items():
                    got = _spawn(checkout, args, *extra)
                    runs[side].append(statistics.median(got["us"]))
                    others[side].append(got["others"])
                    calls[side].append(got["call_us"])
                    errs[side], samples = got["max_error_deg"], got["samples"]
                    print(
                        f"  {name} {model} {side}: {runs[side][-1]:.3f} us, "
                        f"others {got['others'] or 0:.2f} CPU ({len(got['us'])} runs)",
                        file=sys.stderr,
                    )
            quiet = {
                side: [
                    u
                    for u, o in zip(runs[side], others[side], strict=True)
                    if o is not None and o < QUIET
                ]
                for side in sides
            }
            out.append(
                {
                    "controller": name,
                    "model": model,
                    "samples": samples,
                    "us": {side: statistics.median(v) for side, v in runs.items()},
                    "quiet_us": {s: statistics.median(v) if v else None for s, v in quiet.items()},
                    "quiet_runs": {side: len(v) for side, v in quiet.items()},
                    "call_us": {side: statistics.median(v) for side, v in calls.items()},
                    "runs": runs,
                    "others": others,
                    "max_error_deg": errs,
                }
            )
    return out


def python_budget(args: argparse.Namespace) -> dict:
    out = {}
    for model in args.models:
        extra = ["--worker", "python", "--model", model]
        out[model] = _spawn(ROOT, args, *extra, "--duration", str(args.python_duration))
    return out


def _lab_up(spec: str, args: argparse.Namespace, config: Path | None) -> dict:
    from pingpong import free_port

    _wait_quiet(args.quiet_wait_s)
    cmd = [sys.executable, "-m", "lab", "up", "--controller", spec, "--mode", "realtime"]
    cmd += ["--duration", str(args.realtime_duration), "--no-record", "--json"]
    cmd += ["--rig", f"bench-cs-{os.getpid()}", "--listen", f"tcp/127.0.0.1:{free_port()}"]
    cmd += ["--config", str(config)] if config is not None else []
    with tempfile.TemporaryFile("w+") as err:
        done = subprocess.run(cmd, cwd=ROOT, env=lab_env(), stdout=subprocess.PIPE, stderr=err)
        err.seek(0)
        tail = err.read()[-2000:]
    if done.returncode not in (0, 1) or not done.stdout.strip():  # 1: a fault, a fallback
        sys.stderr.write(tail)
        sys.exit(f"controller_speed: lab up -c {spec} exited with {done.returncode}")
    out = json.loads(done.stdout.decode().strip().splitlines()[-1])
    loop = out["loop"]
    return {
        "faults": out.get("faults", []),  # e.g. the controller overran and the fallback took over
        "late": loop["late_commands"] / loop["samples"],
        "missing": loop["missing_commands"] / loop["samples"],
        "p50_us": loop["latency_p50_us"],
        "p99_us": loop["latency_p99_us"],
        "controller_p50_us": loop["path"]["controller_p50_us"],
        "controller_p99_us": loop["path"]["controller_p99_us"],
    }


def realtime(args: argparse.Namespace, tmp: Path) -> dict[str, dict]:
    """Late commands etc. of `lab up` per controller, median over ``--realtime`` rounds."""
    cases: dict[str, tuple[str, Path | None]] = {}
    for spec in args.realtime_controllers:
        path = spec.rpartition(":")[0]
        if path and not (ROOT / path).is_file():
            print(f"controller_speed: no {path}, skipped", file=sys.stderr)
            continue
        cases[spec.rpartition(":")[2] or spec] = (spec, None)
    for spin in args.spin_us:
        config = tmp / f"spin{spin:g}.toml"
        config.write_text(f"[controllers.proportional]\nspin_us = {spin}\n")
        cases[f"Proportional, spin {spin:g} us"] = (f"{PROPORTIONAL}:Proportional", config)
    runs: dict[str, list[dict]] = {name: [] for name in cases}
    for _ in range(args.realtime):
        for name, (spec, config) in cases.items():
            runs[name].append(_lab_up(spec, args, config))
            print(f"  lab up {name}: late {runs[name][-1]['late']:.2%}", file=sys.stderr)
    out = {}
    for name, rs in runs.items():
        clean = [r for r in rs if not r["faults"]] or rs  # a fallback's run is another's after
        out[name] = {
            **{k: statistics.median(r[k] for r in clean) for k in rs[0] if k != "faults"},
            "late_runs": [r["late"] for r in rs],
            "fell_back": [bool(r["faults"]) for r in rs],
            "faults": [f for r in rs for f in r["faults"]],
        }
    return out


def _quiet_ratio(r: dict) -> float | None:
    """new/old real-time factor over the quiet processes, if each side had 3 or more."""
    if min(r["quiet_runs"].values()) < 3:
        return None
    return r["quiet_us"]["old"] / r["quiet_us"]["new"]


def _quiet_note(r: dict) -> str:
    quiet = _quiet_ratio(r)
    return "" if quiet is None else f" (quiet runs {quiet:.3f}x)"


def _rtf(us: float) -> float:
    return 1e3 / us  # 1 ms samples


def rows(k: list[dict], py: dict, rt: dict) -> list[dict[str, str]]:
    out = []
    for r in k:
        new, old = r["us"]["new"], r["us"].get("old")
        out.append(
            row(
                f"lab sim -c {r['controller']}, {r['model']} model: real-time factor (own kernel)",
                f"{_rtf(new):.1f}x",
                "" if old is None else f"{_rtf(old):.1f}x shared kernel",
                "" if old is None else f"{old / new:.3f}x" + _quiet_note(r),
            )
        )
    for model, m in py.items():
        kernel = m["sample_us"]["pid"]
        for name in ("proportional", "sliding_mode"):
            if name in m["sample_us"]:
                out.append(
                    row(
                        f"plain-Python {name} in lab sim, {model} model: us per sample "
                        f"(its step() alone {m['step_us'][name]:.1f} us)",
                        f"{m['sample_us'][name]:.1f} us",
                        f"pid kernel path {kernel:.2f} us",
                        f"{m['sample_us'][name] / kernel:.1f}x",
                    )
                )
    fpid = rt.get("fpid")
    for name, r in rt.items():
        if name != "fpid":
            out.append(
                row(
                    f"lab up -c {name}, realtime: commands over 0.8 ms",
                    f"{r['late']:.1%}"
                    + (f" ({sum(r['fell_back'])} fell back)" if any(r["fell_back"]) else ""),
                    "" if fpid is None else f"fpid {fpid['late']:.1%}",
                    "" if not fpid or not fpid["late"] else f"{r['late'] / fpid['late']:.2f}x",
                )
            )
    return out


def report(args: argparse.Namespace, k: list[dict], py: dict, rt: dict) -> None:
    if k:
        dur = "whole" if args.duration is None else f"{args.duration:g} s of the"
        print(
            "kernels: loop.simulate as `lab sim` times it"
            + (f" (in Run.advance spans of {args.span} samples)" if args.span else "")
            + f", {dur} {args.trajectory}, median of "
            f"{args.repeats} processes per checkout (each the median of >= {args.inner} runs "
            f"and >= {args.min_s:g} s)"
        )
        if args.baseline_checkout is not None:
            print(f"new: {ROOT}; old: {args.baseline_checkout}; interleaved A B A B")
        print(
            f"quiet: the processes during whose runs the others used < {QUIET:g} of a CPU "
            "(the two CPUs slow each other down); call us: one Run.advance of no samples, "
            "new/old"
        )
        print(
            f"{'controller':10} {'model':8} {'new us':>8} {'old us':>8} {'new RTF':>9} "
            f"{'old RTF':>9} {'new/old':>8} {'pairs: median, min..max':>24} "
            f"{'quiet: n, new/old':>18} {'call us':>11}  verdict"
        )
        for r in k:
            new, old = r["us"]["new"], r["us"].get("old")
            line = f"{r['controller']:10} {r['model']:8} {new:8.3f} "
            if old is None:
                print(
                    line
                    + f"{'':>8} {_rtf(new):8.1f}x  (advance() call {r['call_us']['new']:.0f} us)"
                )
                continue
            call = f"{r['call_us']['new']:.0f}/{r['call_us']['old']:.0f}"
            pairs = [o / n for n, o in zip(r["runs"]["new"], r["runs"]["old"], strict=True)]
            ratio, quiet = old / new, _quiet_ratio(r)
            counts = f"{r['quiet_runs']['new']}/{r['quiet_runs']['old']}"
            quiet_s = "" if quiet is None else f"{quiet:.3f}"
            basis = ratio if quiet is None else quiet
            verdict = "within 5 %" if basis >= 1 - TARGET else "MISSED (slower by more than 5 %)"
            verdict += " (all)" if quiet is None else " (quiet)"
            e_new, e_old = r["max_error_deg"]["new"], r["max_error_deg"]["old"]
            pairs_e = (f"{a:.4f}/{b:.4f}" for a, b in zip(e_new, e_old, strict=True))
            same = "" if e_new == e_old else f"  max |e| new/old {' '.join(pairs_e)} deg"
            print(
                line + f"{old:8.3f} {_rtf(new):8.1f}x {_rtf(old):8.1f}x {ratio:8.3f} "
                f"{statistics.median(pairs):11.3f}, {min(pairs):5.3f}..{max(pairs):5.3f} "
                f"{counts:>11}, {quiet_s:>5} {call:>11}  {verdict}{same}"
            )
    if py:
        print(
            f"\nplain Python: {args.python_duration:g} s of the {args.trajectory}, median of "
            f"{args.inner} runs, us"
        )
        print(
            f"{'model':8} {'controller':16} {'per sample':>11} {'step() alone':>13}  vs pid kernel"
        )
        for model, m in py.items():
            kernel = m["sample_us"]["pid"]
            for name, us in m["sample_us"].items():
                step = m["step_us"].get(name)
                step_s = "" if step is None else f"{step:.2f}"
                ratio = "" if name == "pid" else f"{us / kernel:.1f}x, +{us - kernel:.1f} us"
                print(f"{model:8} {name:16} {us:11.2f} {step_s:>13}  {ratio}")
            if not m["same_samples"]:
                print(f"{model:8} (pid through the Python loop gave other duties)")
    if rt:
        print(
            f"\nrealtime: lab up --mode realtime --duration {args.realtime_duration:g} "
            f"--no-record, median of {args.realtime} rounds (of those without a fallback, if "
            "any: * ran into one, which then ran the rest)"
        )
        print(
            f"{'controller':28} {'late':>7} {'missing':>8} {'p50 us':>7} {'p99 us':>7} "
            f"{'ctl p50':>8} {'ctl p99':>8}  late per run"
        )
        for name, r in rt.items():
            runs = " ".join(
                f"{x:.1%}" + ("*" if fell else "")
                for x, fell in zip(r["late_runs"], r["fell_back"], strict=True)
            )
            print(
                f"{name:28} {r['late']:7.1%} {r['missing']:8.1%} {r['p50_us']:7.0f} "
                f"{r['p99_us']:7.0f} {r['controller_p50_us']:8.0f} {r['controller_p99_us']:8.0f}"
                f"  {runs}"
            )
            for fault in r["faults"]:
                print(f"{'':28} fault: {fault}")


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def _names(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-checkout", type=Path, default=None, help="old checkout")
    parser.add_argument("--repeats", type=int, default=5, help="processes per checkout")
    parser.add_argument("--inner", type=int, default=3, help="timed runs per process, at least")
    parser.add_argument(
        "--min-s", type=float, default=0.5, help="and at least this long timed per process, s"
    )
    parser.add_argument(
        "--quiet-wait-s",
        type=float,
        default=5.0,
        help="each process waits up to this long for a quiet moment before timing (0: none)",
    )
    parser.add_argument("--trajectory", default="circle")
    parser.add_argument(
        "--span",
        type=int,
        default=0,
        help="kernels: samples per Run.advance (lab tune's Scorer: 1000); 0: one, as lab sim",
    )
    parser.add_argument("--duration", type=float, default=None, help="sim s (default: all)")
    parser.add_argument("--controllers", type=_names, default=list(BUILTINS))
    parser.add_argument("--models", type=_names, default=list(MODELS))
    parser.add_argument("--python-duration", type=float, default=10.0, help="sim s, 0: skip")
    parser.add_argument("--realtime", type=int, default=0, help="lab up rounds (0: none)")
    parser.add_argument("--realtime-duration", type=float, default=10.0)
    parser.add_argument(
        "--realtime-controllers",
        type=_names,
        default=[
            "fpid",
            "examples/controllers/sliding_mode.py:SlidingMode",
            "bench/plain_controller.py:Proportional",
        ],
    )
    parser.add_argument("--spin-us", type=_floats, default=[], help="e.g. 100,300")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    # a worker's (one measurement in the checkout on PYTHONPATH)
    parser.add_argument("--worker", choices=("kernel", "python"), help=argparse.SUPPRESS)
    parser.add_argument("--checkout", help=argparse.SUPPRESS)
    parser.add_argument("--controller", help=argparse.SUPPRESS)
    parser.add_argument("--model", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker is not None:
        _worker(args)
        return
    if args.baseline_checkout is not None:
        args.baseline_checkout = args.baseline_checkout.resolve()
        if not (args.baseline_checkout / "lab" / "__init__.py").is_file():
            sys.exit(f"controller_speed: {args.baseline_checkout} is not a checkout of lab")
    k = kernels(args) if args.controllers else []
    py = python_budget(args) if args.python_duration > 0 else {}
    with tempfile.TemporaryDirectory(prefix="lab-bench-cs-") as tmp:
        rt = realtime(args, Path(tmp)) if args.realtime > 0 else {}
    if args.json:
        emit(rows(k, py, rt), kernels=k, python=py, realtime=rt)
        return
    report(args, k, py, rt)


if __name__ == "__main__":
    main()
