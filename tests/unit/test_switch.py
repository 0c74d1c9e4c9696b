"""Switching the running controller: between samples, unknown names refused, bumpless."""

from __future__ import annotations

import numpy as np
import pytest

from lab.core.messages import EventKind, Notice
from lab.core.switch import Switchable
from lab.plugins import available

MAKERS = {name: found.cls for name, found in available().items()}
DT = 1e-3


def running(name: str, samples: int = 200) -> Switchable:
    """A controller tracking a constant offset (deg) for ``samples`` samples."""
    active = Switchable(MAKERS, name)
    for k in range(samples):
        assert active.apply(k) is None
        active.step(np.zeros(2), np.array([2.0, -1.0]), DT)
    return active


def test_a_switch_applies_at_the_next_sample_not_before() -> None:
    active = running("fpid")
    assert active.request("fn") is None
    assert active.controller.name == "fpid"  # nothing changes within the sample
    assert active.apply(200) == Notice(EventKind.SWITCHED, 200, {"controller": "fn"})
    assert active.controller.name == "fn"
    assert active.apply(201) is None  # applied once


def test_the_newest_request_wins() -> None:
    active = running("pid", 5)
    for name in ("fn", "fpid"):
        active.request(name)
    assert active.apply(5) == Notice(EventKind.SWITCHED, 5, {"controller": "fpid"})


def test_a_switch_to_the_running_controller_changes_nothing() -> None:
    active = running("fn", 5)
    before = active.controller
    active.request("fn")
    assert active.apply(5) is None
    assert active.controller is before


@pytest.mark.parametrize("name", ["pidd", "FPID", "", None, 3])
def test_an_unknown_controller_is_refused(name: object) -> None:
    active = running("pid", 5)
    refused = active.request(name)
    assert refused is not None and refused.kind == EventKind.SWITCH_REFUSED
    assert refused.detail == {"error": f"unknown controller {name!r} (known: fn, fpid, pid)"}
    assert active.apply(5) is None and active.controller.name == "pid"


@pytest.mark.parametrize(
    ("before", "after"),
    [("pid", "fpid"), ("pid", "fn"), ("fn", "fpid")],
)
def test_a_switch_is_bumpless(before: str, after: str) -> None:
    active = running(before)
    last = active.duty.copy()
    assert np.abs(last).min() > 0.01  # the run is doing something
    active.request(after)
    active.apply(200)
    duty = active.step(np.zeros(2), np.array([2.0, -1.0]), DT)
    np.testing.assert_allclose(duty, last, atol=1e-12)


def test_a_set_takes_every_value_at_the_next_sample_state_kept() -> None:
    active = running("pid", 100)
    state = active.controller.state.copy()
    assert active.request_set({"": {"kp_v_per_deg": 2.0}}) is None
    assert active.request_set({"pid": {"ti_s": 0.5}}) is None  # merged: one sample takes both
    assert active.controller.params["kp_v_per_deg"] == 1.0  # nothing within the sample
    notice = active.apply_sets(100)
    assert notice == Notice(
        EventKind.PARAMS,
        100,
        {
            "changed": {
                "pid": {"kp_v_per_deg": {"old": 1.0, "new": 2.0}, "ti_s": {"old": 1.0, "new": 0.5}}
            }
        },
    )
    np.testing.assert_array_equal(active.controller.state, state)  # the state kept
    assert active.controller.p[1] == 2.0 and active.values["pid"]["kp_v_per_deg"] == 2.0
    assert active.apply_sets(101) is None


def test_a_set_of_another_controller_is_what_a_switch_to_it_starts_with() -> None:
    active = running("fpid", 5)
    assert active.request_set({"fn": {"eta": 0.5}}) is None
    active.apply_sets(5)
    active.request("fn")
    active.apply(6)
    assert active.controller.params["eta"] == 0.5


@pytest.mark.parametrize(
    ("tables", "error"),
    [
        ({"": {"kp_v_per_deg": 5000.0}}, "pid.kp_v_per_deg = 5000 is outside [-1000, 1000]"),
        ({"": {"kp": 1.0}}, "pid.kp: unknown parameter"),
        ({"nope": {"kp": 1.0}}, "unknown controller 'nope'"),
        ({"pid": {}}, "pid: expected a table of values"),
        ({}, "a set needs a table"),
        ({"": {"kp_v_per_deg": 2.0}, "fpid": {"alpha": -1.0}}, "fpid.alpha = -1 is outside"),
    ],
)
def test_a_set_that_cannot_be_taken_is_refused_and_changes_nothing(
    tables: dict, error: str
) -> None:
    active = running("pid", 5)
    before = {n: dict(v) for n, v in active.values.items()}
    refused = active.request_set(tables)
    assert refused is not None and refused.kind == EventKind.SET_REFUSED
    assert error in refused.detail["error"]
    assert active.apply_sets(5) is None and active.values == before
