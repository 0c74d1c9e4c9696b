"""lab up's watch over its children: an exit code is a fault only when no last event says why."""

from __future__ import annotations

import time

from lab.runtime.supervise import GONE_GRACE_S, check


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
