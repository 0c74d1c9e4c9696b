"""Per-sample durations: the first one of each sample kept, percentiles in us, missing counted."""

from __future__ import annotations

import numpy as np

from lab.core.durations import HISTOGRAM_EDGES_US, Durations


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
    assert d.summary("x", 3) == {"x_p50_us": None, "x_p99_us": None, "x_max_us": None}
    assert d.histogram(3) == [0] * (len(HISTOGRAM_EDGES_US) - 1)


def test_the_histogram_counts_each_duration_once_the_last_bin_taking_the_rest() -> None:
    d = Durations(4)
    for k, ns in enumerate([500, 1_500, 99_000, 10**12]):  # 0.5 us, 1.5 us, 99 us, 1000 s
        d.record(k, ns)
    counts = d.histogram(4)
    assert sum(counts) == 4 and counts[0] == 1 and counts[-1] == 1  # [0, 1) us and 100 ms+
    at = np.searchsorted(HISTOGRAM_EDGES_US, [1.5, 99.0], side="right") - 1
    assert counts[at[0]] == 1 and counts[at[1]] == 1  # 10 bins a decade from 1 us
    assert d.summary("x", 4)["x_max_us"] == 1e9
