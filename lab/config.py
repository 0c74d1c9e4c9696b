"""TOML configuration, validated once into the frozen dataclasses that lab.core defines.

The values live in one place, ``lab/configs/default.toml``; a user file given with
``--config`` (the checkout's ``configs/`` holds examples) is merged over it (tables
recursively, other values replaced), so it only needs the keys it changes. Every problem
is reported as one ConfigError naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from lab.bus.config import BusConfig
from lab.core.rig import RigParams
from lab.core.trajectory import TrajectoryConfig
from lab.errors import ConfigError

DEFAULT_PATH = Path(__file__).parent / "configs" / "default.toml"

T = TypeVar("T")

dataclass_frozen = dataclasses.dataclass(frozen=True, slots=True)


def read_toml(path: Path) -> dict[str, Any]:
    """Parse one TOML file, mapping every failure to a one-line ConfigError."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: not UTF-8 at byte {exc.start}") from None


def dumps(table: Mapping[str, Any], header: str = "") -> str:
    """A TOML override file of nested tables of numbers, bools, strings and arrays (what
    ``lab identify``, ``lab tune`` and ``lab params save`` write); ``header`` lines become
    comments. Floats keep every digit (repr), so the file reads back to the same values."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        return repr(float(v)) if isinstance(v, float) else str(v)

    def section(name: str, t: Mapping[str, Any]) -> list[str]:
        plain = [f"{k} = {value(v)}" for k, v in t.items() if not isinstance(v, Mapping)]
        lines = ([f"[{name}]"] if name and plain else []) + plain
        for k, v in t.items():
            if isinstance(v, Mapping):
                sub = section(f"{name}.{k}" if name else k, v)
                lines += ["", *sub] if sub and sub[0].startswith("[") else sub
        return lines

    comments = [f"# {line}" for line in header.splitlines()]
    return "\n".join([*comments, *section("", table)]).strip("\n") + "\n"


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge ``over`` into a copy of ``base``: tables merge, other values replace."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def raw(path: Path | None = None, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The default table, with the file at ``path`` merged over it when given, then the
    nested table ``overrides`` (a campaign's run: its config file, axis values and draws)."""
    data = read_toml(DEFAULT_PATH)
    data = merge(data, read_toml(path)) if path is not None else data
    return merge(data, overrides) if overrides else data


def build(cls: type[T], value: Any, where: str) -> T:
    """Build dataclass ``cls`` from a TOML table, checking keys and types recursively.

    ``where`` is the dotted key of ``value`` and prefixes every error. Range checks are the
    dataclasses' own ``__post_init__``; their ValueError is reported with ``where``.
    """
    return _convert(cls, value, where)


