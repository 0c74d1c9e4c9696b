"""A run's operator events (switches and parameter sets) applied again at their samples.

A live run records each switch it took (a ``switched`` event: the controller that steps from
that sample on) and each set (a ``params`` event: the values that changed, old and new, by
controller). :func:`operations` gathers them by sample; :func:`replay` runs a
:class:`~lab.core.loop.Run` span by span and, between two spans, hands them to the
:class:`~lab.core.switch.Switchable` as the controller daemon does at that sample: the switch
first (bumpless, from the last duty), then the sets. A lockstep run is replayed bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from lab.core.control import Value
from lab.core.loop import Run
from lab.core.messages import EventKind
from lab.core.switch import Switchable
from lab.errors import LabError


class OperationError(LabError):
    """A recorded switch or set this run cannot take (exit 2)."""


@dataclass(frozen=True, slots=True)
class Operation:
    """What changed before one sample."""

    sample: int
    switch: str | None = None  # the controller that steps from this sample on
    sets: Mapping[str, Mapping[str, Value]] = field(default_factory=dict)  # new values


def operations(events: Iterable[tuple[int, str, Mapping[str, Any]]]) -> list[Operation]:
    """The operations of recorded events ``(sample, kind, detail)``, in sample order: the
    ``switched`` and ``params`` (with ``changed``) ones; the rest are not the operator's.
    OperationError for an event whose detail is not what the controller daemon records."""
    switches: dict[int, str] = {}
    sets: dict[int, dict[str, dict[str, Value]]] = {}
    for k, kind, detail in events:
        if kind == EventKind.SWITCHED:
            name = detail.get("controller")
            if not isinstance(name, str):
                raise OperationError(f"sample {k}: a switched event names no controller")
            switches[k] = name
        elif kind == EventKind.PARAMS and "changed" in detail:
            changed = detail["changed"]
            if not isinstance(changed, Mapping):
                raise OperationError(f"sample {k}: a params event without its changed values")
            at = sets.setdefault(k, {})
            for name, values in changed.items():
                try:
                    new = {p: v["new"] for p, v in values.items()}
                except (AttributeError, KeyError, TypeError):
                    raise OperationError(
                        f"sample {k}: params of {name} without new values"
                    ) from None
                if new:
                    at.setdefault(name, {}).update(new)
    samples = sorted(switches.keys() | sets.keys())
    return [Operation(k, switches.get(k), sets.get(k, {})) for k in samples]


def replay(run: Run, active: Switchable, ops: Sequence[Operation]) -> None:
    """Run all of ``run``'s samples, taking each of ``ops`` before its sample (those past the
    end are left). ``active`` is the run's controller as the daemon keeps it (``run`` steps
    ``active.controller``). OperationError naming the sample if one cannot be taken."""
    n = len(run.result.duty)
    for op in ops:
        if op.sample >= n:
            break
        run.advance(op.sample)
        if op.sample > 0:
            active.duty = run.result.duty[op.sample - 1].copy()
        for refused in (
            active.request(op.switch) if op.switch is not None else None,
            active.request_set(op.sets) if op.sets else None,
        ):
            if refused is not None:
                raise OperationError(f"sample {op.sample}: {refused.detail['error']}")
        active.apply(op.sample)
        active.apply_sets(op.sample)
        run.switch(active.controller)
    run.advance(n)
