"""`lab up` starts the run once each daemon it started says it is ready: a daemon of the same
name elsewhere (a second recorder joining the run) does not stand in for its own."""

from __future__ import annotations

from types import SimpleNamespace

from lab.runtime.up import _Outcome, _ready


def test_a_daemon_started_here_is_ready_only_by_its_own_word() -> None:
    outcome = _Outcome()
    outcome.ready = {"recorder": {4242}, "device": {17}, "controller": {99}}
    here = {"recorder": SimpleNamespace(pid=1001), "device": SimpleNamespace(pid=17)}
    assert _ready(outcome, here) == {"device", "controller"}  # controller: from elsewhere
    outcome.ready["recorder"].add(1001)
    assert _ready(outcome, here) == {"device", "controller", "recorder"}
