"""A campaign file, validated once into the runs it names, in a fixed order.

A campaign is a TOML file::

    [campaign]
    seed = 0               # the draws' seed: the same file and seed, the same table
    repetitions = 1        # each run this many times (the in-process loop is deterministic)
    config = "base.toml"   # optional, beside this file: merged over the defaults first
    reference = "fn"       # the controller the others are paired against (default: the first)

    [axes]                 # crossed: every combination is a run, for every draw
    controller = ["pid", "fpid", "fn", "pid-tuned"]
    trajectory = ["circle", "steps"]
    "controllers.pid.kp_v_per_deg" = [10.0, 15.0]   # any configuration key

    [draws]                # Monte Carlo over numeric [rig] keys
    count = 50
    [draws.parameters]
    "rig.mmp.bulk_modulus_pa" = { distribution = "uniform", relative = 0.2 }

    [variants.pid-tuned]   # a controller of its own: a controller and parameter values
    controller = "pid"
    kp_v_per_deg = 19.6

The axes ``controller``, ``trajectory``, ``model`` and ``plant`` are what ``lab sim`` takes
as options; any other axis is a dotted configuration key. A draw is ``uniform`` (``relative``
r: nominal x (1 + U(-r, r)); ``absolute`` a: nominal + U(-a, a)) or ``normal`` (the same
with N(0, r) or N(0, a)). Each drawn key has its own random stream, seeded by the seed and
the key, so adding a key leaves the others' draws as they were; draw ``i`` is the same for
every combination of the axes, so the runs of one draw are paired.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lab import config, runplan
from lab.errors import ConfigError, LabError
from lab.plugins import resolve

OPTIONS = ("controller", "trajectory", "model", "plant")  # the axes lab sim takes as options
DEFAULTS: dict[str, Any] = {"controller": "fpid", "trajectory": "circle"}
Distribution = Literal["uniform", "normal"]


@dataclass(frozen=True, slots=True)
class _Head:
    """The ``[campaign]`` table."""

    seed: int = 0
    repetitions: int = 1
    config: str = ""  # beside the campaign file; "": none
    reference: str = ""  # "": the first controller of the axis

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.repetitions < 1:
            raise ValueError(f"repetitions must be >= 1, got {self.repetitions}")


@dataclass(frozen=True, slots=True)
class _Spread:
    """One ``[draws.parameters]`` entry: a distribution and one of its spreads."""

    distribution: Distribution
    relative: float | None = None
    absolute: float | None = None

    def __post_init__(self) -> None:
        spreads = (("relative", self.relative), ("absolute", self.absolute))
        given = [(k, v) for k, v in spreads if v is not None]
        if len(given) != 1:
            raise ValueError("give one of relative or absolute")
        name, spread = given[0]
        if not (math.isfinite(spread) and spread > 0):
            raise ValueError(f"{name}: expected a number > 0, got {spread!r}")


@dataclass(frozen=True, slots=True)
class _Draws:
    """The ``[draws]`` table."""

    count: int = 0
    parameters: Mapping[str, _Spread] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.count < 0:
            raise ValueError(f"count must be >= 0, got {self.count}")
        if bool(self.count) != bool(self.parameters):
            raise ValueError("a count > 0 needs [draws.parameters], and they need a count")


@dataclass(frozen=True, slots=True)
class _File:
    """A campaign file's tables, their keys and types checked (``config.build``)."""

    campaign: _Head = field(default_factory=_Head)
    axes: Mapping[str, Any] = field(default_factory=dict)
    draws: _Draws = field(default_factory=_Draws)
    variants: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Draw:
    """A distribution over one numeric ``[rig]`` key: its spread is relative (a fraction of
    the nominal value) or absolute (in the key's unit)."""

    key: str  # dotted, "rig.mmp.bulk_modulus_pa"
    distribution: Distribution
    spread: float  # uniform: the half-width; normal: the standard deviation
    relative: bool

    def values(self, nominal: float, count: int, seed: int) -> np.ndarray:
        """``count`` values about ``nominal``, from this key's own stream of ``seed``."""
        rng = np.random.default_rng([seed, zlib.crc32(self.key.encode())])
        if self.distribution == "uniform":
            x = rng.uniform(-self.spread, self.spread, count)
        else:
            x = rng.normal(0.0, self.spread, count)
        return nominal * (1.0 + x) if self.relative else nominal + x


