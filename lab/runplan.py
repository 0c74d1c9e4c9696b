"""What a run is, resolved once from options and config: shared by `lab sim` and `lab up`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lab import config
from lab.core import rig, trajectory
from lab.core.controllers import Kind
from lab.core.metrics import JointMetrics
from lab.core.trajectory import Reference
from lab.errors import ConfigError


@dataclass(frozen=True, slots=True)
class RunPlan:
    """A validated run: configuration, controller, and the reference of every sample."""

    config: config.LabConfig
    config_path: Path | None
    kind: Kind
    trajectory: str
    reference: Reference

    @property
    def dt(self) -> float:
        """Sample time, s."""
        return self.config.run.sample_time_s

    @property
    def model(self) -> str:
        return self.config.rig.model


def plan(
    controller: str,
    trajectory_spec: str,
    model: str | None = None,
    duration_s: float | None = None,
    config_path: Path | None = None,
) -> RunPlan:
    """Load the configuration, build the reference and check it against the rig's limits.

    Raises a LabError (ConfigError, TrajectoryError, Unreachable) naming the problem.
    """
    cfg = config.load(config_path)
    if model is not None:
        cfg = dataclasses.replace(cfg, rig=dataclasses.replace(cfg.rig, model=model))
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration must be > 0 s, got {duration_s}")
    links = cfg.rig.links
    ref = trajectory.build(
        trajectory_spec, cfg.trajectory, cfg.run.sample_time_s, duration_s, l1=links.boom_length_m, l2=links.arm_length_m
    )
    trajectory.check(ref, rig.joint_limits(cfg.rig))
    return RunPlan(cfg, config_path, Kind[controller.upper()], trajectory_spec, ref)


def summary(p: RunPlan, mode: str, metrics: dict[str, JointMetrics], wall_s: float) -> dict[str, Any]:
    """The JSON summary of a run, with the keys `lab sim --json` and `lab up --json` share."""
    sim_time = len(p.reference) * p.dt
    return {
        "controller": p.kind.name.lower(),
        "trajectory": p.trajectory,
        "model": p.model,
        "mode": mode,
        "samples": len(p.reference),
        "sim_time_s": sim_time,
        "wall_s": wall_s,
        "realtime_factor": sim_time / wall_s if wall_s > 0 else float("inf"),
        "metrics": {name: m.as_dict() for name, m in metrics.items()},
    }
