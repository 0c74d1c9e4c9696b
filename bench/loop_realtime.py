"""The realtime loop against its two limits, measured in the same run with the same placement.

Runs ``lab up --controller fpid`` (the circle, realtime, recording into a temp dir, its own
rig name and loopback port), then two baselines pinned to the CPUs its device and controller
ran on (read from /proc during the run; ``--loop-cpus`` overrides): the scheduling limit, a
bare Python process sleeping to absolute 1 ms deadlines (the device's tick) that records how
late it wakes; and the transport limit, the bare zenoh ping-pong of ``bench/pingpong.py``.

Prints the late-command fraction and state->command p50/p99 (``lab up --json``'s ``loop``)
beside the ping-pong's round trip and their ratios (lab / bare), the tick's lateness, and each
lab process's CPU share of one core over the run (/proc utime+stime of ``lab up`` and its
``lab daemon NAME`` children, sampled every ``--sample-s``, taken at the run's start and end).
``--cold``: an empty NUMBA_CACHE_DIR for each lab run (the first run after an install).
``--viewer``: a ``lab echo '**'`` watches every topic through the hub's relay for the run
(what a viewer costs the hub, ``lab up``).

    python bench/loop_realtime.py [--duration 40] [--baseline-s 10] [--repeats 1] [--cold]
                                  [--loop-cpus auto|none|1] [--config FILE] [--viewer] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import ROOT, emit, lab_env, row
from pingpong import cpu_list, free_port, measure

from lab import config
from lab.runtime.latency import tick

TICK = os.sysconf("SC_CLK_TCK")
DAEMONS = ("device", "controller")  # the loop pair
LATENCY = ("lab.loop.latency_", "pingpong.", "tick.")  # + p50_us, p99_us


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, utime + stime in clock ticks) of ``pid``, None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[1]), int(fields[11]) + int(fields[12])
    except (OSError, IndexError):
        return None


def _name(pid: int, root: int) -> str | None:
    """``lab up``, or NAME of a ``lab daemon NAME`` child (None before its exec)."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return None
    if pid == root:
        return "lab up"
    return argv[argv.index("daemon") + 1] if "daemon" in argv[:-1] else None


def _children(root: int) -> list[int]:
    pids = (int(p) for p in os.listdir("/proc") if p.isdigit())
    return [pid for pid in pids if (st := _stat(pid)) is not None and st[0] == root]


def lab_run(args: argparse.Namespace, tmp: Path, cold: bool) -> dict:
    """One `lab up` run: its JSON, each process's CPU share and CPUs, sampled from /proc."""
    cmd = [sys.executable, "-m", "lab", "up", "--controller", args.controller]
    cmd += ["--trajectory", "circle", "--mode", "realtime", "--duration", str(args.duration)]
    port = free_port()
    cmd += ["--rig", args.rig, "--listen", f"tcp/127.0.0.1:{port}", "--json"]
    cmd += ["--record", str(tmp / "run.mcap")] + (["--config", args.config] if args.config else [])
    env = lab_env()
    if cold:
        env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="numba-", dir=tmp)
    samples: list[tuple[float, dict[int, int]]] = []  # (monotonic s, {pid: ticks})
    names: dict[int, str] = {}
    cpus: dict[str, list[int]] = {}
    with open(tmp / "err.txt", "w+") as err:  # the daemons' output goes there too: unbounded
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err)
        viewer = None
        if args.viewer:  # joins the relay once the hub is up (the hub's port + 1)
            echo = [sys.executable, "-m", "lab", "echo", "**", "--rig", args.rig]
            echo += ["--connect", f"tcp/127.0.0.1:{port + 1}"]
            viewer = subprocess.Popen(
                echo, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=err
            )
        try:  # stdout is one JSON line at the end: the pipe never fills while we sample
            while proc.poll() is None:
                known = [p for p in names if p != proc.pid]
                kids = known if len(known) >= 4 else _children(proc.pid)  # 4 daemons: found
                snap = {pid: st[1] for pid in [proc.pid, *kids] if (st := _stat(pid)) is not None}
                for pid in snap:
                    if pid not in names and (name := _name(pid, proc.pid)) is not None:
                        names[pid] = name
                    with contextlib.suppress(OSError, KeyError):
                        cpus[names[pid]] = sorted(os.sched_getaffinity(pid))
                samples.append((time.monotonic(), snap))
                time.sleep(args.sample_s)
            text = proc.stdout.read().decode()
        finally:
            for child in (proc, viewer):
                if child is not None and child.poll() is None:
                    child.kill()
                if child is not None:
                    child.wait()
        err.seek(0)
        tail = err.read()[-2000:]
    if proc.returncode != 0 or not text.strip():
        sys.stderr.write(tail.rstrip() + "\n")
        if not text.strip():
            sys.exit(f"bench: lab up exited with {proc.returncode} and printed nothing")
    run = json.loads(text)
    run["cpu_share"] = _shares(samples, names, run["wall_s"], args.sample_s)
    run["cpus"] = cpus
    return run


