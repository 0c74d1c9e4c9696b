"""The realtime loop with two triggers active against the same run recorded whole, side by side.

Runs realtime `lab up -c fpid` on the circle, A B A B: recorded whole (the baseline), and
recorded as windows around two triggers (``--trigger 'abs(arm_err_deg) > 0.5' --trigger
limit``), whose conditions the recorder evaluates on the batches it takes. Prints, per pair,
the share of late commands and the state->command p99, and the medians' ratio (triggers over
whole): the issue's target is late commands within 10 %, the loop untouched.

    python bench/trigger_loop.py [--duration 20] [--pairs 3] [--json]
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from harness import ab_arguments, emit, lab_env, row

TRIGGERS = ("--trigger", "abs(arm_err_deg) > 0.5", "--trigger", "limit")


def _up(args: list[str], env: dict[str, str], port: int, folder: Path) -> tuple[float, float]:
    """One run's share of late commands and its state->command p99 (us)."""
    argv = [sys.executable, "-m", "lab", "up", "-c", "fpid", "--mode", "realtime", "--json"]
    argv += ["--rig", f"bench{port}", "--listen", f"tcp/127.0.0.1:{port}"]
    argv += ["--record", str(folder / f"run{port}.mcap"), *args]
    out = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"lab up {' '.join(args)} exited {out.returncode}: {out.stderr[-300:]}")
    loop = json.loads(out.stdout)["loop"]
    return (loop["late_commands"] or 0) / loop["samples"], loop["latency_p99_us"] or 0.0


def main() -> None:
    a = ab_arguments(__doc__, 20.0, 3)
    env = lab_env()
    common = ["--duration", repr(a.duration)]
    whole, triggered = [], []
    with tempfile.TemporaryDirectory(prefix="lab-trigger-bench-") as tmp:
        for i in range(a.pairs):
            whole.append(_up(common, env, 27900 + 4 * i, Path(tmp)))
            triggered.append(_up([*common, *TRIGGERS], env, 27902 + 4 * i, Path(tmp)))
    late_w, late_t = (statistics.median(f[0] for f in runs) for runs in (whole, triggered))
    p99_w, p99_t = (statistics.median(f[1] for f in runs) for runs in (whole, triggered))
    ratio = f"{late_t / late_w:.2f}x" if late_w > 0 else "n/a (whole: none late)"
    rows = [
        row(
            "late commands, two triggers vs recorded whole", f"{late_t:.2%}", f"{late_w:.2%}", ratio
        ),
        row(
            "state->command p99 (us), two triggers vs whole",
            f"{p99_t:.0f}",
            f"{p99_w:.0f}",
            f"{p99_t / p99_w:.2f}x" if p99_w else "n/a",
        ),
    ]
    if a.json:
        emit(rows, whole=whole, triggered=triggered)
        return
    for i, (w, t) in enumerate(zip(whole, triggered)):
        print(f"pair {i}: whole {w[0]:.2%} late, p99 {w[1]:.0f} us; "
              f"triggers {t[0]:.2%} late, p99 {t[1]:.0f} us")  # fmt: skip
    for r in rows:
        print(f"{r['what']}: {r['lab']} vs {r['baseline']} = {r['ratio']}")


if __name__ == "__main__":
    main()
