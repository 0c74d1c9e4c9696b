"""The loop through the emulated CANopen drives against the direct simulated rig, side by side.

Starts `lab emulate canopen` once (its own multicast group, hop limit 0), then runs realtime
`lab up -c fpid --no-record` on the circle, A B A B: the direct rig (the excavator plant) and
the same rig behind the drives (``--plant canopen``). Prints, per pair, each joint's max |e|
and the share of late commands, and the medians' ratios (canopen over direct): the issue's
targets are max |e| within 10 % on both joints and late commands at most 2x.

    python bench/canopen_loop.py [--duration 40] [--pairs 2] [--json]
"""

from __future__ import annotations

import json
import random
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from harness import ab_arguments, emit, lab_env, row

EMULATOR_S = 60.0


def _up(args: list[str], env: dict[str, str], port: int) -> dict:
    argv = [sys.executable, "-m", "lab", "up", "-c", "fpid", "--no-record", "--json"]
    argv += ["--rig", f"bench{port}", "--listen", f"tcp/127.0.0.1:{port}", *args]
    out = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"lab up {' '.join(args)} exited {out.returncode}: {out.stderr[-300:]}")
    return json.loads(out.stdout)


def _figures(out: dict) -> tuple[float, float, float]:
    m, loop = out["metrics"], out["loop"]
    late = (loop["late_commands"] or 0) / loop["samples"]
    return m["boom"]["max_abs_error_deg"], m["arm"]["max_abs_error_deg"], late


def main() -> None:
    a = ab_arguments(__doc__, 40.0, 2)
    env = lab_env()
    group = f"239.{random.randrange(1, 255)}.{random.randrange(255)}.{random.randrange(1, 255)}"
    config = Path(tempfile.mkdtemp(prefix="lab-canopen-")) / "canopen.toml"
    config.write_text(f'[plants.canopen]\nchannel = "{group}"\n')
    emulator = subprocess.Popen(
        [sys.executable, "-m", "lab", "emulate", "canopen", "--config", str(config)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert emulator.stdout is not None
        emulator.stdout.readline()  # its start line: the drives are up
        common = ["--duration", repr(a.duration), "--config", str(config)]
        direct, drives = [], []
        for i in range(a.pairs):
            direct.append(_figures(_up(common, env, 27800 + 4 * i)))
            drives.append(_figures(_up([*common, "--plant", "canopen"], env, 27802 + 4 * i)))
    finally:
        emulator.terminate()
        emulator.wait(timeout=30)
    med = [statistics.median(f[i] for f in direct) for i in range(3)]
    med_c = [statistics.median(f[i] for f in drives) for i in range(3)]
    rows = [
        row(f"{j} max |e| (deg), canopen vs direct", f"{c:.3f}", f"{d:.3f}", f"{c / d:.2f}x")
        for j, c, d in zip(("boom", "arm"), med_c[:2], med[:2])
    ]
    late = f"{med_c[2] / med[2]:.2f}x" if med[2] > 0 else "n/a (direct: none late)"
    rows.append(row("late commands, canopen vs direct", f"{med_c[2]:.2%}", f"{med[2]:.2%}", late))
    if a.json:
        emit(rows, direct=direct, canopen=drives)
        return
    for i, (d, c) in enumerate(zip(direct, drives)):
        print(
            f"pair {i}: direct {d[0]:.3f}/{d[1]:.3f} deg {d[2]:.2%} late; "
            f"canopen {c[0]:.3f}/{c[1]:.3f} deg {c[2]:.2%} late"
        )
    for r in rows:
        print(f"{r['what']}: {r['lab']} vs {r['baseline']} = {r['ratio']}")


if __name__ == "__main__":
    main()
