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


def test_the_running_quantile_is_the_order_statistic_rounded_up_to_10_us() -> None:
    rng = np.random.default_rng(3)
    ns = rng.integers(50_000, 900_000, 3000)
    whole, running = Durations(len(ns)), Durations(len(ns))
    for k, v in enumerate(ns):
        whole.record(k, int(v))
        running.record(k, int(v))
    for upto in (1, 10, 999, 1000, 2500, 3000):  # asked again and again as the run goes
        got = running.running_quantile(upto, 0.99)
        us = np.sort(ns[:upto]) / 1e3
        exact = us[int(np.ceil(0.99 * upto)) - 1]
        assert got == (np.floor(exact / 10) + 1) * 10, upto
    assert whole.running_quantile(3000, 0.99) == got  # asked once: the same


def test_the_running_quantile_skips_missing_samples_and_caps_at_its_top() -> None:
    assert Durations(4).running_quantile(4, 0.99) is None
    d = Durations(4)
    d.record(0, 2_000_000_000)  # 2 s: counted as the top, 100 ms
    d.record(2, 15_000)
    assert d.running_quantile(4, 0.5) == 20.0
    assert d.running_quantile(4, 0.99) == 100_000.0
    d.record(3, 5_000)  # recorded after the samples were counted: left out
    assert d.running_quantile(4, 0.5) == 20.0
