"""How long a short `lab up` takes from launch to exit, against `lab sim` of the same run.

`lab up` starts the hub and a process per daemon: each imports lab, plans the run, loads its
kernels from numba's cache, opens its session and waits for its peers before the run, and
is reaped after it. `lab sim` does the run in one process (imports, plan, kernels, run), so
the ratio is what distribution costs a run before and after its samples. The runs alternate
A B A B; medians of the wall times.

    python bench/startup.py [--pairs 5] [--duration 0.5] [--json]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time

from harness import ROOT, ab_arguments, emit, lab_env, row
from pingpong import free_port


def wall(cmd: list[str]) -> float:
    """Seconds from launch to exit of ``cmd`` (a lab command); exits if it fails."""
    began = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, env=lab_env(), capture_output=True, check=False)
    if done.returncode != 0:
        sys.exit(f"bench: {' '.join(cmd[2:])} exited with {done.returncode}: {done.stderr[-400:]}")
    return time.perf_counter() - began


def main() -> None:
    args = ab_arguments(__doc__ or "", 0.5, 5)
    lab = [sys.executable, "-m", "lab"]
    run = ["-c", "pid", "--duration", str(args.duration)]
    walls: dict[str, list[float]] = {"up": [], "up_record": [], "sim": []}
    with tempfile.TemporaryDirectory(prefix="startup-") as tmp:
        for k in range(args.pairs):
            rig = ["--rig", f"bench-start-{os.getpid()}", "--listen"]
            walls["up"].append(
                wall([*lab, "up", *run, *rig, f"tcp/127.0.0.1:{free_port()}", "--no-record"])
            )
            record = ["--record", f"{tmp}/run{k}.mcap"]
            walls["up_record"].append(
                wall([*lab, "up", *run, *rig, f"tcp/127.0.0.1:{free_port()}", *record])
            )
            walls["sim"].append(wall([*lab, "sim", *run]))
    up, up_record, sim = (statistics.median(walls[n]) for n in ("up", "up_record", "sim"))
    what = f"lab up -c pid, {args.duration:g} s realtime: launch to exit"
    base = f"lab sim {sim:.2f} s"
    rows = [
        row(f"{what}, --no-record", f"{up:.2f} s", base, f"{up / sim:.1f}x"),
        row(f"{what}, recording", f"{up_record:.2f} s", base, f"{up_record / sim:.1f}x"),
    ]
    if args.json:
        emit(rows, walls=walls)
        return
    for r in rows:
        print(f"{r['what']}: {r['lab']} against {r['baseline']} ({r['ratio']})")
    each = (f"{n} {', '.join(f'{w:.2f}' for w in v)}" for n, v in walls.items())
    print("each run, s: " + "; ".join(each))


if __name__ == "__main__":
    main()