def _shares(samples, names, wall_s: float, step: float) -> dict[str, float | None]:
    """Each process's CPU share of one core from the samples at the run's start and end."""
    most = max((len(s) for _, s in samples), default=0)
    full = [(t, s) for t, s in samples if len(s) == most]  # all of the run's processes alive
    if not full:
        return {}
    t_end, end = full[-1]
    start = next(((t, s) for t, s in full if t >= t_end - wall_s + 2 * step), full[0])
    span = t_end - start[0]
    if span < 4 * step:
        return {names.get(pid, str(pid)): None for pid in end}
    return {names.get(pid, str(pid)): (end[pid] - start[1][pid]) / TICK / span for pid in end}


def repeat(args: argparse.Namespace) -> dict:
    """One lab run, then the two baselines on the CPUs its loop pair ran on."""
    with tempfile.TemporaryDirectory(prefix="loop-rt-") as tmp:
        lab = lab_run(args, Path(tmp), args.cold)
    if args.loop_cpus == "auto":
        pair = {c for n in DAEMONS for c in lab["cpus"].get(n) or []}
        cpus = sorted(pair) if pair and pair != os.sched_getaffinity(0) else None
    else:
        cpus = _cpus(args.loop_cpus)
    links = config.load(Path(args.config) if args.config else None).bus.lowlatency
    loop, pp = lab["loop"], measure(args.baseline_s, 1000.0, cpus, lowlatency=links)
    ratio = {q: _div(loop[f"latency_{q}_us"], pp[f"{q}_us"]) for q in ("p50", "p99")}
    lab["late_fraction"] = _div(loop["late_commands"], loop["samples"])
    lab["missing_fraction"] = _div(loop["missing_commands"], loop["samples"])
    tk = tick(args.baseline_s, cpus)
    return {"lab": lab, "tick": tk, "pingpong": pp, "ratio": ratio, "loop_cpus": cpus}


def _cpus(text: str) -> list[int] | None:
    return None if text in ("auto", "none") else cpu_list(text)


def _div(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else a / b


def _flat(d: dict, prefix: str = "") -> dict[str, float]:
    """The numbers of a nested dict, keyed by their dotted paths (``lab.loop.samples``)."""
    out: dict[str, float] = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out |= _flat(value, f"{prefix}{key}.")
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out[f"{prefix}{key}"] = value
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0, help="s of the lab run")
    parser.add_argument("--baseline-s", type=float, default=10.0, help="s of each baseline")
    parser.add_argument("--repeats", type=int, default=1, help="the medians are printed")
    parser.add_argument("--cold", action="store_true", help="empty NUMBA_CACHE_DIR per lab run")
    parser.add_argument("--loop-cpus", default="auto", help="baselines' CPUs: auto|none|1,0")
    parser.add_argument("--controller", default="fpid", help="the issue's figure: fpid")
    parser.add_argument("--config", default=None, help="TOML passed to lab up")
    parser.add_argument("--viewer", action="store_true", help="lab echo '**' during the run")
    parser.add_argument("--rig", default=f"bench-rt-{os.getpid()}")
    parser.add_argument("--sample-s", type=float, default=0.25, help="/proc sampling period")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    runs = [repeat(args) for _ in range(args.repeats)]
    flats = [_flat(r) for r in runs]
    keys = dict.fromkeys(k for f in flats for k in f)  # in order, every repeat's numbers
    summary: dict = {k: statistics.median(f[k] for f in flats if k in f) for k in keys}
    summary["placement"] = runs[-1]["lab"].get("placement")
    summary["loop_cpus"] = runs[-1]["loop_cpus"]
    if args.json:
        emit(rows(args, summary), summary=summary, runs=runs)
    else:
        report(args, summary)


def _fmt(x: float | None, kind: str) -> str:
    return "n/a" if x is None else {"%": f"{100 * x:.1f} %", "us": f"{x:.0f} us"}.get(kind, "")


def _le(x: float | None, bound: float) -> bool:
    return x is not None and x <= bound


