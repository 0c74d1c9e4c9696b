"""The notebook API: ``lab.sim`` and ``lab.compare``, the in-process loop of ``lab sim`` as
Python calls that return pandas frames.

Units are the CLI's: durations in s, angles and errors in degrees (the frame's and the
metrics' column names carry their units, :mod:`lab.analysis.frames`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import get_args, get_type_hints

import numpy as np
import pandas as pd

from lab import analysis, runplan
from lab.analysis.compare import CONTROLLERS, comparison_table, simulated
from lab.core import rig
from lab.core.control import Controller, Value
from lab.core.loop import SimResult
from lab.errors import ConfigError, PluginError
from lab.plugins import Found, of_class, resolve
from lab.recording.operations import recorded_operations

ControllerLike = str | type[Controller] | Controller
"""What ``lab.sim`` runs: a name ("fpid"), a spec ("FILE.py:Class", "package.module:Class"),
a subclass of lab.Controller, or an instance of one."""

MODELS: tuple[str, ...] = get_args(get_type_hints(rig.RigParams)["model"])  # full, reduced


@dataclass(frozen=True, slots=True)
class Simulation:
    """One in-process run: what it ran and its samples."""

    controller: str  # the controller's name
    trajectory: str  # the trajectory spec
    model: str  # the rig model, "full" or "reduced"
    parameters: Mapping[str, Value]  # the controller's parameter values, by name
    frame: pd.DataFrame = field(repr=False)  # one row per sample, as lab.load gives it
    metrics: pd.DataFrame = field(repr=False)  # rows boom, arm: max |e|, RMS, IAE, p2p (deg)
    result: SimResult = field(repr=False)  # the raw arrays (SI units) of lab.core.loop


def sim(
    controller: ControllerLike = "fpid",
    trajectory: str | os.PathLike[str] = "circle",
    model: str | None = None,
    config: str | os.PathLike[str] | None = None,
    duration: float | None = None,
    events: str | os.PathLike[str] | None = None,
    plant: str | None = None,
    **parameters: Value,
) -> Simulation:
    """Run the closed loop at the configured sample time (1 ms by default) in process, as
    ``lab sim`` does, and return the run's frame and metrics.

    ``controller``: a name or spec, run with its ``[controllers.<name>]`` values; a class,
    as a spec would be (its table, if ``config`` has one, then the defaults); ``parameters``
    (in the parameters' own units, ``lab controllers`` lists them) override those values,
    checked as the table is. An instance runs as it is, reset to output zero first: no
    ``parameters`` then. ``trajectory``: steps, circle, prbs, chirp, a CSV or a recording;
    ``model``: "full" or "reduced" (default: the config's); ``config``: a TOML file merged
    over the defaults (``--config``); ``duration``: s (default: the trajectory's);
    ``events``: a recording whose switches and parameter sets the run takes at their
    recorded samples (``--events``); ``plant``: a simulated plant's name or spec (default
    ``[rig] plant``: the excavator).

    Raises a LabError with a one-line message: ConfigError for a bad parameter
    (``pid.kp_v_per_deg = 5000 is outside [-1000, 1000]``), option or file, PluginError
    for a controller that cannot be found or used, TrajectoryError, Unreachable,
    OperationError for a recorded switch or set this run cannot take.
    """
    instance = controller if isinstance(controller, Controller) else None
    if instance is not None and parameters:
        raise ConfigError(
            f"{instance.name}: an instance runs with its own parameters, not "
            f"{', '.join(sorted(parameters))} (pass its class to set them)"
        )
    if model is not None and model not in MODELS:
        raise ConfigError(f"model: {model!r} is not one of {', '.join(map(repr, MODELS))}")
    p = runplan.plan_found(
        _found(controller),
        os.fspath(trajectory),
        model,
        duration,
        None if config is None else Path(config),
        parameters,
        plant=plant,
    )
    p.require_simulated("lab.sim")
    if instance is not None:
        instance.reset(np.zeros(2))
    c = p.controller.make() if instance is None else instance
    ops = () if events is None else recorded_operations(Path(events), p.dt)
    result, frame = simulated(p, c, ops)
    return Simulation(
        c.name, p.trajectory, p.model, dict(c.params), frame, analysis.metrics(frame), result
    )


def compare(
    controllers: Sequence[ControllerLike] = CONTROLLERS,
    trajectory: str | os.PathLike[str] = "circle",
    model: str | None = None,
    config: str | os.PathLike[str] | None = None,
    duration: float | None = None,
) -> pd.DataFrame:
    """Run each of ``controllers`` (anything :func:`sim` takes; default the paper's three)
    on the same plan, in process, and return ``lab compare``'s table without the paper's
    columns: rows (joint, metric) with max |e|, peak-to-peak e, RMS e (deg), IAE (deg s) and
    the max |e| and peak-to-peak reductions against PID (%); a column per controller, headed
    PID, FPID, FN for the paper's three, else by its name.

    The reductions are against the "pid" of ``controllers``: NaN for PID itself, and for
    every controller if "pid" is not among them (add it to have them). The other arguments
    are :func:`sim`'s. ConfigError for a string, no controllers, or two of one name.
    """
    if isinstance(controllers, str):  # (a str is a sequence too: of letters)
        raise ConfigError(f"compare: expected a list of controllers, got {controllers!r}")
    if not controllers:
        raise ConfigError("compare: no controllers to compare")
    frames: dict[str, pd.DataFrame] = {}
    for c in controllers:
        run = sim(c, trajectory, model, config, duration)
        if run.controller in frames:
            raise ConfigError(f"compare: controller {run.controller!r} is given twice")
        frames[run.controller] = run.frame
    return comparison_table(frames)


def _found(controller: object) -> Found:
    if isinstance(controller, str):
        return resolve(controller)
    if isinstance(controller, Controller):
        return of_class(type(controller))
    if isinstance(controller, type):
        return of_class(controller)
    raise PluginError(
        f"controller {controller!r}: expected a name, FILE.py:Class, or a lab.Controller"
        " subclass or instance"
    )
