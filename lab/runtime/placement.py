"""Where the processes of a run execute: the loop pair on its own CPUs, the rest elsewhere.

The loop pair (the device and the controller) wakes every sample and hands each sample to
the other; a wake-up across CPUs on a virtual machine costs what the host's load makes it,
while on one CPU the hand-over is a switch between two runnable threads. So by default
(``[run] cpus = "auto"``) the pair shares the last CPU this process may use, and every other
process of the run (``lab up``'s hub, the trajectory, the recorder) runs on the others; with
one CPU nothing is placed. ``[run] realtime_priority`` puts the pair under SCHED_FIFO.
:func:`cpu_times` reads the machine's CPU time, for the host's steal over a run.
BENCHMARKS.md has the runs these defaults were chosen by.

Each process places itself, before it opens its zenoh session, so that the threads zenoh
starts inherit the placement. Where the system does not permit it, one line says so and
the run goes on unplaced.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Collection
from pathlib import Path
from typing import Any

from lab.config import RunConfig
from lab.core import host

LOOP = frozenset({"device", "controller"})
"""The daemons of the loop pair."""
CPUS_ENV = "LAB_CPUS"
"""The CPUs ``lab up`` was allowed before it placed itself: what its children place within."""


def split(
    cpus: str | tuple[int, ...], allowed: Collection[int]
) -> tuple[set[int], set[int]] | None:
    """(loop CPUs, other CPUs) of ``[run] cpus`` among the ``allowed`` ones; None: no placement
    (``"none"``, ``"auto"`` with fewer than 2 CPUs, or a list naming none of them)."""
    pool = set(allowed)
    if cpus == "none" or (cpus == "auto" and len(pool) < 2):
        return None
    loop = {max(pool)} if cpus == "auto" else set(cpus) & pool
    if not loop:
        return None
    return loop, (pool - loop) or pool


def allowed() -> set[int] | None:
    """The CPUs the run may use: ``$LAB_CPUS`` if set, else this process's affinity, which it
    then records in ``$LAB_CPUS`` for its later runs and its children (placing itself narrows
    its affinity); None where the system has no affinity (not Linux)."""
    inherited = os.environ.get(CPUS_ENV)
    if inherited:
        return {int(c) for c in inherited.split(",")}
    try:
        cpus = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        return None
    os.environ[CPUS_ENV] = ",".join(map(str, sorted(cpus)))
    return cpus


def place(who: str, run: RunConfig, cpus: Collection[int] | None) -> dict[str, Any]:
    """Put this process (``who``: a daemon's name, or ``up``) where ``run`` says, within
    ``cpus`` (:func:`allowed`); returns what it did: ``{"cpus": [...] or None, "priority"}``."""
    applied: dict[str, Any] = {"cpus": None, "priority": 0}
    parts = None if cpus is None else split(run.cpus, cpus)
    if parts is not None:
        mine = parts[0] if who in LOOP else parts[1]
        try:
            for task in _tasks():
                os.sched_setaffinity(task, mine)
            applied["cpus"] = sorted(mine)
        except OSError as exc:
            _say(who, f"cannot run on CPUs {sorted(mine)} ({exc.strerror}); running unplaced")
    if who in LOOP and run.realtime_priority > 0:
        try:
            param = os.sched_param(run.realtime_priority)
            for task in _tasks():
                os.sched_setscheduler(task, os.SCHED_FIFO, param)
            applied["priority"] = run.realtime_priority
        except (AttributeError, OSError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            _say(who, f"cannot take SCHED_FIFO priority {run.realtime_priority} ({reason})")
    return applied


def cpu_times() -> host.CpuTimes | None:
    """The machine's CPU time so far (``/proc/stat``), for the host's steal over a span; None
    where the system has none (not Linux)."""
    try:
        return host.cpu_times(Path("/proc/stat").read_text())
    except OSError:
        return None


def _tasks() -> list[int]:
    """The threads of this process (at start: the main thread, before zenoh's)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def _say(who: str, text: str) -> None:
    print(f"lab {who}: {text}", file=sys.stderr, flush=True)
