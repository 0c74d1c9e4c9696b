"""lab up's watch over its children: an exit code is a fault only when no last event says why,
and a daemon whose zenoh hung as it joined (``joining``) is one to start again."""

from __future__ import annotations

import threading
import time

from lab.runtime.daemon import REJOIN_EXIT, joining
from lab.runtime.supervise import GONE_GRACE_S, check, rejoining


class _Exited:
    """A child process that has exited with ``code`` (None: still running)."""

    def __init__(self, code: int | None) -> None:
        self.code = code

    def poll(self) -> int | None:
        return self.code


def test_a_non_zero_exit_waits_for_the_daemons_own_last_event() -> None:
    children = {"device": _Exited(1), "controller": _Exited(None), "trajectory": _Exited(0)}
    faults: list[str] = []
    exits: dict[str, float] = {}
    check(children, faults, set(), exits)  # type: ignore[arg-type]
    assert faults == [] and set(exits) == {"device"}  # just seen: its fault event may follow
    check(children, faults, {"device"}, exits)  # type: ignore[arg-type]
    assert faults == []  # it said why (its fault event is the fault)


def test_a_non_zero_exit_without_a_word_is_a_fault_once_the_grace_is_over() -> None:
    children = {"device": _Exited(-9)}
    faults: list[str] = []
    exits = {"device": time.monotonic() - 2 * GONE_GRACE_S}
    for _ in range(2):
        check(children, faults, set(), exits)  # type: ignore[arg-type]
    assert faults == ["device exited with -9"]


def test_a_joining_call_that_never_returns_is_cut_short() -> None:
    released, said = threading.Event(), []

    def on_stuck(stuck: str) -> None:
        said.append(stuck)
        released.set()  # what exiting the process does to the call that hung

    with joining("lab device: its zenoh session did not open", 0.0, on_stuck):
        assert released.wait(60)  # a zenoh call that returns only once the process ends
    assert said == [
        "lab device: its zenoh session did not open within 0 s (zenoh hung);"
        " exiting to be started again"
    ]


def test_a_joining_call_that_returns_is_left_alone() -> None:
    said: list[str] = []
    before = set(threading.enumerate())
    with joining("lab device: its zenoh session did not open", 3600.0, said.append):
        watching = [t for t in threading.enumerate() if t not in before]
    for thread in watching:
        thread.join(60)  # cancelled, its watch ends now, not in an hour
    assert watching and not any(t.is_alive() for t in watching) and said == []


def test_a_child_whose_zenoh_hung_is_one_to_start_again() -> None:
    children = {"device": _Exited(REJOIN_EXIT), "recorder": _Exited(1), "trajectory": _Exited(None)}
    assert rejoining(children) == ["device"]  # type: ignore[arg-type]
