"""`lab latency`: can this host hold the loop? The bare tick and the bare zenoh ping-pong.

Two measurements on the loop pair's CPUs (``[run] cpus``; ``realtime_priority`` is not
applied) at the run's sample time T, each in fresh interpreters (``python -m
lab.runtime.latency --role ...``, never forked), and the host's steal over them:

- the tick: one process sleeping to absolute deadlines every T, as the device does, and how
  late it wakes (the scheduling limit);
- the ping-pong (``lab.bus.pingpong``): a ping every T from a "device" process answered by a
  "controller" process over zenoh, with the links the lab's take (``[bus] lowlatency``), the
  loop's path with none of its work (the transport limit).

The host holds T with margin when the ping-pong's round trips over the device's deadline
(``[run] command_deadline`` of T) are at most :data:`MARGIN_LATE`, the tick's p99 lateness
at most a quarter of T, and the host stole at most ``lab.core.host.HIGH_STEAL``. The
ping-pong runs again under the other placements of :data:`PLACEMENTS` (the pair on one CPU
or unplaced, SCHED_FIFO or not), and the one with the fewest round trips over the deadline
(then the lowest p99) is suggested for ``[run]``.
``bench/pingpong.py`` and ``bench/loop_realtime.py`` measure with these functions.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

import numpy as np

from lab import config
from lab.bus import pingpong
from lab.core import host
from lab.runtime import placement

MARGIN_LATE = 0.005  # the bare round trips over the deadline a host with margin allows
PLACEMENTS = (("auto", 0), ("none", 0), ("auto", 50))
"""The ``[run]`` (cpus, realtime_priority) the ping-pong is tried under, beside the run's own."""


def _tick(seconds: float, period_ns: int) -> dict[str, Any]:
    late = []
    t0 = time.monotonic_ns() + period_ns
    t_end, cpu0 = t0 + int(seconds * 1e9), time.process_time_ns()
    k = 0
    while (deadline := t0 + k * period_ns) < t_end:
        if (pause := deadline - time.monotonic_ns()) > 0:
            time.sleep(pause / 1e9)
        late.append(time.monotonic_ns() - deadline)
        k += 1
    cpu = (time.process_time_ns() - cpu0) / (time.monotonic_ns() - t0 + period_ns)
    return {"late_ns": late, "cpu_share": cpu}


def _children(
    roles: dict[str, list[str]], cpus: list[int] | None, timeout: float, priority: int = 0
) -> dict:
    """Run ``python -m lab.runtime.latency --role R ARGS`` for each role at once, pinned to
    ``cpus`` (under SCHED_FIFO ``priority`` if > 0); their JSON outputs by role. RuntimeError
    naming one that failed."""
    argv = [sys.executable, "-m", "lab.runtime.latency"]
    if cpus:
        argv += ["--cpus", ",".join(map(str, cpus))]
    if priority:
        argv += ["--priority", str(priority)]
    procs = {}
    try:
        for role, extra in roles.items():
            procs[role] = subprocess.Popen(
                [*argv, "--role", role, *extra], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE
            )
        outs = {}
        for role in reversed(list(roles)):
            stdout, _ = procs[role].communicate(timeout=timeout)
            if procs[role].returncode != 0:
                raise RuntimeError(f"latency {role} exited with {procs[role].returncode}")
            outs[role] = json.loads(stdout)
        return outs
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _percentiles(ns: list[int], over_ns: float) -> dict[str, float | None]:
    x = np.asarray(ns, dtype=np.float64)
    if not len(x):
        return {"p50_us": None, "p99_us": None, "max_us": None, "over_deadline": None}
    p50, p99 = np.percentile(x, [50, 99]) / 1e3
    return {
        "p50_us": float(p50),
        "p99_us": float(p99),
        "max_us": float(x.max()) / 1e3,
        "over_deadline": float((x > over_ns).mean()),
    }


def measure(
    seconds: float,
    rate: float = 1000.0,
    loop_cpus: list[int] | None = None,
    credentials: str | None = None,
    auth: bool = False,
    deadline_s: float = 0.8e-3,
    lowlatency: bool = False,
    priority: int = 0,
) -> dict[str, Any]:
    """The ping-pong for ``seconds`` (after a warm-up) at ``rate`` Hz (0: back to back): round
    trips, their percentiles (us) and share over ``deadline_s``, and each process's CPU share
    of one core; with a ``credentials`` file, between sessions as lab opens them; with
    ``lowlatency``, over zenoh's lowlatency links; with ``priority``, under SCHED_FIFO
    (``priority_applied``: whether the system let both processes take it)."""
    keys = [] if credentials is None else ["--credentials", credentials]
    keys += ["--port", str(pingpong.free_port()), *(["--authenticated"] if auth else [])]
    keys += ["--lowlatency"] if lowlatency else []
    roles = {"controller": keys, "device": [*keys, "--seconds", str(seconds), "--rate", str(rate)]}
    outs = _children(roles, loop_cpus, seconds + 2 * pingpong.READY_TIMEOUT_S + 10, priority)
    rtt, wall_ns = outs["device"]["rtt_ns"], outs["device"]["wall_ns"]
    return {
        "rate_hz": rate,
        "seconds": seconds,
        "lowlatency": lowlatency,
        "loop_cpus": loop_cpus,
        "round_trips": len(rtt),
        **_percentiles(rtt, deadline_s * 1e9),
        "round_trips_per_s": len(rtt) / (wall_ns / 1e9),
        "cpu_share": {role: out["cpu_share"] for role, out in outs.items()},
        "priority_applied": all(out.get("priority_applied", True) for out in outs.values()),
    }


