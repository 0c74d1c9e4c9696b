"""Where controllers and plants come from: by name (the entry-point groups ``lab.controllers``
and ``lab.plants``, which the built-ins register in as any pip-installed package does), or by
file (``FILE.py:Class``) or module (``package.module:Class``); and their
``[controllers.<name>]`` and ``[plants.<name>]`` tables, checked against what each declares.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.metadata
import importlib.util
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from lab.core import control, plant
from lab.core.control import Value, configure
from lab.errors import ConfigError, PluginError, one_line


@dataclass(frozen=True, slots=True)
class Kind:
    """What plugins of one kind are: their noun, entry-point group and declaration check."""

    noun: str
    group: str
    declared: Callable[[Any], None]  # ValueError naming what is wrong with a class
    option: str  # the option that names one for a run


CONTROLLERS = Kind("controller", "lab.controllers", control.declared, "--controller")
PLANTS = Kind("plant", "lab.plants", plant.declared, "--plant")


@dataclass(frozen=True, slots=True)
class Found:
    """A controller or plant class and where it came from: its spec (what finds it again, in
    another process too) and a line for people."""

    cls: Any  # a lab.Controller or a lab.Plant subclass
    spec: str
    origin: str

    @property
    def name(self) -> str:
        return self.cls.name


@dataclass(frozen=True, slots=True)
class Configured:
    """A controller or plant with its checked parameter values: what a run makes one of."""

    found: Found
    values: Mapping[str, Value]

    @property
    def name(self) -> str:
        return self.found.name

    def make(self, *args: Any) -> Any:
        """A fresh one: a controller reset to output zero; a plant (``args``: the run's
        [rig] table), unconfigured."""
        return self.found.cls(*args, self.values)


@functools.cache
def available(kind: Kind = CONTROLLERS) -> Mapping[str, Found]:
    """Every controller (or plant) of the entry-point group, by name (the built-ins among
    them)."""
    out: dict[str, Found] = {}
    for ep in sorted(importlib.metadata.entry_points(group=kind.group), key=lambda e: e.name):
        dist = ep.dist.name if ep.dist is not None else "?"
        origin = "built-in" if dist == "lab" else f"entry point of {dist}"
        try:
            cls = ep.load()
        except Exception as exc:  # a plugin's import error is its own: name it, in one line
            raise PluginError(
                f"{kind.noun} entry point {ep.name} ({ep.value}): {one_line(exc)}"
            ) from None
        found = _checked(kind, cls, ep.name, f"{origin} ({ep.value})", f"entry point {ep.name}")
        if found.name != ep.name:
            raise PluginError(
                f"entry point {ep.name} ({ep.value}) names a {kind.noun} {found.name!r}"
            )
        out[ep.name] = found
    return MappingProxyType(out)


@functools.cache
def resolve(spec: str, kind: Kind = CONTROLLERS) -> Found:
    """The controller (or plant) ``spec`` names: a name, ``FILE.py:Class`` or
    ``package.module:Class``."""
    where, sep, attr = spec.rpartition(":")
    if not sep:
        known = available(kind)
        if spec not in known:
            raise PluginError(
                f"unknown {kind.noun} {spec!r} (known: {', '.join(known)}; or FILE.py:Class)"
            )
        return known[spec]
    if where.endswith(".py") or "/" in where:
        path = Path(where).expanduser().resolve()
        module = _load_file(path, kind)
        spec, origin = f"{path}:{attr}", f"file {path}"
    else:
        try:
            module = importlib.import_module(where)
        except Exception as exc:
            raise PluginError(f"{kind.noun} module {where}: {one_line(exc)}") from None
        origin = f"module {where}"
    cls = getattr(module, attr, None)
    if cls is None:
        raise PluginError(f"{where} has no class {attr!r}")
    return _checked(kind, cls, spec, origin, spec)


def of_class(cls: Any) -> Found:
    """A controller class given in process (a notebook's, say): the available controller if
    it is that one's class, else itself, spec ``module:Class``. PluginError if it is not a
    usable controller class."""
    name = getattr(cls, "name", None)
    known = available().get(name) if isinstance(name, str) else None
    if known is not None and known.cls is cls:
        return known
    where = f"{getattr(cls, '__module__', '?')}:{getattr(cls, '__qualname__', repr(cls))}"
    return _checked(CONTROLLERS, cls, where, f"class {where}", f"class {where}")


def _load_file(path: Path, kind: Kind) -> Any:
    if not path.is_file():
        raise PluginError(f"{kind.noun} file not found: {path}")
    digest = hashlib.sha256(str(path).encode()).hexdigest()[:12]
    name = f"lab_plugin_{path.stem}_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    loader = importlib.util.spec_from_file_location(name, path)
    if loader is None or loader.loader is None:
        raise PluginError(f"{path}: not a Python file")
    module = importlib.util.module_from_spec(loader)
    sys.modules[name] = module  # before exec: dataclasses and pickle look the module up
    try:
        loader.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise PluginError(f"{path}: cannot import: {one_line(exc)}") from None
    return module


def _checked(kind: Kind, cls: Any, spec: str, origin: str, what: str) -> Found:
    try:
        kind.declared(cls)
    except ValueError as exc:
        raise PluginError(f"{kind.noun} {what}: {exc}") from None
    return Found(cls, spec, origin)


def catalogue(
    tables: Mapping[str, Mapping[str, Any]],
    *chosen: Found,
    where: str = "controllers",
    kind: Kind = CONTROLLERS,
) -> dict[str, Configured]:
    """Every controller (or plant) a run may use (the available ones and ``chosen``), by
    name, each with its ``[controllers.<name>]`` (``[plants.<name>]``) table checked;
    ConfigError for a table naming none. ``where``: the tables' dotted key, which every error
    starts with."""
    known = dict(available(kind))
    for found in chosen:
        if found.name in known and known[found.name].spec != found.spec:
            raise PluginError(
                f"{found.spec} is named {found.name!r}, as {known[found.name].origin} is"
            )
        known[found.name] = found
    for name in tables:
        if name not in known:
            raise ConfigError(
                f"{where}.{name}: no {kind.noun} named {name!r} (known: {', '.join(known)};"
                f" a file's {kind.noun} is known when {kind.option} names it)"
            )
    out = {}
    for name, found in known.items():
        table = tables.get(name, {})
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}.{name}: expected a table")
        try:
            out[name] = Configured(found, configure(found.cls, table))
        except ValueError as exc:
            raise ConfigError(f"{where}.{name}.{exc}") from None
    return out
