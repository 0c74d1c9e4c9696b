"""Lockstep's pace against the transport's: steps/s of `lab up --mode lockstep` against the
bare back-to-back zenoh ping-pong's round trips/s, on the CPUs the lab's loop pair ran on.

Each lockstep step is one round trip (state out, command back) plus the lab's work, so the
ratio is the share of the transport's pace the lab keeps (issue 7's target: at least 0.5x).

    python bench/loop_lockstep.py [--duration 10] [--baseline-s 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from harness import ROOT, emit, lab_env, row
from pingpong import free_port, measure

from lab import config

PAIR = ("device", "controller")


def lockstep(duration: float) -> dict:
    """One `lab up --mode lockstep` run on the circle, recording into a temp dir: its JSON."""
    with tempfile.TemporaryDirectory(prefix="loop-ls-") as tmp:
        cmd = [sys.executable, "-m", "lab", "up", "--controller", "fpid", "--mode", "lockstep"]
        cmd += ["--duration", str(duration), "--rig", f"bench-ls-{os.getpid()}", "--json"]
        cmd += ["--listen", f"tcp/127.0.0.1:{free_port()}", "--record", f"{tmp}/run.mcap"]
        env = lab_env()
        done = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, check=False)
    if done.returncode != 0 or not done.stdout.strip():
        sys.exit(f"bench: lab up --mode lockstep exited with {done.returncode}")
    return json.loads(done.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="sim s of the lab run")
    parser.add_argument("--baseline-s", type=float, default=3.0, help="s of the ping-pong")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    lab = lockstep(args.duration)
    placed = lab.get("placement") or {}
    cpus = sorted({c for n in PAIR for c in (placed.get(n) or {}).get("cpus") or []})
    pp = measure(args.baseline_s, 0.0, cpus or None, lowlatency=config.load().bus.lowlatency)
    steps = lab["samples"] / lab["wall_s"]
    ratio = steps / pp["round_trips_per_s"]
    if args.json:
        what = f"lab up --mode lockstep, {args.duration:g} s: steps/s"
        base = f"ping-pong {pp['round_trips_per_s']:.0f} round trips/s"
        emit([row(what, f"{steps:.0f}", base, f"{ratio:.2f}x")], steps_per_s=steps, pingpong=pp)
        return
    print(
        f"lab up --mode lockstep (fpid, circle, {args.duration:g} s, recording): "
        f"{lab['samples']} steps in {lab['wall_s']:.1f} s, {steps:.0f} steps/s"
    )
    print(
        f"bare ping-pong back to back on CPUs {cpus or 'any'}: "
        f"{pp['round_trips_per_s']:.0f} round trips/s; lab / bare {ratio:.2f}x "
        f"(target >= 0.5x: {'met' if ratio >= 0.5 else 'MISSED'})"
    )


if __name__ == "__main__":
    main()
