"""Realtime vs lockstep: the default run (`lab up --controller fpid`, the circle) both ways.

Lockstep is deterministic (it equals `lab sim` bit for bit), so it is the baseline: the
script prints each tracking metric of the realtime run as a ratio to the lockstep run's
(target, issue 3: within 10 %), and the realtime loop's figures measured at the device
(late and missing commands, state-to-command latency p50/p99).

    python bench/realtime_fidelity.py [--controller fpid] [--duration S] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from pingpong import free_port


def run(mode: str, controller: str, duration: float | None, port: int, out: Path) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "lab",
        "up",
        "--controller",
        controller,
        "--mode",
        mode,
        "--listen",
        f"tcp/127.0.0.1:{port}",
        "--json",
        "--record",
        str(out / f"{mode}.mcap"),
    ]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="fpid")
    parser.add_argument(
        "--duration", type=float, default=None, help="s of sim (default: the whole circle)"
    )
    parser.add_argument(
        "--repeats", type=int, default=1, help="realtime runs; the median ratio is printed"
    )
    parser.add_argument("--port", type=int, default=None, help="hub port (default: a free one)")
    args = parser.parse_args()
    if args.port is None:
        args.port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        base = run("lockstep", args.controller, args.duration, args.port, Path(tmp))
        runs = [
            run("realtime", args.controller, args.duration, args.port, Path(tmp))
            for _ in range(args.repeats)
        ]
    print(
        f"lab up --controller {args.controller} on the circle, {base['samples']} samples; "
        f"lockstep took {base['wall_s']:.1f} s, "
        f"realtime {statistics.median(r['wall_s'] for r in runs):.1f} s"
    )
    print(f"{'joint':6} {'metric':18} {'lockstep':>9} {'realtime':>9} {'ratio':>6}")
    worst = 0.0
    for joint, metrics in base["metrics"].items():
        for name, value in metrics.items():
            ratio = statistics.median(r["metrics"][joint][name] / value for r in runs)
            rt = statistics.median(r["metrics"][joint][name] for r in runs)
            worst = max(worst, abs(ratio - 1))
            print(f"{joint:6} {name:18} {value:9.3f} {rt:9.3f} {ratio:6.3f}")
    loop = runs[len(runs) // 2]["loop"]
    print(
        f"realtime loop: {loop['late_commands']} late, "
        f"{loop['missing_commands']} missing of {loop['samples']}; "
        f"latency p50 {loop['latency_p50_us']:.0f} us, p99 {loop['latency_p99_us']:.0f} us"
    )
    verdict = "met" if worst <= 0.1 else "MISSED"
    print(f"largest deviation from lockstep: {100 * worst:.1f} % (target <= 10 %): {verdict}")


if __name__ == "__main__":
    main()
