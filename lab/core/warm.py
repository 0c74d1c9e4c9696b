"""Compile, or load from numba's cache, every kernel a daemon calls, on scratch state.

A daemon calls these before it declares itself alive, so that its first sample runs code
that is already there: on an empty kernel cache the kernels compile for tens of seconds,
and even from the cache the first call of each loads it (milliseconds), either of which,
after ``start``, would make the first commands late. The scratch objects are thrown away:
nothing here touches the run's rig or controllers.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from lab.core import messages as msgs
from lab.core.control import Controller
from lab.core.limits import hold
from lab.core.plant import Plant


def device(plant: Plant, dt: float) -> None:
    """The plant's step, encoder, truth and output if it is simulated (``plant``: a scratch
    one, unconfigured), the soft limits, and the device's messages, at sample time ``dt``
    (s). A real plant's hardware is not touched."""
    stamp = msgs.stamp_from_ns(0)
    bounds = plant.limits()
    angles = bounds.mean(axis=1)
    if plant.simulated:
        plant.configure((float(angles[0]), float(angles[1])), dt)
        counts, angles = plant.read()
        if plant.has_truth:
            msgs.encode_values(msgs.RigTruth, stamp, 0, plant.truth())
        plant.write(np.zeros(2), dt)
        plant.off()
        plant.cleanup()
    else:
        counts = np.zeros(2, dtype=np.int64)
    state = msgs.RigState(stamp, 0, 0.0, tuple(angles), tuple(counts))
    msgs.decode(msgs.RigState, msgs.encode(state))
    msgs.decode(msgs.Command, msgs.encode(msgs.Command(stamp, 0, (0.0, 0.0))))
    hold(angles, np.zeros(2), bounds, np.zeros(2))


def controller(controllers: Iterable[Controller], dt: float) -> None:
    """Every controller a run may switch to (step, reset, terms), and the controller's
    messages, at sample time ``dt`` (s)."""
    stamp = msgs.stamp_from_ns(0)
    for c in controllers:
        c.reset(np.zeros(2))
        duty = c.step(np.zeros(2), np.zeros(2), dt)
        msgs.encode(msgs.Command(stamp, 0, (float(duty[0]), float(duty[1]))))
        values = msgs.telemetry_values(np.zeros(2), c.terms)
        msgs.encode_values(msgs.telemetry_of(c), stamp, 0, values)
    state = msgs.RigState(stamp, 0, 0.0, (0.0, 0.0), (0, 0))
    msgs.decode(msgs.RigState, msgs.encode(state))
    reference = msgs.Reference(stamp, 0, (0.0, 0.0), (0.0, 0.0), 0.0, 0.0)
    msgs.decode(msgs.Reference, msgs.encode(reference))