def _lab_shares(s: dict) -> dict[str, float]:
    """Each lab process's CPU share, from the summary's ``lab.cpu_share.NAME``."""
    return {k.rsplit(".", 1)[1]: v for k, v in s.items() if k.startswith("lab.cpu_share.")}


def rows(args: argparse.Namespace, s: dict) -> list[dict[str, str]]:
    """The table's rows: the lab's loop against the bare ping-pong beside it."""
    warmth = ", first run (empty kernel cache)" if args.cold else ""
    run = f"lab up -c {args.controller}, {args.duration:g} s realtime{warmth}"
    shares = _lab_shares(s)
    bare = [s.get(f"pingpong.cpu_share.{n}") for n in DAEMONS]
    out = [
        row(
            f"{run}: commands over 0.8 ms",
            _fmt(s.get("lab.late_fraction"), "%"),
            f"ping-pong {_fmt(s.get('pingpong.over_deadline'), '%')}",
            "",
        )
    ]
    for q in ("p50", "p99"):
        lab, pp, _ = (_fmt(s.get(f"{w}{q}_us"), "us") for w in LATENCY)
        ratio = "n/a" if s.get(f"ratio.{q}") is None else f"{s[f'ratio.{q}']:.1f}x"
        out.append(row(f"{run}: state->command {q}", lab, f"ping-pong {pp}", ratio))
    pair = [shares.get(n) for n in DAEMONS]
    if shares and None not in pair + bare:
        out.append(
            row(
                f"{run}: CPU of the loop pair (device + controller), of one core",
                f"{sum(pair):.2f}",
                f"ping-pong {sum(bare):.2f}",
                f"{sum(pair) / sum(bare):.1f}x",
            )
        )
        listed = ", ".join(f"{n} {_fmt(v, '%')}" for n, v in shares.items())
        out.append(row(f"{run}: CPU, whole lab", f"{sum(shares.values()):.2f} ({listed})", "", ""))
    return out


def report(args: argparse.Namespace, s: dict) -> None:
    """The table: medians over the repeats (``s``: dotted paths, as in ``--json``'s summary)."""
    warmth = "cold (empty kernel cache)" if args.cold else "warm"
    placement = "not reported" if s["placement"] is None else json.dumps(s["placement"])
    print(
        f"lab up --controller {args.controller}, circle {args.duration:g} s, realtime, "
        f"recording, {warmth}; baselines {args.baseline_s:g} s each; median of {args.repeats}"
    )
    print(f"baselines on CPUs {s['loop_cpus'] or 'any (not pinned)'}; lab placement: {placement}")
    print(f"{'':18}{'lab state->cmd':>15}{'ping-pong RTT':>14}{'lab/bare':>9}{'tick late':>10}")
    late = ("lab.late_fraction", "pingpong.over_deadline", "tick.over_deadline")
    late = [_fmt(s.get(k), "%") for k in late]
    print(f"{'over 0.8 ms':18}{late[0]:>15}{late[1]:>14}{'':>9}{late[2]:>10}")
    for q in ("p50", "p99"):
        lab, pp, tk = (_fmt(s.get(f"{w}{q}_us"), "us") for w in LATENCY)
        ratio = "n/a" if s.get(f"ratio.{q}") is None else f"{s[f'ratio.{q}']:.2f}x"
        print(f"{q:18}{lab:>15}{pp:>14}{ratio:>9}{tk:>10}")
    print(f"{'missing commands':18}{_fmt(s.get('lab.missing_fraction'), '%'):>15}")
    shares = _lab_shares(s)
    total = sum(shares.values())
    listed = ", ".join(f"{n} {_fmt(v, '%')}" for n, v in shares.items())
    print(f"CPU share of one core: {listed}; lab total {total:.2f} core")
    pp = [_fmt(s.get(f"pingpong.cpu_share.{n}"), "%") for n in DAEMONS]
    tk = _fmt(s.get("tick.cpu_share"), "%")
    print(f"baselines' CPU: ping-pong device {pp[0]}, controller {pp[1]}; tick {tk}")
    checks = {
        "late <= 1 %": _le(s.get("lab.late_fraction"), 0.01),
        "p50 <= 1.5x ping-pong": _le(s.get("ratio.p50"), 1.5),
        "p99 <= 800 us": _le(s.get("lab.loop.latency_p99_us"), 800),
        "lab < 0.5 core": bool(shares) and total < 0.5,
        "device, controller < 10 %": all(_le(shares.get(n), 0.1) for n in DAEMONS),
    }
    verdicts = ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in checks.items())
    print(f"issue 7 targets: {verdicts}")


if __name__ == "__main__":
    main()