@dataclass(frozen=True, slots=True)
class Run:
    """One row's inputs, self-contained (no file of the campaign's is read where it runs)."""

    index: int  # the row's place in the campaign's order
    labels: dict[str, Any]  # axis name -> value: the row's axis columns
    controller: str  # the controller's spec (a variant's controller)
    parameters: dict[str, Any]  # over its [controllers.<name>] table (a variant's values)
    trajectory: str
    model: str | None
    plant: str | None
    overrides: dict[str, Any]  # the nested table merged over the defaults
    draw: int  # -1: no draws
    drawn: dict[str, float] = field(default_factory=dict)  # key -> its drawn value
    repetition: int = 0

    def plan(self) -> runplan.RunPlan:
        """The run's plan (``lab.runplan``), as ``lab sim`` makes it."""
        return runplan.plan_found(
            resolve(self.controller),
            self.trajectory,
            self.model,
            None,
            None,
            self.parameters,
            plant=self.plant,
            overrides=self.overrides,
        )


@dataclass(frozen=True, slots=True)
class Campaign:
    """A validated campaign: its runs in order, and what they were made of."""

    path: Path
    seed: int
    repetitions: int
    axes: dict[str, tuple[Any, ...]]  # axis -> its values, every axis a row has a column for
    draws: tuple[Draw, ...]
    count: int  # draws per combination of the axes; 0: none
    runs: tuple[Run, ...]
    reference: str  # the controller (axis value) the report pairs the others against

    @property
    def digest(self) -> str:
        """What identifies the campaign's rows: the same runs, the same digest."""
        inputs = [(r.labels, r.controller, r.parameters, r.trajectory, r.model, r.plant,
                   r.overrides, r.draw, r.drawn, r.repetition) for r in self.runs]  # fmt: skip
        return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]


def load(path: Path) -> Campaign:
    """The campaign in the TOML file at ``path``; ConfigError naming the file and the key for
    an unknown key, a distribution that cannot be drawn, an empty grid, or a run that would
    not plan (each run is planned here, before any runs)."""
    data = config.read_toml(path)
    try:
        return _campaign(path, data)
    except LabError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _campaign(path: Path, data: dict[str, Any]) -> Campaign:
    tables = config.build(_File, data, "")
    head = tables.campaign
    seed, reps = head.seed, head.repetitions
    base = config.read_toml(path.parent / head.config) if head.config else {}
    nominal = config.raw(None, base)
    variants = _variants(tables.variants)
    axes = _axes(tables.axes, nominal)
    draws, count = _draws(tables.draws, nominal), tables.draws.count
    reference = head.reference or axes["controller"][0]
    if reference not in axes["controller"]:
        raise ConfigError(f"campaign.reference: {reference!r} is not on the controller axis")
    drawn = {d.key: d.values(_value(nominal, d.key), count, seed) for d in draws}
    runs = []
    for i in range(max(count, 1)):
        values, draw = {k: float(v[i]) for k, v in drawn.items()}, i if count else -1
        for combination in itertools.product(*axes.values()):
            labels = dict(zip(axes, combination))
            for rep in range(reps):
                runs.append(_run(len(runs), labels, variants, base, values, draw, rep))
    _check(runs)
    return Campaign(path, seed, reps, axes, draws, count, tuple(runs), reference)


