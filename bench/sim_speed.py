"""Real-time factor of `lab sim` on the 120 s Table 3 run with FN, for each rig model.

Runs `lab sim --json` (this interpreter's lab) (compilation excluded: it warms up first) a few times
per model and prints the median real-time factor (sim time / wall time). Beside it, as the
baseline, it runs the very same kernels interpreted (NUMBA_DISABLE_JIT=1) on a short
stretch, and prints how many times faster the compiled loop is.

Targets (issue 2): full model >= 20x real time, reduced >= 200x.

    python bench/sim_speed.py [--repeats 3] [--baseline-s 0.3] [--duration S] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from harness import emit, row

TARGETS = {"full": 20.0, "reduced": 200.0}


def realtime_factor(model: str, duration: float | None, env: dict[str, str]) -> float:
    cmd = [
        sys.executable,
        "-m",
        "lab",
        "sim",
        "--controller",
        "fn",
        "--trajectory",
        "steps",
        "--model",
        model,
        "--json",
    ]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    return float(json.loads(out)["realtime_factor"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--baseline-s", type=float, default=0.3, help="sim seconds of the interpreted run"
    )
    parser.add_argument("--duration", type=float, default=None, help="sim s (default: all 120)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    jit_env = dict(os.environ)
    plain_env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    factors = {}
    for model in TARGETS:
        jit = [realtime_factor(model, args.duration, jit_env) for _ in range(args.repeats)]
        factors[model] = (
            statistics.median(jit),
            realtime_factor(model, args.baseline_s, plain_env),
        )
    if args.json:
        rows = [
            row(
                f"lab sim real-time factor, {model} model",
                f"{rtf:.1f}x",
                f"{plain:.3f}x interpreted",
                f"{rtf / plain:.0f}x",
            )
            for model, (rtf, plain) in factors.items()
        ]
        emit(rows, realtime_factor={m: f[0] for m, f in factors.items()})
        return
    print(f"lab sim --controller fn --trajectory steps, median of {args.repeats} runs")
    print(
        f"{'model':8} {'real-time factor':>17} {'target':>7} {'interpreted':>12} "
        f"{'jit / interpreted':>18}"
    )
    for model, (rtf, plain) in factors.items():
        target = TARGETS[model]
        verdict = "met" if rtf >= target else "MISSED"
        print(
            f"{model:8} {rtf:16.1f}x {target:6.0f}x {plain:11.3f}x {rtf / plain:17.0f}x  {verdict}"
        )


if __name__ == "__main__":
    main()
