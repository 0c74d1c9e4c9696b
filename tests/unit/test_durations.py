"""Per-sample durations: the first one of each sample kept, percentiles in us, missing counted."""

from __future__ import annotations

import numpy as np

from lab.core.durations import Durations


def test_the_first_duration_of_a_sample_is_kept_and_samples_off_the_run_ignored() -> None:
    d = Durations(5)
    d.record(1, 3_000)
    d.record(1, 9_000)  # a repeat: ignored
    d.record(7, 1_000)  # off the run: ignored
    d.record(-1, 1_000)
    d.record(2, 5_000)
    assert d.percentiles(5) == (
        float(np.percentile([3.0, 5.0], 50)),
        float(np.percentile([3.0, 5.0], 99)),
    )
    assert d.missing(5) == 3 and d.missing(2) == 1


def test_a_clock_step_backwards_counts_as_zero_not_negative() -> None:
    d = Durations(2)
    d.record(0, -500)
    assert d.percentiles(2) == (0.0, 0.0) and d.missing(2) == 1


def test_no_durations_give_none() -> None:
    d = Durations(3)
    assert d.percentiles(3) == (None, None)
    assert d.summary("x", 3) == {"x_p50_us": None, "x_p99_us": None}
