"""When the recorder closes its file, on a synthetic clock."""

from __future__ import annotations

from lab.core.drain import Drain

S = 1_000_000_000  # ns
LOOP = ("lab/r/rig/state", "lab/r/controller/command")


def test_the_drain_begins_once_every_loop_topic_reached_the_last_sample() -> None:
    drain = Drain(1.0, LOOP)
    lasts = {LOOP[0]: 99, LOOP[1]: 98}
    drain.update(0, False, lambda: lasts)
    assert not drain.over(10 * S, 0)  # before the finished event: never
    drain.finished(99)
    drain.update(S, False, lambda: lasts)
    assert not drain.over(10 * S, 0)  # the command of 99 has not come yet
    lasts[LOOP[1]] = 99
    drain.update(2 * S, False, lambda: lasts)
    assert not drain.over(3 * S, 0)  # drain_s has not passed
    assert drain.over(3 * S + 1, 0)


def test_a_topic_not_recorded_at_all_holds_the_drain() -> None:
    drain = Drain(1.0, LOOP)
    drain.finished(5)
    drain.update(0, False, lambda: {LOOP[0]: 5})
    assert not drain.over(100 * S, 0)


def test_a_stop_begins_the_drain_without_the_last_sample() -> None:
    drain = Drain(0.5, LOOP)
    drain.update(S, True, lambda: {})
    assert not drain.over(S + S // 2, 0)
    assert drain.over(S + S // 2 + 1, 0)


def test_the_drain_begins_once_and_waits_for_the_backlog() -> None:
    drain = Drain(1.0, LOOP)
    drain.update(0, True, lambda: {})
    drain.update(5 * S, True, lambda: {})  # a later stop does not move it
    assert not drain.over(2 * S, 3)
    assert drain.over(2 * S, 0)


def test_once_every_other_daemon_ended_the_drain_ends_settle_s_after_the_last() -> None:
    drain = Drain(1.0, LOOP, others=("device", "controller"), settle_s=0.1)
    drain.finished(9)
    drain.ended("device", 0)
    drain.update(S // 10, False, lambda: {LOOP[0]: 9, LOOP[1]: 9})
    assert not drain.over(S, 0)  # the controller runs yet: drain_s holds
    drain.ended("recorder", S)  # not one of the others: nothing changes
    drain.ended("controller", S)
    drain.update(S, False, lambda: {})
    assert not drain.over(S + S // 10, 0)
    assert drain.over(S + S // 10 + 1, 0)
    assert not drain.over(S + S // 10 + 1, 2)  # and nothing is queued


def test_daemons_that_ended_do_not_begin_the_drain() -> None:
    drain = Drain(1.0, LOOP, others=("device",))
    drain.ended("device", 0)  # a fault, say: the run is not over until lab up stops it
    drain.update(S, False, lambda: {})
    assert not drain.over(100 * S, 0)
    drain.update(100 * S, True, lambda: {})
    assert drain.over(100 * S + 1, 0)  # settled long ago
