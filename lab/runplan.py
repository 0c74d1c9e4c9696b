"""What a run is, resolved once from options and config: shared by `lab sim` and `lab up`."""

from __future__ import annotations

import dataclasses
import math
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

from lab import config
from lab.bus.config import BusConfig, with_rig
from lab.bus.config import override as bus_override
from lab.core import messages as msgs
from lab.core import trajectory
from lab.core.control import configure
from lab.core.fallback import FALLBACKS
from lab.core.metrics import JointMetrics
from lab.core.plant import Plant
from lab.core.switch import Switchable
from lab.core.trajectory import Trajectory
from lab.errors import ConfigError
from lab.outcome import RunSummary
from lab.plugins import PLANTS, Configured, Found, catalogue, resolve

Mode = Literal["lockstep", "realtime"]
"""How the daemons of `lab up` keep time: lockstep (each sample waits for its command:
deterministic) or realtime (the device's wall clock at 1/T)."""
MODES: tuple[Mode, ...] = get_args(Mode)
RECORDING_SUFFIX = ".mcap"  # a trajectory spec naming a recording: its trajectory/reference


@dataclass(frozen=True, slots=True)
class RunPlan:
    """A validated run: configuration, controller, and the reference of every sample."""

    config: config.LabConfig
    config_path: Path | None
    controller: Configured  # the one the run starts with
    controllers: dict[str, Configured]  # every one it may switch to, by name
    trajectory: str
    reference: Trajectory
    plant: Configured  # what the device drives ([rig] plant, --plant)

    @property
    def dt(self) -> float:
        """Sample time, s."""
        return self.config.run.sample_time_s

    @property
    def model(self) -> str:
        return self.config.rig.model

    def make_plant(self) -> Plant:
        """A fresh plant of the run, unconfigured."""
        return self.plant.make(self.config.rig)

    def topics(self) -> tuple[str, ...]:
        """The suffixes of the run's per-sample topics: state, reference, command, truth (a
        plant with truth), and each controller's telemetry."""
        truth = (msgs.RigTruth.SUFFIX,) if self.plant.found.cls.has_truth else ()
        fixed = (msgs.RigState.SUFFIX, msgs.Reference.SUFFIX, msgs.Command.SUFFIX, *truth)
        return fixed + tuple(
            msgs.telemetry_of(c.found.cls).SUFFIX for c in self.controllers.values()
        )

    def require_simulated(self, what: str) -> None:
        """ConfigError unless the run's plant is simulated: ``what`` (lockstep, lab sim) waits
        for each command, and only a simulator's time can."""
        if not self.plant.found.cls.simulated:
            raise ConfigError(
                f"{what} needs a simulated plant, whose time waits for each command; plant"
                f" {self.plant.name} runs on the wall clock (use --mode realtime)"
            )

    def switchable(self) -> Switchable:
        """The run's controller as it starts, switchable to every other of the run."""
        classes = {n: c.found.cls for n, c in self.controllers.items()}
        values = {n: c.values for n, c in self.controllers.items()}
        return Switchable(classes, self.controller.name, values)


def plan(
    controller: str,
    trajectory_spec: str,
    model: str | None = None,
    duration_s: float | None = None,
    config_path: Path | None = None,
    *,
    sample_time_s: float | None = None,
    plant: str | None = None,
) -> RunPlan:
    """Load the configuration, build the reference and check it against the rig's soft limits.

    ``controller`` is a name, ``FILE.py:Class`` or ``package.module:Class`` (lab.plugins);
    ``trajectory_spec`` is what ``trajectory.build`` takes, or a recording (``.mcap``), whose
    ``trajectory/reference`` is the reference (``lab.recording.reference``).

    Raises a LabError (ConfigError, PluginError, TrajectoryError, Unreachable) naming the
    problem. ``model``, ``sample_time_s`` (s) and ``plant`` (a plant's name or spec)
    override the configuration's.
    """
    found = resolve(controller)
    return plan_found(
        found,
        trajectory_spec,
        model,
        duration_s,
        config_path,
        sample_time_s=sample_time_s,
        plant=plant,
    )


