"""Triggers: which samples of a run are worth keeping, as windows around the samples where a
condition held.

A trigger is an event kind (``limit``, ``watchdog``, ``fault``, ``estopped``, ``switched``,
``params``: it holds at the event's sample) or a condition on the run's per-sample signals,
named as ``lab.load`` names the frame's columns: ``abs(arm_err_deg) > 0.5``,
``arm_duty >= 0.99 or limit``. A condition compares numbers (columns, constants, ``+ - * /``,
``abs()``) and combines comparisons and event kinds with ``and``, ``or``, ``not``; a
comparison with a missing value (NaN: a sample a topic lacks) does not hold.

:class:`Windows` merges the samples where triggers held into windows of ``pre`` samples
before and ``post`` after each; a trigger within a window (or touching it) extends it. All
times here are sample indices: the caller converts seconds with the sample time.
"""

from __future__ import annotations

import ast
import difflib
import operator
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lab.core.messages import EventKind

__all__ = ["EVENT_KINDS", "Trigger", "Window", "Windows", "compile_trigger"]

EVENT_KINDS = tuple(
    k.value
    for k in (
        EventKind.LIMIT,
        EventKind.WATCHDOG,
        EventKind.FAULT,
        EventKind.ESTOPPED,
        EventKind.SWITCHED,
        EventKind.PARAMS,
    )
)
"""The event kinds a trigger may name."""

_COMPARE: dict[type[ast.cmpop], Callable[[Any, Any], Any]] = {
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
}
_ARITHMETIC: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
}


