"""Per-sample durations of the loop's path (state out -> command back), and their summary.

Each stage of sample k is recorded once, the first time it is seen (times are integer ns
passed in); the summary is the p50, p99 and max over the samples recorded, in microseconds,
and how many of the first ``upto`` samples have none; the histogram counts them in the bins
of :data:`HISTOGRAM_EDGES_US` (as cyclictest shows a loop's latencies).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


class Durations:
    """One duration per sample index of a run of ``samples`` samples."""

    def __init__(self, samples: int) -> None:
        self._ns = np.full(samples, -1, dtype=np.int64)
        self._bins: np.ndarray | None = None  # running_quantile's counts, once asked
        self._binned = 0  # the samples counted in them

    def record(self, k: int, ns: int) -> None:
        """Sample ``k`` took ``ns`` (kept only if it is the first for k; ignored off the run)."""
        if 0 <= k < len(self._ns) and self._ns[k] < 0:
            self._ns[k] = max(ns, 0)

    def missing(self, upto: int) -> int:
        """Samples among the first ``upto`` with no duration."""
        return int(np.count_nonzero(self._ns[:upto] < 0))

    def _us(self, upto: int) -> np.ndarray:
        got = self._ns[:upto]
        return got[got >= 0] / 1e3

    def percentiles(self, upto: int) -> tuple[float | None, float | None]:
        """(p50, p99) in us of the first ``upto`` samples' durations; None without any."""
        p50, p99, _ = _p50_p99_max(self._us(upto))
        return p50, p99

    def summary(self, name: str, upto: int) -> dict[str, float | None]:
        """``{name_p50_us, name_p99_us, name_max_us}`` of the first ``upto`` samples."""
        p50, p99, top = _p50_p99_max(self._us(upto))
        return {f"{name}_p50_us": p50, f"{name}_p99_us": p99, f"{name}_max_us": top}

    def running_quantile(self, upto: int, q: float) -> float | None:
        """The ``q`` quantile (0..1, us) of the first ``upto`` samples' durations, rounded up
        to :data:`RUNNING_STEP_US` (at most :data:`RUNNING_TOP_US`); None without any. Each
        sample is counted once, when ``upto`` first passes it, so asking every second of a
        run costs only the samples since; one recorded after that is left out."""
        if self._bins is None:
            self._bins = np.zeros(round(RUNNING_TOP_US / RUNNING_STEP_US), dtype=np.int64)
        new = self._ns[self._binned : upto]
        bins = np.minimum(new[new >= 0] // round(RUNNING_STEP_US * 1e3), len(self._bins) - 1)
        self._bins += np.bincount(bins, minlength=len(self._bins))
        self._binned = max(self._binned, upto)
        counted = np.cumsum(self._bins)
        if not counted[-1]:
            return None
        at = int(np.searchsorted(counted, np.ceil(q * counted[-1])))
        return (at + 1) * RUNNING_STEP_US

    def histogram(self, upto: int) -> list[int]:
        """How many of the first ``upto`` samples' durations fall in each bin of
        :data:`HISTOGRAM_EDGES_US` (the last bin takes everything above its edge)."""
        us = np.minimum(self._us(upto), HISTOGRAM_EDGES_US[-1])
        return [int(c) for c in np.histogram(us, HISTOGRAM_EDGES_US)[0]]


def _p50_p99_max(us: np.ndarray) -> tuple[float | None, float | None, float | None]:
    if not len(us):
        return None, None, None
    p50, p99 = np.percentile(us, [50, 99])
    return float(p50), float(p99), float(us.max())


RUNNING_STEP_US = 10.0  # the resolution of Durations.running_quantile
RUNNING_TOP_US = 1e5  # its largest answer: everything longer counts as this

HISTOGRAM_EDGES_US = np.concatenate([[0.0], np.logspace(0, 5, 51)])
"""Bin edges of the loop's histograms, us: 0, then 1 us to 100 ms, 10 bins a decade."""


PATH = ("state_transport", "controller", "command_transport")
"""The stages of state->command: the device's put to the controller's receive, on to the
controller's put of the command, on to the device's receive of it."""


def path(*details: Mapping[str, Any]) -> dict[str, Any]:
    """``{stage_p50_us, stage_p99_us}`` of each stage of PATH, from the ``finished`` events'
    details that hold them (the device's and the controller's); None where none does."""
    keys = [f"{stage}_{q}_us" for stage in PATH for q in ("p50", "p99")]
    return {key: next((d[key] for d in details if key in d), None) for key in keys}


LOOP_KEYS = (
    "samples",
    "late_commands",
    "missing_commands",
    "latency_p50_us",
    "latency_p99_us",
    "host_steal",
)
"""What the device's ``finished`` event says of the loop."""


CYCLE = ("latency", "wake", "period", "step")
"""The loop's cycle timing: state->command latency; realtime, how late the device's tick woke
and the period from tick to tick (the device's); the controller's step alone."""


def cycle(*details: Mapping[str, Any]) -> dict[str, Any]:
    """``{name_p50_us, name_p99_us, name_max_us}`` of each of CYCLE, and their histograms
    (``histograms``: counts in the bins of HISTOGRAM_EDGES_US), from the ``finished`` events'
    details; None where none has it."""
    keys = [f"{name}_{q}_us" for name in CYCLE for q in ("p50", "p99", "max")]
    out: dict[str, Any] = {key: next((d[key] for d in details if key in d), None) for key in keys}
    out["histograms"] = {n: h for d in details for n, h in d.get("histograms", {}).items()}
    return out


def loop(device: Mapping[str, Any], controller: Mapping[str, Any]) -> dict[str, Any]:
    """The loop's figures, as `lab up --json` and `lab info` give them, from the details of
    the device's and the controller's ``finished`` events (None where an event lacks one)."""
    return {
        **{k: device.get(k) for k in LOOP_KEYS},
        "path": path(device, controller),
        "cycle": cycle(device, controller),
    }
