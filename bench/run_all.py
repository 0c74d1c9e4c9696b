"""Every headline benchmark in one run, written into BENCHMARKS.md with its baselines.

Runs each script below with ``--json`` (one after another: they would disturb each other),
and replaces the part of BENCHMARKS.md between the two ``run_all`` markers with the machine,
the date, the versions and one table of every figure beside the baseline measured with it.
The rest of BENCHMARKS.md (history, what was tried) is left as it is. ``--tiny`` runs each
script on a tiny size (what CI does: it checks the scripts run, not the figures); ``--only``
runs some of them and keeps the other scripts' rows as they were.

    python bench/run_all.py [--tiny] [--out BENCHMARKS.md] [--only loop_realtime,...]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

from harness import ROOT, lab_env

BENCH = Path(__file__).resolve().parent
BEGIN, END = "<!-- run_all:begin -->", "<!-- run_all:end -->"
PACKAGES = ("lab", "eclipse-zenoh", "numpy", "numba", "mcap", "scikit-fuzzy")
SCRIPTS = {  # name: (full-size arguments, tiny arguments)
    "loop_realtime": ([], ["--duration", "1", "--baseline-s", "0.5", "--sample-s", "0.05"]),
    "loop_lockstep": ([], ["--duration", "1", "--baseline-s", "0.5"]),
    "recorder_rate": ([], ["--rates", "500", "--seconds", "0.5"]),
    "fuzzy_speed": ([], ["--points", "5", "--repeats", "1"]),
    "sim_speed": ([], ["--repeats", "1", "--duration", "1", "--baseline-s", "0.02"]),
    "load_speed": ([], ["--minutes", "0.05", "--repeats", "1"]),
    "controller_speed": (
        [],
        [
            *("--repeats", "1", "--inner", "1", "--min-s", "0", "--quiet-wait-s", "0"),
            *("--duration", "0.2"),
            *("--python-duration", "0.2", "--controllers", "pid", "--models", "reduced"),
        ],
    ),
}


def machine() -> str:
    """One line: CPU model, CPUs this process may use, kernel, Python."""
    model = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ),
        platform.processor() or "unknown CPU",
    )
    cpus = len(os.sched_getaffinity(0))
    return f"{model}, {cpus} CPUs, Linux {platform.release()}, Python {platform.python_version()}"


def versions() -> str:
    found = []
    for name in PACKAGES:
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            continue
    return ", ".join(found)


def run(name: str, args: list[str]) -> tuple[list[dict[str, str]], float]:
    """The script's rows and how long it took (s); exits on its failure."""
    env = lab_env()
    t0 = time.monotonic()
    cmd = [sys.executable, str(BENCH / f"{name}.py"), *args, "--json"]
    done = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True, check=False)
    if done.returncode != 0:
        sys.exit(f"run_all: bench/{name}.py exited with {done.returncode}")
    return json.loads(done.stdout.strip().splitlines()[-1])["rows"], time.monotonic() - t0


def section(
    results: dict[str, tuple[list[dict[str, str]], float]], tiny: bool, kept: list[str]
) -> str:
    """The generated part of BENCHMARKS.md; ``kept``: table lines of the scripts not run now."""
    today = datetime.date.today().isoformat()
    size = " (tiny sizes: the figures mean nothing)" if tiny else ""
    lines = [
        BEGIN,
        f"## The headline figures{size}",
        "",
        f"Written by `python bench/run_all.py` on {today}: {machine()}; {versions()}.",
        "Each baseline was measured in the same run, beside its figure; the ratio is lab over",
        "baseline (for speeds: how many times faster). Re-run it to check them on your machine.",
        "",
        "| script | figure | lab | baseline | ratio |",
        "|---|---|---|---|---|",
    ]
    fresh = {}
    for name, (rows, seconds) in results.items():
        fresh[name] = []
        for r in rows:
            cells = [f"`{name}` ({seconds:.0f} s)", r["what"], r["lab"], r["baseline"], r["ratio"]]
            fresh[name].append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    for name in SCRIPTS:  # in the suite's order, whether run now or kept from before
        lines += fresh.get(name) or [line for line in kept if line.startswith(f"| `{name}`")]
    return "\n".join([*lines, END])


def table_lines(out: Path) -> list[str]:
    """The table lines now between the markers of ``out`` (none if it has no such part)."""
    text = out.read_text() if out.exists() else ""
    if BEGIN not in text or END not in text:
        return []
    part = text.split(BEGIN, 1)[1].split(END, 1)[0]
    return [line for line in part.splitlines() if line.startswith("| `")]


def write(out: Path, text: str) -> None:
    """Put ``text`` between the markers of ``out`` (appended, if it has none)."""
    old = out.read_text() if out.exists() else "# Benchmarks\n"
    if BEGIN in old and END in old:
        head, rest = old.split(BEGIN, 1)
        new = head + text + rest.split(END, 1)[1]
    else:
        new = old.rstrip("\n") + "\n\n" + text + "\n"
    out.write_text(new)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="tiny sizes (CI): the scripts run")
    parser.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    parser.add_argument("--only", default=None, help="comma-separated script names")
    args = parser.parse_args()
    names = list(SCRIPTS) if args.only is None else args.only.split(",")
    unknown = sorted(set(names) - set(SCRIPTS))
    if unknown:
        sys.exit(f"run_all: no such benchmark: {', '.join(unknown)} (have {', '.join(SCRIPTS)})")
    results = {}
    for name in names:
        print(f"run_all: bench/{name}.py ...", file=sys.stderr, flush=True)
        results[name] = run(name, SCRIPTS[name][1 if args.tiny else 0])
    write(args.out, section(results, args.tiny, table_lines(args.out)))
    print(f"run_all: wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
