"""The controller API: what a joint controller declares and does, for the paper's three and
anyone's alike.

A controller is a class with

- ``name``: how runs, configs and ``lab switch`` call it (``[controllers.<name>]``);
- ``parameters``: a :class:`Parameter` each (name, unit, default, bounds, tunable or not),
  checked once against ``[controllers.<name>]`` into ``self.params`` (a dict by name);
- ``telemetry``: a :class:`Term` each (name, unit), a value per joint and sample, which the
  controller writes into ``self.terms`` (shape (2, len(telemetry))) at each step;
- ``reset(duty0)``: clear the state so that the next step outputs ``duty0`` (a bumpless
  switch), and ``step(measured_deg, reference_deg, dt)``: the duties [boom, arm] in [-1, 1]
  from the encoder and reference angles (deg) and the sample time (s).

Plain Python is enough (:class:`Controller`). The fast path is :class:`KernelController`: a
numba kernel of :data:`KERNEL` (``@kernel``) that the in-process loop calls without leaving
machine code, and the daemons one sample at a time, so both compute the same duties.
"""

from __future__ import annotations

import math
import re
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numba
import numpy as np
from numba import types

from lab.errors import PluginError, one_line

NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
"""What a controller's, a parameter's and a term's name may be: lowercase, digits, _."""
RESERVED = frozenset({"stamp", "sample", "error"})  # telemetry message fields, not terms

Value = float | bool | str


@dataclass(frozen=True, slots=True)
class Parameter:
    """A controller's or a plant's parameter: a number in ``bounds`` (unit's; an integer if
    the default is an int), a bool, one of ``choices``, or any string (a str default).

    ``tune``: whether ``lab tune`` may move it (numbers only), within ``bounds`` or within
    the narrower (low, high) given; ``doc`` says where the default comes from.
    """

    name: str
    unit: str = ""
    default: Value = 0.0
    bounds: tuple[float, float] = (-math.inf, math.inf)
    tune: bool | tuple[float, float] = False
    choices: tuple[str, ...] = ()
    doc: str = ""

    @property
    def kind(self) -> type:
        """The type of its values: float, int, bool or str."""
        if self.choices or isinstance(self.default, str):
            return str
        return type(self.default) if isinstance(self.default, bool | int) else float

    def range(self) -> tuple[float, float] | None:
        """Where ``lab tune`` may move it, or None if it may not."""
        if self.tune is False or self.kind is not float:
            return None
        return self.bounds if self.tune is True else (float(self.tune[0]), float(self.tune[1]))

    def declared(self) -> None:
        """ValueError if the declaration cannot hold (bad name, default outside bounds)."""
        if not NAME.match(self.name):
            raise ValueError(f"parameter name {self.name!r} is not lowercase letters, digits, _")
        low, high = self.bounds
        if not low <= high:
            raise ValueError(f"{self.name}: bounds [{low:g}, {high:g}] have low > high")
        if self.choices and self.default not in self.choices:
            raise ValueError(f"{self.name}: default {self.default!r} is not one of its choices")
        if self.kind is int:
            self.check(self.default)
        if self.kind is float:
            self.check(self.default)
            tuned = self.range()
            if tuned is not None and not (
                math.isfinite(tuned[0]) and math.isfinite(tuned[1]) and low <= tuned[0]
            ):
                raise ValueError(f"{self.name}: tuned within {tuned}, not finite within bounds")
            if tuned is not None and not (tuned[0] < tuned[1] <= high):
                raise ValueError(f"{self.name}: tuned within {tuned}, not low < high in bounds")

    def check(self, value: Any) -> Value:
        """``value`` as this parameter's type, ValueError naming what is wrong."""
        kind = self.kind
        if kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f"{self.name}: expected true or false, got {value!r}")
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(f"{self.name}: expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                choices = ", ".join(map(repr, self.choices))
                raise ValueError(f"{self.name}: {value!r} is not one of {choices}")
            return value
        if isinstance(value, bool) or not isinstance(value, int if kind is int else int | float):
            wanted = "an integer" if kind is int else "a number"
            raise ValueError(f"{self.name}: expected {wanted}, got {value!r}")
        low, high = self.bounds
        if not (math.isfinite(value) and low <= value <= high):
            raise ValueError(f"{self.name} = {value:g} is outside [{low:g}, {high:g}]")
        return value if kind is int else float(value)

    def number(self, value: Value) -> float:
        """The value as a float for a kernel's parameter vector (a choice: its index)."""
        if self.kind is str and not self.choices:
            raise ValueError(f"{self.name}: a free string has no number for a kernel")
        return float(self.choices.index(value)) if self.kind is str else float(value)


@dataclass(frozen=True, slots=True)
class Term:
    """A telemetry term: one value per joint and sample, in ``unit``."""

    name: str
    unit: str = ""


class Controller:
    """A joint controller in plain Python: subclass, declare, and write ``reset`` and ``step``.

    ``self.params`` holds the checked parameter values by name; ``self.terms`` (float64,
    shape (2, len(telemetry))) is for ``step`` to fill.
    """

    name: ClassVar[str] = ""
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    telemetry: ClassVar[tuple[Term, ...]] = ()

    def __init__(self, params: Mapping[str, Value] | None = None) -> None:
        """``params``: values by name (missing ones take their defaults), checked."""
        self.params = configure(type(self), params or {})
        self.terms = np.zeros((2, len(self.telemetry)))
        self.prepare()
        self.reset(np.zeros(2))

    def prepare(self) -> None:
        """Set up what ``reset`` and ``step`` use, once ``self.params`` is set; optional."""

    @classmethod
    def check(cls, params: Mapping[str, Value]) -> None:
        """Raise ValueError if the values do not hold together (each is in its bounds
        already); override for conditions that tie parameters."""

    def reset(self, duty0: np.ndarray) -> None:
        """Clear the state: the next step outputs ``duty0`` [boom, arm] (in [-1, 1])."""
        raise NotImplementedError

    def set(self, params: Mapping[str, Value]) -> None:
        """Take new parameter values (all of them, checked) between two samples, the state
        kept (``lab set``); override if the controller keeps values derived from them."""
        self.params = dict(params)

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        """The duties [boom, arm] in [-1, 1] from the encoder and reference angles (deg) of
        this sample; dt, the sample time, s. Fills ``self.terms``."""
        raise NotImplementedError


def configure(cls: Any, table: Mapping[str, Any]) -> dict[str, Value]:
    """The values of ``cls``'s parameters (a controller's or a plant's class): ``table``'s,
    checked, with defaults for the rest.
    ValueError naming the key for an unknown name, a value out of bounds, or one that
    ``cls.check`` refuses."""
    declared = {p.name: p for p in cls.parameters}
    unknown = sorted(set(table) - set(declared))
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown parameter (known: {', '.join(declared) or 'none'})"
        )
    values = {n: p.check(table[n]) if n in table else p.default for n, p in declared.items()}
    cls.check(values)
    return values


