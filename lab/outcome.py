"""What a run gives back, typed: :class:`RunSummary` (`lab sim`, `lab up`) and :class:`UpOutcome`
(`lab up`'s, with its loop, recording and daemons). ``as_dict()`` is the ``--json`` object."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from lab.core.host import HIGH_STEAL
from lab.core.metrics import JointMetrics

if TYPE_CHECKING:
    from lab.config import RunConfig

ESTOP_EXIT = 3  # the exit code of a run ended by an e-stop (a failed run still says 1)


@dataclass(frozen=True, slots=True)
class Replayed:
    """The recorded operator events a `lab sim --events` run took."""

    path: str  # the recording they came from
    switches: int  # controller switches taken
    sets: int  # parameter sets taken

    def as_dict(self) -> dict[str, Any]:
        return {"path": self.path, "switches": self.switches, "sets": self.sets}


@dataclass(frozen=True, slots=True)
class RunSummary:
    """A run's plan and tracking: what `lab sim --json` and `lab up --json` share."""

    controller: str
    trajectory: str
    model: str
    mode: str  # sim, lockstep or realtime
    samples: int
    sim_time_s: float  # samples x T, s
    wall_s: float  # the run's wall time, s
    metrics: Mapping[str, JointMetrics]  # by joint; empty if no sample ran
    events: Replayed | None = None  # lab sim --events
    plant: str = "excavator"  # the plant's name; ``model`` is the excavator's

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time (inf for a run of no wall time)."""
        return self.sim_time_s / self.wall_s if self.wall_s > 0 else float("inf")

    def as_dict(self) -> dict[str, Any]:
        out = {
            "controller": self.controller,
            "trajectory": self.trajectory,
            "model": self.model,
            "plant": self.plant,
            "mode": self.mode,
            "samples": self.samples,
            "sim_time_s": self.sim_time_s,
            "wall_s": self.wall_s,
            "realtime_factor": self.realtime_factor,
            "metrics": {name: m.as_dict() for name, m in self.metrics.items()},
        }
        if self.events is not None:
            out["events"] = self.events.as_dict()
        return out


@dataclass(frozen=True, slots=True)
class UpOutcome:
    """How a `lab up` run went: its summary, recording, loop figures, daemons and faults."""

    run: RunSummary
    record: str | None  # the recording's path, None without a recorder
    segments: list[str]  # the files it wrote (one unless segmented)
    drops: Mapping[str, int]  # samples missing per recorded topic
    loop: Mapping[str, Any]  # lab.core.durations.loop: late commands, latency, cycle, path
    daemons: Mapping[str, int]  # exit code of each daemon lab up started
    placement: Mapping[str, Any]  # by process: the CPUs and priority it applied
    restarts: list[dict[str, Any]] = field(default_factory=list)  # daemons replaced, and why
    faults: list[str] = field(default_factory=list)  # what failed the run
    estop: Mapping[str, Any] | None = None  # the device's e-stop: sample, by
    view: Mapping[str, Any] | None = None  # lab up --view: port, exit code
    degraded: list[str] = field(default_factory=list)  # why the run is not representative
    windows: int | None = None  # trigger windows recorded (lab up --trigger); None: the run

    @property
    def exit_code(self) -> int:
        """1 if it failed, ESTOP_EXIT after an e-stop, else 0 (a degraded run too: it ran to
        its end; ``degraded`` says why its figures are not representative)."""
        return 1 if self.faults else ESTOP_EXIT if self.estop is not None else 0

    def as_dict(self) -> dict[str, Any]:
        out = {
            **self.run.as_dict(),
            "record": self.record,
            "segments": self.segments,
            "restarts": self.restarts,
            "drops": dict(self.drops),
            "loop": dict(self.loop),
            "daemons": dict(self.daemons),
            "placement": dict(self.placement),
            "degraded": self.degraded,
        }
        if self.windows is not None:
            out["windows"] = self.windows
        if self.view is not None:
            out["view"] = dict(self.view)
        if self.faults:
            out["faults"] = self.faults
        if self.estop is not None:
            out["estop"] = dict(self.estop)
        return out


def degraded(mode: str, loop: Mapping[str, Any], watchdogs: int, run: RunConfig) -> list[str]:
    """Why a realtime run's figures are not representative: more late commands than ``run``'s
    (the [run] table's) ``degraded_late_share``, any of ``watchdogs`` (the device's watchdog
    events), or a host that stole CPU time (``loop``: ``lab.core.durations.loop``)."""
    if mode != "realtime":
        return []
    why = []
    samples, late = loop.get("samples") or 0, loop.get("late_commands") or 0
    if samples and late / samples > run.degraded_late_share:
        why.append(
            f"{late} of {samples} commands late ({late / samples:.1%}, more than [run]"
            f" degraded_late_share {run.degraded_late_share:.0%})"
        )
    if watchdogs:
        times = "once" if watchdogs == 1 else f"{watchdogs} times"
        why.append(f"the watchdog zeroed the PWM {times} (no command for {run.watchdog_ms:g} ms)")
    steal = loop.get("host_steal")
    if steal is not None and steal > HIGH_STEAL:
        why.append(f"the host machine stole {steal:.1%} of the CPUs' time")
    return why