def _run(
    index: int,
    labels: dict[str, Any],
    variants: dict[str, tuple[str, dict[str, Any]]],
    base: dict[str, Any],
    drawn: dict[str, float],
    draw: int,
    repetition: int,
) -> Run:
    label = labels["controller"]
    spec, parameters = variants.get(label, (label, {}))
    overrides = base
    for key, value in [*((k, v) for k, v in labels.items() if k not in OPTIONS), *drawn.items()]:
        overrides = config.merge(overrides, _nested(key, value))
    return Run(
        index,
        labels,
        spec,
        parameters,
        labels["trajectory"],
        labels.get("model"),
        labels.get("plant"),
        overrides,
        draw,
        drawn,
        repetition,
    )


def _check(runs: list[Run]) -> None:
    """Plan every run whose reference may differ from those planned (once per combination of
    the axes and drawn link lengths, which move the inverse kinematics); of the other draws
    only the configuration is validated."""
    planned: set[str] = set()
    for r in runs:
        links = {k: v for k, v in r.drawn.items() if k.startswith("rig.links.")}
        combination = json.dumps([r.labels, r.parameters, links], sort_keys=True)
        try:
            if combination in planned:
                config.load(None, r.overrides)
            else:
                r.plan().require_simulated("a campaign")
                planned.add(combination)
        except LabError as exc:
            where = ", ".join(f"{k} {v}" for k, v in r.labels.items())
            draw = f", draw {r.draw}" if r.draw >= 0 else ""
            raise ConfigError(f"run {r.index} ({where}{draw}): {exc}") from None


def _axes(table: Mapping[str, Any], nominal: Mapping[str, Any]) -> dict[str, tuple[Any, ...]]:
    axes: dict[str, tuple[Any, ...]] = {}
    for key in (*OPTIONS, *(k for k in table if k not in OPTIONS)):
        if key not in table:
            if key in DEFAULTS:
                axes[key] = (DEFAULTS[key],)
            continue
        values = table[key]
        if not isinstance(values, list) or not values:
            raise ConfigError(f"axes.{key}: expected a non-empty array of values, got {values!r}")
        if len({json.dumps(v) for v in values}) != len(values):
            raise ConfigError(f"axes.{key}: a value is given twice")
        if key in OPTIONS:
            for v in values:
                _string(v, f"axes.{key}")
        elif not key.startswith("controllers."):
            current = _value(nominal, key, f"axes.{key}")
            for v in values:
                if type(v) is not type(current) and not (_number(v) and _number(current)):
                    raise ConfigError(f"axes.{key}: {v!r} is not a {type(current).__name__}")
        axes[key] = tuple(values)
    return axes


def _draws(table: _Draws, nominal: Mapping[str, Any]) -> tuple[Draw, ...]:
    draws = []
    for key, spec in table.parameters.items():
        where = f"draws.parameters.{key}"
        if not key.startswith("rig."):
            raise ConfigError(f"{where}: only [rig] keys are drawn")
        if not _number(_value(nominal, key, where)):
            raise ConfigError(f"{where}: not a number in the configuration")
        spread = spec.relative if spec.relative is not None else spec.absolute
        assert spread is not None  # _Spread holds one
        draws.append(Draw(key, spec.distribution, spread, spec.relative is not None))
    return tuple(draws)


def _variants(table: Mapping[str, Any]) -> dict[str, tuple[str, dict[str, Any]]]:
    out = {}
    for label, spec in table.items():
        if not isinstance(spec, Mapping) or "controller" not in spec:
            raise ConfigError(f"variants.{label}: expected a table with controller = ...")
        parameters = {k: v for k, v in spec.items() if k != "controller"}
        out[label] = (_string(spec["controller"], f"variants.{label}.controller"), parameters)
    return out


def _value(table: Mapping[str, Any], key: str, where: str | None = None) -> Any:
    """The value at dotted ``key`` of ``table``; ConfigError (at ``where``) if there is none."""
    node: Any = table
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"{where or key}: {key!r} is not a configuration key")
        node = node[part]
    if isinstance(node, Mapping):
        raise ConfigError(f"{where or key}: {key!r} is a table, not a value")
    return node


def _nested(key: str, value: Any) -> dict[str, Any]:
    out: Any = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    return value


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
