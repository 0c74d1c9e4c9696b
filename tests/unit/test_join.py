"""The controller's join of state and reference by sample index, on a synthetic clock."""

from __future__ import annotations

import numpy as np
import pytest

from lab.core.join import MissingReference, ReferenceJoin

S = 1_000_000_000  # ns


def test_the_reference_of_the_state_is_taken() -> None:
    join = ReferenceJoin(2.0)
    for k in range(3):
        join.add(k, (0.1 * k, -0.1 * k))
    np.testing.assert_array_equal(join.take(1), [0.1, -0.1])
    assert join.take(1) is None  # taken once


def test_older_references_are_dropped_newer_kept() -> None:
    join = ReferenceJoin(2.0)
    for k in range(10):
        join.add(k, (float(k), 0.0))
    assert join.take(5) is not None
    assert len(join) == 4  # 6 .. 9
    assert join.take(3) is None
    np.testing.assert_array_equal(join.take(6), [6.0, 0.0])


def test_a_reference_that_has_not_come_yet_is_none_and_drops_nothing() -> None:
    join = ReferenceJoin(2.0)
    join.add(0, (0.0, 0.0))
    assert join.take(4) is None
    assert len(join) == 1
    join.add(4, (0.4, 0.4))
    np.testing.assert_array_equal(join.take(4), [0.4, 0.4])
    assert len(join) == 0


def test_a_reference_already_past_is_not_kept_and_the_join_stays_bounded() -> None:
    join = ReferenceJoin(2.0)
    for k in range(50):
        join.add(k, (float(k), 0.0))
    for k in range(1000):  # the trajectory keeps 50 ahead of the rig
        join.add(k + 50, (float(k + 50), 0.0))
        np.testing.assert_array_equal(join.take(k), [float(k), 0.0])
        join.add(k, (0.0, 0.0))  # a repeat of a sample taken: too late to matter
        assert len(join) == 50
    assert join.take(999) is None


def test_a_state_far_ahead_drops_every_older_reference() -> None:
    join = ReferenceJoin(2.0)
    for k in (3, 5, 10**9, 10**9 + 1):
        join.add(k, (float(k), 0.0))
    np.testing.assert_array_equal(join.take(10**9), [1e9, 0.0])
    assert len(join) == 1


def test_references_arriving_out_of_order_join_by_sample() -> None:
    join = ReferenceJoin(2.0)
    join.add(2, (0.2, 0.0))
    join.add(1, (0.1, 0.0))
    np.testing.assert_array_equal(join.take(1), [0.1, 0.0])
    np.testing.assert_array_equal(join.take(2), [0.2, 0.0])


def test_a_missing_reference_is_detected_after_the_timeout() -> None:
    join = ReferenceJoin(1.5)
    join.add(6, (0.0, 0.0))
    join.due(7, 10 * S)
    join.check(10 * S)
    join.check(11 * S + S // 2)  # exactly at the deadline: still due
    with pytest.raises(MissingReference, match=r"^no reference for sample 7 within 1.5 s$"):
        join.check(11 * S + S // 2 + 1)


def test_a_reference_that_came_in_time_is_not_missing() -> None:
    join = ReferenceJoin(1.0)
    join.due(3, 0)
    join.add(3, (0.0, 0.0))
    join.check(5 * S)
    assert join.take(3) is not None


def test_each_state_restarts_the_timeout() -> None:
    join = ReferenceJoin(1.0)
    join.due(0, 0)
    join.add(0, (0.0, 0.0))
    assert join.take(0) is not None
    join.due(1, 10 * S)
    join.check(10 * S + S)  # a second after state 1, not after state 0
    with pytest.raises(MissingReference, match="sample 1"):
        join.check(10 * S + S + 1)
