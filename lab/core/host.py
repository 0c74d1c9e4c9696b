"""What the host machine took from this one: a virtual machine's steal time (``/proc/stat``).

A hypervisor runs other guests on the CPUs it lends this one; the time it takes back shows as
``steal`` in ``/proc/stat``. A realtime run whose host stole much of its span misses deadlines
however lean its loop: the run's summary says so. The text of ``/proc/stat`` is an argument.
"""

from __future__ import annotations

from typing import NamedTuple

HIGH_STEAL = 0.05
"""A steal share above this (of the CPUs' time over a run) makes the host, not the lab, the
likely cause of late commands."""


class CpuTimes(NamedTuple):
    """The machine's CPU time so far, in clock ticks: stolen by the host, and in all."""

    steal: int
    total: int


def cpu_times(proc_stat: str) -> CpuTimes | None:
    """The aggregate ``cpu`` line of ``/proc/stat``'s text; None without one (not Linux)."""
    for line in proc_stat.splitlines():
        fields = line.split()
        if fields and fields[0] == "cpu" and len(fields) >= 9:
            ticks = [int(f) for f in fields[1:9]]  # user nice system idle iowait irq softirq steal
            return CpuTimes(ticks[7], sum(ticks))
    return None


def steal_share(before: CpuTimes | None, after: CpuTimes | None) -> float | None:
    """The fraction of the CPUs' time the host stole between two readings (None if either is
    missing or no time passed)."""
    if before is None or after is None or after.total <= before.total:
        return None
    return (after.steal - before.steal) / (after.total - before.total)