def tick(seconds: float, cpus: list[int] | None, period_s: float = 1e-3) -> dict[str, Any]:
    """The bare tick every ``period_s`` for ``seconds``, pinned to ``cpus``: how late it woke
    (us; the share over 0.8 of the period) and its CPU share of one core."""
    args = ["--seconds", str(seconds), "--period", repr(period_s)]
    out = _children({"tick": args}, cpus, seconds + 10)["tick"]
    return {
        "wakes": len(out["late_ns"]),
        **_percentiles(out["late_ns"], 0.8 * period_s * 1e9),
        "cpu_share": out["cpu_share"],
    }


def host_check(cfg: config.LabConfig, seconds: float) -> dict[str, Any]:
    """The tick and the ping-pong at the run's T on the loop pair's CPUs, the host's steal
    over both, the verdict (``holds`` and the ``reasons`` it does not), and the ping-pong under
    each placement of PLACEMENTS with the one that measured best (``suggested``)."""
    allowed = placement.allowed()
    period = cfg.run.sample_time_s
    deadline = cfg.run.command_deadline * period
    own = (cfg.run.cpus, cfg.run.realtime_priority)
    before = placement.cpu_times()
    tk = tick(seconds, _loop_cpus(cfg.run.cpus, allowed), period)
    tried = []
    for cpus, priority in dict.fromkeys([own, *PLACEMENTS]):
        pp = measure(
            seconds,
            1 / period,
            _loop_cpus(cpus, allowed),
            deadline_s=deadline,
            lowlatency=cfg.bus.lowlatency,
            priority=priority,
        )
        tried.append({"cpus": cpus, "realtime_priority": priority, **pp})
    steal = host.steal_share(before, placement.cpu_times())
    pp = tried[0]
    reasons = []
    if pp["over_deadline"] is None or pp["over_deadline"] > MARGIN_LATE:
        reasons.append(
            f"{pp['over_deadline']:.1%} of the bare round trips over the deadline"
            if pp["over_deadline"] is not None
            else "no round trip"
        )
    if tk["p99_us"] is None or tk["p99_us"] > period * 1e6 / 4:
        reasons.append(f"the tick wakes up to {tk['p99_us']:.0f} us late (p99)")
    if steal is not None and steal > host.HIGH_STEAL:
        reasons.append(f"the host stole {steal:.1%} of the CPUs' time")
    return {
        "sample_time_s": period,
        "deadline_us": deadline * 1e6,
        "loop_cpus": pp["loop_cpus"],
        "tick": tk,
        "pingpong": pp,
        "host_steal": steal,
        "holds": not reasons,
        "reasons": reasons,
        "placements": [_placement(t) for t in tried],
        "suggested": _best(tried),
    }


def _loop_cpus(cpus: str | tuple[int, ...], allowed: set[int] | None) -> list[int] | None:
    """The loop pair's CPUs under ``[run] cpus = cpus`` (None: unplaced)."""
    parts = None if allowed is None else placement.split(cpus, allowed)
    return sorted(parts[0]) if parts else None


def _placement(tried: dict[str, Any]) -> dict[str, Any]:
    keys = ("cpus", "realtime_priority", "priority_applied", "loop_cpus")
    cpus = tried["cpus"]
    shown = {k: tried[k] for k in keys} | {"cpus": cpus if isinstance(cpus, str) else list(cpus)}
    return shown | {k: tried[k] for k in ("over_deadline", "p50_us", "p99_us")}


def _best(tried: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The placement whose ping-pong had the fewest round trips over the deadline, then the
    lowest p99 (the run's own first among equals); None if none could be measured."""
    usable = [t for t in tried if t["priority_applied"] and t["over_deadline"] is not None]
    if not usable:
        return None
    best = min(usable, key=lambda t: (t["over_deadline"], t["p99_us"]))
    return {k: v for k, v in _placement(best).items() if k in ("cpus", "realtime_priority")}


def _child() -> None:
    """A measuring process: pin (before zenoh starts its threads), measure, print JSON."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--role", choices=("device", "controller", "tick"), required=True)
    ap.add_argument("--cpus", default="")
    ap.add_argument("--port", type=int)
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--period", type=float, default=1e-3)
    ap.add_argument("--credentials")
    ap.add_argument("--authenticated", action="store_true")
    ap.add_argument("--lowlatency", action="store_true")
    ap.add_argument("--priority", type=int, default=0)
    args = ap.parse_args()
    import os

    if args.cpus:
        os.sched_setaffinity(0, [int(c) for c in args.cpus.split(",")])
    applied = True
    if args.priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
        except (AttributeError, OSError):
            applied = False
    keys = (args.credentials, args.authenticated, args.lowlatency)
    if args.role == "tick":
        out = _tick(args.seconds, round(args.period * 1e9))
    elif args.role == "controller":
        out = pingpong.controller(args.port, *keys)
    else:
        out = pingpong.device(args.port, args.seconds, args.rate, *keys)
    sys.stdout.write(json.dumps({**out, "priority_applied": applied}) + "\n")


if __name__ == "__main__":
    _child()