def _key(where: str, name: str) -> str:
    """The dotted key of ``name`` inside the table at ``where`` ("" for the root)."""
    return f"{where}.{name}" if where else name


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table, got {_kind(value)}")
        hints = get_type_hints(tp)
        fields = {f.name: f for f in dataclasses.fields(tp) if f.init}
        unknown = sorted(set(value) - set(fields))
        if unknown:
            known = ", ".join(fields)
            raise ConfigError(f"{_key(where, unknown[0])}: unknown key (known: {known})")
        kwargs = {}
        for name, field in fields.items():
            if name in value:
                kwargs[name] = _convert(hints[name], value[name], _key(where, name))
            elif (
                field.default is dataclasses.MISSING
                and field.default_factory is dataclasses.MISSING
            ):
                raise ConfigError(f"{_key(where, name)}: missing key")
        try:
            return tp(**kwargs)
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    if tp is Any:
        return value
    if origin is Mapping:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table, got {_kind(value)}")
        inner = get_args(tp)[1]
        return {k: _convert(inner, v, _key(where, k)) for k, v in value.items()}
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, choices))}")
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for arg in get_args(tp):
            try:
                return _convert(arg, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0])
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected an array, got {_kind(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {_kind(value)}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {_kind(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_kind(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_kind(value)}")
        return value
    raise TypeError(f"{where}: unsupported config type {tp!r}")  # a programming error


def _kind(value: Any) -> str:
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(value), f"{type(value).__name__} {value!r}"
    )


def load_section(name: str, cls: type[T], path: Path | None = None) -> T:
    """Build one top-level table of the merged configuration into ``cls``."""
    data = raw(path)
    if name not in data:
        raise ConfigError(f"{name}: missing table")
    return build(cls, data[name], name)


@dataclass_frozen
class RunConfig:
    """Timing of a run: the sample time T (s; paper: 1 ms) and the device's patience."""

    sample_time_s: float
    command_deadline: float  # realtime: fraction of T the device waits for command k
    watchdog_ms: float  # realtime: PWM to zero after this long without a fresh command
    lockstep_timeout_s: float  # lockstep: a command this late is a fault
    cpus: Literal["auto", "none"] | tuple[int, ...]  # the loop pair's CPUs (lab.runtime.placement)
    realtime_priority: int  # SCHED_FIFO priority of the loop pair, 1..99; 0: the default policy
    fallback: str  # what replaces a failing controller: hold, zero or a controller's name
    step_budget: float  # realtime: a controller step longer than this fraction of T overruns
    overruns: int  # overruns in a row that hand the run over to the fallback
    degraded_late_share: float  # realtime: more late commands than this share: degraded
    block: int  # samples a message on every topic (the loop's link: each state, command alone)

    def __post_init__(self) -> None:
        if not 0 < self.sample_time_s <= 0.1:
            raise ValueError(f"sample_time_s must be in (0, 0.1], got {self.sample_time_s}")
        if not 0 < self.command_deadline < 1:
            raise ValueError(f"command_deadline must be in (0, 1), got {self.command_deadline}")
        if not self.watchdog_ms > 0 or not self.lockstep_timeout_s > 0:
            raise ValueError("watchdog_ms and lockstep_timeout_s must be > 0")
        if not isinstance(self.cpus, str) and (not self.cpus or min(self.cpus) < 0):
            raise ValueError(f"cpus must be 'auto', 'none' or CPU numbers >= 0, got {self.cpus}")
        if not 0 <= self.realtime_priority <= 99:
            raise ValueError(f"realtime_priority must be in 0..99, got {self.realtime_priority}")
        if not (self.step_budget > 0 and self.overruns >= 1):
            raise ValueError("step_budget must be > 0 and overruns >= 1")
        if not 0 <= self.degraded_late_share <= 1:
            raise ValueError(
                f"degraded_late_share must be in [0, 1], got {self.degraded_late_share}"
            )
        if not 1 <= self.block <= 1000:
            raise ValueError(f"block must be in 1..1000, got {self.block}")


@dataclass_frozen
class TriggerConfig:
    """``[record.triggers]``: record only windows around the samples where one of ``when``
    held (lab.core.triggers), from ``pre_s`` before to ``post_s`` after; none: the whole run."""

    when: tuple[str, ...]  # event kinds or conditions on lab.load's columns
    pre_s: float  # s kept before each trigger
    post_s: float  # s kept after it

    def __post_init__(self) -> None:
        if not (self.pre_s >= 0 and self.post_s >= 0):
            raise ValueError(f"pre_s and post_s must be >= 0, got {self.pre_s}, {self.post_s}")


@dataclass_frozen
class RecordConfig:
    """How the recorder writes: chunk compression, segments, restarts by `lab up`, the
    seconds it holds for `lab snapshot`, and triggers."""

    compression: Literal["zstd", "lz4", "none"]
    split_size_mb: float  # a new segment once the file holds this many MB (1e6 bytes); 0: never
    split_duration_s: float  # a new segment after this many s of log time; 0: never
    restart: tuple[str, ...]  # daemons lab up restarts when they die: only "recorder" can be
    ring_s: float  # the newest seconds of the bus the recorder holds for lab snapshot
    triggers: TriggerConfig

    def __post_init__(self) -> None:
        if not (self.split_size_mb >= 0 and self.split_duration_s >= 0):
            raise ValueError("split_size_mb and split_duration_s must be >= 0")
        if not self.ring_s > 0:
            raise ValueError(f"ring_s must be > 0, got {self.ring_s}")
        if set(self.restart) - {"recorder"}:
            raise ValueError(f"restart: only the recorder can be restarted, not {self.restart}")


@dataclass_frozen
class LabConfig:
    """The whole resolved configuration of a run."""

    run: RunConfig
    record: RecordConfig
    rig: RigParams
    controllers: Mapping[str, Mapping[str, Any]]  # [controllers.<name>] tables (lab.plugins)
    plants: Mapping[str, Mapping[str, Any]]  # [plants.<name>] tables (lab.plugins)
    trajectory: TrajectoryConfig
    bus: BusConfig


def with_sample_time(cfg: LabConfig, sample_time_s: float | None) -> LabConfig:
    """``cfg`` at the sample time ``sample_time_s`` (s; None: as it is), as ``--sample-time``
    gives it; ConfigError naming the option if [run] refuses it."""
    if sample_time_s is None:
        return cfg
    try:
        run = dataclasses.replace(cfg.run, sample_time_s=sample_time_s)
    except ValueError as exc:
        raise ConfigError(f"--sample-time: {exc}") from None
    return dataclasses.replace(cfg, run=run)


def load(path: Path | None = None, overrides: Mapping[str, Any] | None = None) -> LabConfig:
    """The default configuration with the file at ``path`` and ``overrides`` merged over it
    (:func:`raw`), validated."""
    try:
        return build(LabConfig, raw(path, overrides), "")
    except ConfigError as exc:  # the file, then the key: "typo.toml: run.block ..."
        raise ConfigError(f"{source(path)}: {exc}") from None


def source(path: Path | None) -> str:
    """How errors name the configuration ``path``: the file, or "default"."""
    return str(path) if path is not None else "default"