def checked_duty(duty: object) -> np.ndarray:
    """``duty`` as two float64 duties clipped to [-1, 1]; ValueError if it is not two finite
    numbers (what a controller's step returned)."""
    out = np.asarray(duty, dtype=np.float64)
    if out.shape != (2,) or not np.all(np.isfinite(out)):
        raise ValueError(f"returned {duty!r}, not two finite duties")
    return np.clip(out, -1.0, 1.0)


KERNEL = types.void(
    types.float64[::1],  # p: the parameter vector, as KernelController.vector gives it
    types.float64[:, ::1],  # s: the state, (2, STATE) per joint, kept between samples
    types.float64[::1],  # measured_deg: encoder angles [boom, arm], deg
    types.float64[::1],  # reference_deg: reference angles [boom, arm], deg
    types.float64,  # dt: sample time, s
    types.float64[::1],  # duty: written, [boom, arm] in [-1, 1]
    types.float64[:, ::1],  # terms: written, (2, len(telemetry))
)
"""The signature of a controller kernel: one sample of both joints."""


_KERNELS: weakref.WeakSet[Any] = weakref.WeakSet()  # the dispatchers @kernel made


def kernel(func: Callable[..., None]) -> Any:
    """Make ``func`` a controller kernel of signature :data:`KERNEL`, cached on disk. It is
    compiled (or loaded from the cache) when the first controller of it is made
    (:func:`compiled`), not on import: a process that only lists or plans controllers (the
    trajectory, ``lab up``, ``lab controllers``) never starts numba's compiler."""
    dispatcher = numba.njit(cache=True)(func)
    _KERNELS.add(dispatcher)
    return dispatcher


