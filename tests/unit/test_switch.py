"""Switching the running controller: between samples, unknown names refused, bumpless."""

from __future__ import annotations

import numpy as np
import pytest

from lab import config
from lab.core import controllers as ctl
from lab.core.messages import EventKind, Notice
from lab.core.switch import Switchable

CFG = config.load_section("controllers", ctl.ControllersConfig)
DT = 1e-3
DEG = np.pi / 180


def running(kind: ctl.Kind, samples: int = 200) -> Switchable:
    """A controller tracking a constant offset for ``samples`` samples."""
    active = Switchable(kind, CFG)
    for k in range(samples):
        assert active.apply(k) is None
        active.step(np.zeros(2), np.array([2 * DEG, -1 * DEG]), DT)
    return active


def test_a_switch_applies_at_the_next_sample_not_before() -> None:
    active = running(ctl.Kind.FPID)
    assert active.request("fn") is None
    assert active.controller.kind is ctl.Kind.FPID  # nothing changes within the sample
    assert active.apply(200) == Notice(EventKind.SWITCHED, 200, {"controller": "fn"})
    assert active.controller.kind is ctl.Kind.FN
    assert active.apply(201) is None  # applied once


def test_the_newest_request_wins() -> None:
    active = running(ctl.Kind.PID, 5)
    for name in ("fn", "FPID"):
        active.request(name)
    assert active.apply(5) == Notice(EventKind.SWITCHED, 5, {"controller": "fpid"})


def test_a_switch_to_the_running_controller_changes_nothing() -> None:
    active = running(ctl.Kind.FN, 5)
    before = active.controller
    active.request("fn")
    assert active.apply(5) is None
    assert active.controller is before


@pytest.mark.parametrize("name", ["pidd", "", None, 3])
def test_an_unknown_controller_is_refused(name: object) -> None:
    active = running(ctl.Kind.PID, 5)
    refused = active.request(name)
    assert refused is not None and refused.kind == EventKind.SWITCH_REFUSED
    assert refused.detail == {"error": f"unknown controller {name!r}"}
    assert active.apply(5) is None and active.controller.kind is ctl.Kind.PID


@pytest.mark.parametrize(
    ("before", "after"),
    [(ctl.Kind.PID, ctl.Kind.FPID), (ctl.Kind.PID, ctl.Kind.FN), (ctl.Kind.FN, ctl.Kind.FPID)],
)
def test_a_switch_is_bumpless(before: ctl.Kind, after: ctl.Kind) -> None:
    active = running(before)
    last = active.duty.copy()
    assert np.abs(last).min() > 0.01  # the run is doing something
    active.request(after.name.lower())
    active.apply(200)
    duty = active.step(np.zeros(2), np.array([2 * DEG, -1 * DEG]), DT)
    np.testing.assert_allclose(duty, last, atol=1e-12)