@dataclass(frozen=True, slots=True)
class Trigger:
    """A compiled trigger: its text, the frame columns and event kinds it reads."""

    text: str
    columns: frozenset[str]
    events: frozenset[str]
    _tree: ast.expr = field(repr=False, compare=False)

    def holds(
        self, columns: Mapping[str, np.ndarray], events: Mapping[str, np.ndarray], n: int
    ) -> np.ndarray:
        """Where the trigger holds, as a bool array of ``n`` samples: ``columns`` has each
        column it reads (float, NaN where missing), ``events`` each event kind it reads
        (bool: the samples with such an event)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out = _evaluate(self._tree, columns, events)
        return np.broadcast_to(np.asarray(out, bool), (n,)).copy()


def compile_trigger(text: str, columns: Collection[str]) -> Trigger:
    """``text`` as a Trigger over ``columns`` (the frame's column names); ValueError, one
    line naming the problem, for bad syntax, an unknown name or a construct not allowed."""
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as exc:
        raise ValueError(f"trigger {text!r}: bad syntax at column {exc.offset}") from None
    used_columns: set[str] = set()
    used_events: set[str] = set()

    def check(node: ast.expr, want: str) -> None:
        """Check ``node`` gives ``want`` ("bool": true or false per sample, or "number")."""
        got = _kind(node)
        if got is None:
            raise ValueError(f"trigger {text!r}: {ast.unparse(node)!r} is not allowed here")
        if isinstance(node, ast.Name):
            if node.id in EVENT_KINDS:
                used_events.add(node.id)
                got = "bool"
            elif node.id in columns:
                used_columns.add(node.id)
            else:
                near = difflib.get_close_matches(node.id, [*columns, *EVENT_KINDS], 3)
                hint = f"did you mean {' or '.join(near)}? " if near else ""
                raise ValueError(
                    f"trigger {text!r}: unknown signal {node.id!r} ({hint}a signal is a column "
                    f"of lab.load or an event kind: {', '.join(EVENT_KINDS)})"
                )
        if got != want:
            need = "a condition (a comparison or event kind)" if want == "bool" else "a number"
            raise ValueError(f"trigger {text!r}: {ast.unparse(node)!r} is not {need}")
        for child, child_want in _operands(node):
            check(child, child_want)

    check(tree, "bool")
    return Trigger(text, frozenset(used_columns), frozenset(used_events), tree)


def _kind(node: ast.expr) -> str | None:
    """What ``node`` gives ("bool" or "number"), None if it is not allowed."""
    if isinstance(node, ast.Compare) and all(type(op) in _COMPARE for op in node.ops):
        return "bool"
    if isinstance(node, ast.BoolOp) or (
        isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not)
    ):
        return "bool"
    if isinstance(node, ast.BinOp) and type(node.op) in _ARITHMETIC:
        return "number"
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        return "number"
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "abs"
        and len(node.args) == 1
        and not node.keywords
    ):
        return "number"
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return "number"
    if isinstance(node, ast.Name):
        return "number"  # a column; an event kind is a condition (check() sees which)
    return None


def _operands(node: ast.expr) -> list[tuple[ast.expr, str]]:
    """The children of an allowed ``node``, each with the kind it must give."""
    if isinstance(node, ast.Compare):
        return [(c, "number") for c in (node.left, *node.comparators)]
    if isinstance(node, ast.BoolOp):
        return [(v, "bool") for v in node.values]
    if isinstance(node, ast.UnaryOp):
        return [(node.operand, "bool" if isinstance(node.op, ast.Not) else "number")]
    if isinstance(node, ast.BinOp):
        return [(node.left, "number"), (node.right, "number")]
    if isinstance(node, ast.Call):
        return [(node.args[0], "number")]
    return []


def _evaluate(
    node: ast.expr, columns: Mapping[str, np.ndarray], events: Mapping[str, np.ndarray]
) -> Any:
    def ev(n: ast.expr) -> Any:
        return _evaluate(n, columns, events)

    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        return events[node.id] if node.id in EVENT_KINDS else columns[node.id]
    if isinstance(node, ast.Call):
        return np.abs(ev(node.args[0]))
    if isinstance(node, ast.BinOp):
        return _ARITHMETIC[type(node.op)](ev(node.left), ev(node.right))
    if isinstance(node, ast.UnaryOp):
        value = ev(node.operand)
        return (
            np.logical_not(value)
            if isinstance(node.op, ast.Not)
            else (-value if isinstance(node.op, ast.USub) else value)
        )
    if isinstance(node, ast.BoolOp):
        combine = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
        out = ev(node.values[0])
        for v in node.values[1:]:
            out = combine(out, ev(v))
        return out
    assert isinstance(node, ast.Compare)  # compile_trigger allows nothing else
    left, out = ev(node.left), True
    for op, right_node in zip(node.ops, node.comparators):
        right = ev(right_node)
        out = np.logical_and(out, _COMPARE[type(op)](left, right))
        left = right
    return out


@dataclass(frozen=True, slots=True)
class Window:
    """Samples ``first`` .. ``last`` (inclusive) kept around triggers; ``at``: the first
    sample where one held, ``triggers``: the text of each that held inside, in order."""

    first: int
    last: int
    at: int
    triggers: tuple[str, ...]


class Windows:
    """Windows of ``pre`` samples before and ``post`` after each sample a trigger held,
    merged where they overlap or touch, and never before sample 0."""

    def __init__(self, pre: int, post: int) -> None:
        if pre < 0 or post < 0:
            raise ValueError(f"pre and post must be >= 0 samples, got {pre}, {post}")
        self.pre, self.post = pre, post
        self._open: list[list[Any]] = []  # [first, last, at, triggers], by first

    def add(self, samples: np.ndarray, trigger: str) -> None:
        """``trigger`` held at ``samples`` (sample indices, any order)."""
        for s in np.unique(np.asarray(samples, np.int64)).tolist():
            self._open.append([max(0, s - self.pre), s + self.post, s, [trigger]])
        self._open.sort()
        merged: list[list[Any]] = []
        for w in self._open:
            if merged and w[0] <= merged[-1][1] + 1:  # overlaps or touches the one before
                m = merged[-1]
                m[1], m[2] = max(m[1], w[1]), min(m[2], w[2])
                m[3] += [t for t in w[3] if t not in m[3]]
            else:
                merged.append(w)
        self._open = merged

    def window_of(self, sample: int) -> Window | None:
        """The window that holds ``sample``, if any (as it stands now)."""
        for w in self._open:
            if w[0] <= sample <= w[1]:
                return Window(w[0], w[1], w[2], tuple(w[3]))
        return None

    def close(self, evaluated: int | None) -> list[Window]:
        """The windows no later trigger can extend, once triggers are known up to sample
        ``evaluated`` (None: the run is over, every window); they are forgotten here."""
        done = [w for w in self._open if evaluated is None or w[1] + self.pre + 1 <= evaluated]
        self._open = [w for w in self._open if w not in done]
        return [Window(w[0], w[1], w[2], tuple(w[3])) for w in done]

    def decided(self, evaluated: int) -> int:
        """The last sample whose window is known once triggers are known up to ``evaluated``:
        a later trigger reaches back ``pre`` samples at most."""
        return evaluated - self.pre