def compiled(step: Any, owner: str = "") -> Any:
    """The kernel ``step`` compiled for :data:`KERNEL` alone (another signature is then a
    TypeError, as for an eagerly compiled one); PluginError naming ``owner`` (its class) if
    it does not compile. Without the JIT, ``step`` itself."""
    if numba.config.DISABLE_JIT or _typed(step):  # type: ignore[attr-defined]
        return step
    try:
        step.compile(KERNEL.args)
    except numba.core.errors.NumbaError as exc:
        name = f"{owner}.kernel" if owner else step.__name__
        raise PluginError(f"{name} does not compile: {one_line(exc)}") from None
    step.disable_compile()
    return step


def _typed(step: Any) -> bool:
    """Whether the dispatcher ``step`` is compiled for :data:`KERNEL`."""
    return KERNEL.args in (tuple(s) for s in step.signatures)


class KernelController(Controller):
    """A controller whose step is a numba kernel (``@kernel``), a fast path for the loop.

    Declare ``kernel`` and ``state_size`` (floats per joint); ``reset`` sets ``self.state``. The
    kernel gets the parameters as one float64 vector in declaration order (:meth:`vector`).
    """

    kernel: ClassVar[Any]
    state_size: ClassVar[int] = 0

    def __init__(self, params: Mapping[str, Value] | None = None) -> None:
        compiled(type(self).kernel, type(self).__name__)
        super().__init__(params)

    def prepare(self) -> None:
        self.p = self.vector(self.params)
        self.state = np.zeros((2, self.state_size))
        self.duty = np.zeros(2)

    def set(self, params: Mapping[str, Value]) -> None:
        super().set(params)
        self.p[:] = self.vector(self.params)  # in place: the loop holds the vector

    @classmethod
    def vector(cls, values: Mapping[str, Value]) -> np.ndarray:
        """The parameter vector of ``values``: floats in declaration order (bool 0/1, a
        choice its index)."""
        return np.array([p.number(values[p.name]) for p in cls.parameters], dtype=np.float64)

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        type(self).kernel(
            self.p,
            self.state,
            np.asarray(measured_deg, dtype=np.float64),
            np.asarray(reference_deg, dtype=np.float64),
            dt,
            self.duty,
            self.terms,
        )
        return self.duty.copy()


def declared(cls: Any) -> None:
    """ValueError naming what is wrong if ``cls`` is not a usable controller class."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"{cls!r} is not a subclass of lab.Controller")
    if not NAME.match(cls.name or ""):
        raise ValueError(f"{cls.__name__}.name {cls.name!r} is not lowercase letters, digits, _")
    for method in ("reset", "step"):
        if getattr(cls, method) is getattr(Controller, method):
            raise ValueError(f"{cls.__name__} does not define {method}()")
    names = [p.name for p in cls.parameters] + [t.name for t in cls.telemetry]
    if len(set(names)) < len(names):
        raise ValueError(f"{cls.__name__}: a parameter or term name is declared twice")
    declared_parameters(cls)
    for t in cls.telemetry:
        if not isinstance(t, Term) or not NAME.match(t.name) or t.name in RESERVED:
            raise ValueError(f"{cls.__name__}: telemetry term {t!r} is not a Term with a free name")
    if issubclass(cls, KernelController):
        step = getattr(cls, "kernel", None)
        usable = isinstance(step, numba.core.registry.CPUDispatcher) and (
            step in _KERNELS or _typed(step)
        )
        if not (usable or (numba.config.DISABLE_JIT and callable(step))):  # type: ignore[attr-defined]
            raise ValueError(f"{cls.__name__}.kernel is not compiled with @lab.kernel")


def declared_parameters(cls: type) -> None:
    """ValueError naming what is wrong if ``cls.parameters`` (a controller's or a plant's) is
    not a tuple of sound :class:`Parameter` declarations that ``cls.check`` takes as defaults."""
    for p in cls.parameters:  # type: ignore[attr-defined]
        if not isinstance(p, Parameter):
            raise ValueError(f"{cls.__name__}.parameters holds {p!r}, not a lab.Parameter")
        p.declared()
    names = [p.name for p in cls.parameters]  # type: ignore[attr-defined]
    if len(set(names)) < len(names):
        raise ValueError(f"{cls.__name__}: a parameter name is declared twice")
    cls.check({p.name: p.default for p in cls.parameters})  # type: ignore[attr-defined]
