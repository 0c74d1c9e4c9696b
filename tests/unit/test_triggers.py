"""Triggers: expressions checked before a run and evaluated per sample as plain Python would,
and windows that keep exactly the samples within pre/post of a trigger."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from lab.core.triggers import EVENT_KINDS, Windows, compile_trigger

COLUMNS = ("sample", "boom_err_deg", "arm_err_deg", "arm_duty", "boom_pressure_a_mpa")


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("abs(arm_err_deg > 1", "bad syntax"),
        ("abs(arm_eror_deg) > 1", "unknown signal 'arm_eror_deg'"),
        ("arm_duty", "is not a condition"),
        ("arm_duty + 1", "is not a condition"),
        ("limit + 1 > 2", "is not a number"),
        ("__import__('os').system('x') > 0", "is not allowed"),
        ("arm_duty.real > 0", "is not allowed"),
        ("max(arm_duty, 1) > 0", "is not allowed"),
        ("arm_duty > 'a'", "is not allowed"),
        ("arm_duty in (1, 2)", "is not allowed"),
        ("arm_duty ** 2 > 1", "is not allowed"),
    ],
)
def test_a_bad_trigger_is_one_line_naming_the_problem(text: str, says: str) -> None:
    with pytest.raises(ValueError, match="trigger") as caught:
        compile_trigger(text, COLUMNS)
    assert says in str(caught.value) and "\n" not in str(caught.value)


def test_a_trigger_names_what_it_reads() -> None:
    t = compile_trigger("abs(arm_err_deg) > 0.5 or limit and not watchdog", COLUMNS)
    assert t.columns == {"arm_err_deg"} and t.events == {"limit", "watchdog"}
    assert set(EVENT_KINDS) == {"limit", "watchdog", "fault", "estopped", "switched", "params"}


@pytest.mark.parametrize(
    "text",
    [
        "abs(arm_err_deg) > 0.5",
        "arm_duty >= 0.99 or boom_err_deg < -0.2",
        "0.1 < arm_err_deg <= 0.7 and not limit",
        "-arm_err_deg * 2 + boom_err_deg / 4 != 0.25 or (limit and boom_pressure_a_mpa > 3)",
        "limit",
    ],
)
def test_a_trigger_holds_where_python_says_it_does(text: str) -> None:
    rng = np.random.default_rng(7)
    n = 500
    cols = {c: rng.normal(0, 1, n) for c in COLUMNS}
    for c in cols.values():
        c[rng.random(n) < 0.1] = np.nan  # samples a topic lacks
    events = {k: rng.random(n) < 0.05 for k in EVENT_KINDS}
    got = compile_trigger(text, COLUMNS).holds(cols, events, n)

    def by_hand(k: int) -> bool:
        names = {c: v[k] for c, v in cols.items()} | {e: bool(v[k]) for e, v in events.items()}
        with np.errstate(invalid="ignore"):
            return bool(eval(text, {"abs": abs, "math": math}, names))

    assert got.tolist() == [by_hand(k) for k in range(n)]


def _brute(triggers: set[int], pre: int, post: int) -> set[int]:
    return {s for t in triggers for s in range(max(0, t - pre), t + post + 1)}


@pytest.mark.parametrize("seed", range(20))
def test_windows_keep_exactly_the_samples_around_triggers(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, pre, post = 3000, int(rng.integers(0, 80)), int(rng.integers(0, 80))
    held = rng.random(n) < rng.choice([0.002, 0.01, 0.05])
    windows, closed, evaluated = Windows(pre, post), [], -1
    while evaluated < n - 1:  # triggers learnt in batches, as a recorder learns them
        upto = min(n - 1, evaluated + int(rng.integers(1, 200)))
        windows.add(np.flatnonzero(held[evaluated + 1 : upto + 1]) + evaluated + 1, "t")
        evaluated = upto
        for w in windows.close(evaluated):
            assert w.last < windows.decided(evaluated)  # closed: none of it undecided
            closed.append(w)
    closed += windows.close(None)
    kept = {s for w in closed for s in range(w.first, w.last + 1)}
    triggers = set(np.flatnonzero(held).tolist())
    assert kept == _brute(triggers, pre, post)
    for a, b in itertools.pairwise(closed):
        assert a.last + 1 < b.first  # apart: neither overlapping nor touching
    for w in closed:
        assert w.at == min(t for t in triggers if w.first <= t <= w.last)


def test_a_trigger_in_a_window_extends_it_and_each_trigger_is_named() -> None:
    windows = Windows(10, 20)
    windows.add(np.array([100]), "limit")
    assert windows.window_of(125) is None and windows.window_of(90).first == 90
    windows.add(np.array([115]), "abs(arm_err_deg) > 1")
    (w,) = windows.close(None)
    assert (w.first, w.last, w.at, w.triggers) == (90, 135, 100, ("limit", "abs(arm_err_deg) > 1"))
    with pytest.raises(ValueError):
        Windows(-1, 0)