def plan_found(
    found: Found,
    trajectory_spec: str,
    model: str | None = None,
    duration_s: float | None = None,
    config_path: Path | None = None,
    parameters: Mapping[str, Any] | None = None,
    *,
    sample_time_s: float | None = None,
    plant: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> RunPlan:
    """:func:`plan` with the controller found already (``lab.plugins.resolve``, or a class
    given in process: ``lab.plugins.of_class``); ``parameters``, values by name over those of
    its ``[controllers.<name>]`` table, checked as the table is (ConfigError
    ``<name>.<parameter>...``); ``overrides``, a nested table merged over the configuration
    (``config.load``)."""
    cfg = config.with_sample_time(config.load(config_path, overrides), sample_time_s)
    where = f"{config.source(config_path)}: controllers"
    controllers = catalogue(cfg.controllers, found, where=where)
    if parameters:
        table = {**controllers[found.name].values, **parameters}
        try:
            controllers[found.name] = Configured(found, configure(found.cls, table))
        except ValueError as exc:
            raise ConfigError(f"{found.name}.{exc}") from None
    if cfg.run.fallback not in FALLBACKS and cfg.run.fallback not in controllers:
        choices = ", ".join([*FALLBACKS, *controllers])
        raise ConfigError(f"run.fallback: {cfg.run.fallback!r} is not one of {choices}")
    for cls in [*(c.found.cls for c in controllers.values()), *FALLBACKS.values()]:
        msgs.telemetry_of(cls)  # its key parses in every process of the run
    if model is not None:
        cfg = dataclasses.replace(cfg, rig=dataclasses.replace(cfg.rig, model=model))
    driven = _plant(cfg, plant, config_path)
    cfg = dataclasses.replace(cfg, rig=dataclasses.replace(cfg.rig, plant=driven.found.spec))
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration must be > 0 s, got {duration_s}")
    links, margin_deg = cfg.rig.links, cfg.trajectory.limit_margin_deg
    if trajectory_spec.endswith(RECORDING_SUFFIX):
        from lab.recording.reference import recorded_reference

        ref = recorded_reference(Path(trajectory_spec), cfg.run.sample_time_s, duration_s)
    else:
        ref = trajectory.build(
            trajectory_spec,
            cfg.trajectory,
            cfg.run.sample_time_s,
            duration_s,
            l1=links.boom_length_m,
            l2=links.arm_length_m,
        )
    bounds = driven.make(cfg.rig).limits()
    trajectory.check(ref, (tuple(bounds[0]), tuple(bounds[1])), math.radians(margin_deg))
    return RunPlan(
        cfg, config_path, controllers[found.name], controllers, trajectory_spec, ref, driven
    )


def _plant(cfg: config.LabConfig, spec: str | None, config_path: Path | None) -> Configured:
    """The run's plant (``spec``, else ``[rig] plant``) with its ``[plants.<name>]`` values."""
    found = resolve(spec or cfg.rig.plant, PLANTS)
    where = f"{config.source(config_path)}: plants"
    return catalogue(cfg.plants, found, where=where, kind=PLANTS)[found.name]


def summary(p: RunPlan, mode: str, metrics: dict[str, JointMetrics], wall_s: float) -> RunSummary:
    """The summary of a run of ``p`` (``lab.outcome``: `lab sim` and `lab up` share it)."""
    return RunSummary(
        p.controller.name,
        p.trajectory,
        p.model,
        mode,
        len(p.reference),
        len(p.reference) * p.dt,
        wall_s,
        metrics,
        plant=p.plant.name,
    )


@dataclass(frozen=True, slots=True)
class RunOptions:
    """The options of `lab up` that every daemon of the run is started with."""

    controller: str
    trajectory: str
    mode: Mode
    model: str | None
    duration_s: float | None
    config_path: Path | None
    rig: str | None
    listen: tuple[str, ...]
    connect: tuple[str, ...]
    sample_time_s: float | None = None  # over [run] sample_time_s
    plant: str | None = None  # over [rig] plant
    # the run's id, in every daemon's environment and every segment's run metadata
    run_id: str = dataclasses.field(default_factory=lambda: uuid.uuid4().hex[:16], compare=False)

    def plan(self) -> RunPlan:
        """The run's plan; ConfigError for lockstep on a plant that is not simulated."""
        p = plan(
            self.controller,
            self.trajectory,
            self.model,
            self.duration_s,
            self.config_path,
            sample_time_s=self.sample_time_s,
            plant=self.plant,
        )
        if self.mode == "lockstep":
            p.require_simulated("lockstep")
        return p

    def bus(self, cfg: config.LabConfig) -> BusConfig:
        """The bus of the run's hub: the configured one with --rig, --listen, --connect."""
        base = cfg.bus if self.rig is None else _with_rig(cfg.bus, self.rig)
        return bus_override(base, self.listen or None, self.connect)

    def argv(self) -> list[str]:
        """These options as command-line arguments."""
        args = [
            "--controller",
            self.controller,
            "--trajectory",
            self.trajectory,
            "--mode",
            self.mode,
        ]
        if self.model is not None:
            args += ["--model", self.model]
        if self.duration_s is not None:
            args += ["--duration", repr(self.duration_s)]
        if self.sample_time_s is not None:
            args += ["--sample-time", repr(self.sample_time_s)]
        if self.plant is not None:
            args += ["--plant", self.plant]
        if self.config_path is not None:
            args += ["--config", str(self.config_path)]
        if self.rig is not None:
            args += ["--rig", self.rig]
        for endpoint in self.listen:
            args += ["--listen", endpoint]
        for endpoint in self.connect:
            args += ["--connect", endpoint]
        return args


def _with_rig(cfg: BusConfig, rig: str) -> BusConfig:
    try:
        return with_rig(cfg, rig)
    except ValueError as exc:
        raise ConfigError(f"--rig: {exc}") from None
