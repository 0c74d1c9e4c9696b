"""Campaign runs per second on 1 and 2 local workers and on a Dask cluster of two workers,
against the serial rate of the same runs in this process, side by side.

The campaign: pid, fpid and fn on the circle (``--laps``) over ``--draws`` draws of two MMP
parameters. The baseline runs each run's row in this process, one after another, after a
warm-up run (the kernels compiled). Each executor then runs every row (``executor.map``:
a local pool started afresh each time, its workers loading lab and the kernels; the cluster's
workers kept, warmed by three runs first), ``--repeats`` times A B C D in turn.
Prints the medians: runs/s, efficiency (rate / (workers x serial rate)) and the executor's
overhead per run (its workers' time beyond the runs' own, over the runs: start-up, kernel
loading, transport). Checks that every executor's table equals the serial one.

    python bench/campaign_scaling.py [--draws 8] [--laps 0.5] [--repeats 2] [--json]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import emit, lab_env, row

CAMPAIGN = """
[campaign]
seed = 0
[axes]
controller = ["pid", "fpid", "fn"]
"trajectory.circle.laps" = [{laps}]
[draws]
count = {draws}
[draws.parameters]
"rig.mmp.coulomb_n_m" = {{ distribution = "uniform", relative = 0.2 }}
"rig.mmp.internal_leak_m3_s_pa" = {{ distribution = "uniform", relative = 0.2 }}
"""


def _cluster(dask: str, env: dict[str, str]) -> tuple[str, list[subprocess.Popen]]:
    procs = []
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    procs.append(scheduler)
    assert scheduler.stderr is not None
    address = ""
    for line in scheduler.stderr:
        if "Scheduler at:" in line:
            address = line.split("Scheduler at:")[1].strip()
            break
    argv = [dask, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
    for _ in range(2):
        procs.append(
            subprocess.Popen([*argv, "--host", "127.0.0.1"], env=env, stderr=subprocess.DEVNULL)
        )
    return address, procs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--laps", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    env = lab_env()
    sys.path.insert(0, env["PYTHONPATH"].split(":")[0])
    import pandas as pd

    from lab.campaign import spec
    from lab.campaign.executor import executor
    from lab.campaign.rows import row as run_row

    scratch = Path(tempfile.mkdtemp(prefix="lab-campaign-bench-"))
    file = scratch / "bench.toml"
    file.write_text(CAMPAIGN.format(laps=a.laps, draws=a.draws))
    c = spec.load(file)
    n = len(c.runs)
    run_row(c.runs[0])  # kernels compiled or loaded
    dask = str(Path(sys.executable).with_name("dask"))
    address, procs = _cluster(dask, env)
    with executor(0, address) as ex:  # the workers are in, their kernels loaded
        list(ex.map(run_row, c.runs[:3]))
    walls: dict[str, list[float]] = {"serial": [], "1 worker": [], "2 workers": [], "cluster": []}
    options = {"1 worker": (1, None), "2 workers": (2, None), "cluster": (0, address)}
    try:
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            rows = [run_row(r) for r in c.runs]
            walls["serial"].append(time.perf_counter() - t0)
            reference = pd.DataFrame(rows)
            for name, (workers, cluster) in options.items():
                t0 = time.perf_counter()
                with executor(workers, cluster) as ex:
                    df = pd.DataFrame(list(ex.map(run_row, c.runs)))
                walls[name].append(time.perf_counter() - t0)
                pd.testing.assert_frame_equal(df, reference, check_exact=True)
    finally:
        for p in procs:
            p.kill()
            p.wait()
        shutil.rmtree(scratch, ignore_errors=True)
    serial = statistics.median(walls["serial"])
    out_rows = [row("serial, in process", f"{n / serial:.2f} runs/s", "-", "1.00")]
    figures = {"runs": n, "serial_s": walls["serial"]}
    for name, (workers, _) in options.items():
        wall = statistics.median(walls[name])
        count = workers or 2
        efficiency = serial / (wall * count)
        overhead_ms = 1e3 * (wall * count - serial) / n
        out_rows.append(
            row(
                f"{name}: runs/s, efficiency, overhead per run",
                f"{n / wall:.2f} runs/s, {100 * efficiency:.0f} %, {overhead_ms:.0f} ms",
                f"{n / serial:.2f} runs/s serial",
                f"{serial / wall:.2f}",
            )
        )
        figures[f"{name}_s"] = walls[name]
    if a.json:
        emit(out_rows, **figures)
    else:
        print(f"{n} runs of {a.laps * 20:.0f} s of the circle, {a.repeats} repeats (medians)")
        for r in out_rows:
            print(f"{r['what']}: {r['lab']} (baseline {r['baseline']}, speed-up {r['ratio']})")


if __name__ == "__main__":
    main()
