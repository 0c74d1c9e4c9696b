"""The plant API: the rig a device drives, simulated or real, the excavator's and anyone's alike.

A plant is a class with

- ``name``: how runs and configs call it (``[rig] plant``, ``--plant``, ``[plants.<name>]``);
- ``parameters``: a :class:`lab.Parameter` each, checked once against ``[plants.<name>]``
  into ``self.params``, as a controller's are; ``self.rig`` is the run's ``[rig]`` table
  (:class:`lab.core.rig.RigParams`: its ``encoder`` and ``limits`` serve any rig);
- ``simulated``: True if its time passes only in :meth:`Plant.write` (a simulator), so that
  lockstep and ``lab sim`` may run it; a real rig's time passes on the wall clock;
- ``has_truth``: True if :meth:`Plant.truth` gives ground truth (``messages.RigTruth``'s
  fields; only a simulator knows it).

Its lifecycle is ros2_control's: unconfigured, then ``configure(q0, dt)`` (open the
hardware, or set the simulator at rest), inactive, ``activate()`` (drives enabled, output
zero), active, ``deactivate()`` (output zero, drives disabled), inactive, ``cleanup()``
(hardware released). The constructor does no input or output: a run makes a plant to read
its limits before any process starts. While active, each sample k the device calls
``read()`` (encoder counts int64[2] and the joint angles rad[2] they stand for), then
``write(duty, dt)``: hold the duties [boom, arm] in [-1, 1] for the next ``dt`` s (a
simulator advances by dt; a real rig sends them and returns). ``off()`` zeroes the output
at once, from any state after ``configure``. A plant that fails raises :class:`PlantFault`
with one line; the device then emits a ``fault`` event, turns the output off and exits 1.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any, ClassVar

import numpy as np

from lab.core import limits
from lab.core.control import NAME, Parameter, Value, configure, declared_parameters
from lab.core.rig import RigParams
from lab.errors import LabError, one_line


class PlantFault(LabError):
    """The plant failed (a drive silent, a bus error): the device stops the run, output off."""

    exit_code = 1


class Plant:
    """A rig the device drives: subclass, declare, and write the lifecycle, ``read``, ``write``
    and ``off``. ``self.params`` holds the checked parameter values by name."""

    name: ClassVar[str] = ""
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    simulated: ClassVar[bool] = False
    has_truth: ClassVar[bool] = False

    def __init__(self, rig: RigParams, params: Mapping[str, Value] | None = None) -> None:
        """``rig``: the run's [rig] table; ``params``: values by name (defaults for the
        rest), checked. No input or output here."""
        self.rig = rig
        self.params = configure(type(self), params or {})

    @classmethod
    def check(cls, params: Mapping[str, Value]) -> None:
        """Raise ValueError if the values do not hold together; override if they tie."""

    def limits(self) -> np.ndarray:
        """The soft limits the device holds commands within, rad [joint, (min, max)]:
        ``[rig.limits]`` boom_deg and arm_deg by default."""
        return limits.joint_bounds(self.rig.limits)

    def configure(self, q0: tuple[float, float], dt: float) -> None:
        """Make the plant ready to activate, at sample time ``dt`` (s); a simulator starts at
        rest at joint angles ``q0`` (rad), a real rig is where it is."""

    def activate(self) -> None:
        """Enable the output (zero duty) before the first sample."""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """This sample's encoder counts (int64[2]) and the angles they stand for (rad[2])."""
        raise NotImplementedError

    def write(self, duty: np.ndarray, dt: float) -> None:
        """Hold ``duty`` [boom, arm] in [-1, 1] for the next ``dt`` s."""
        raise NotImplementedError

    def off(self) -> None:
        """Zero the output now."""
        raise NotImplementedError

    def truth(self) -> np.ndarray:
        """Ground truth now, float64[NTRUTH] in ``messages.RigTruth``'s order (``has_truth``)."""
        raise NotImplementedError

    def deactivate(self) -> None:
        """Zero the output and disable it, after the last sample."""
        self.off()

    def cleanup(self) -> None:
        """Release what ``configure`` took."""


def declared(cls: Any) -> None:
    """ValueError naming what is wrong if ``cls`` is not a usable plant class."""
    if not (isinstance(cls, type) and issubclass(cls, Plant)):
        raise ValueError(f"{cls!r} is not a subclass of lab.Plant")
    if not NAME.match(cls.name or ""):
        raise ValueError(f"{cls.__name__}.name {cls.name!r} is not lowercase letters, digits, _")
    wanted = ("read", "write", "off") + (("truth",) if cls.has_truth else ())
    for method in wanted:
        if getattr(cls, method) is getattr(Plant, method):
            raise ValueError(f"{cls.__name__} does not define {method}()")
    declared_parameters(cls)


@contextmanager
def failing(plant: Plant) -> Iterator[None]:
    """Within it, whatever ``plant`` raises but a LabError is a PlantFault naming it, one line."""
    try:
        yield
    except LabError:
        raise
    except Exception as exc:
        raise PlantFault(f"plant {plant.name}: {one_line(exc)}") from None
