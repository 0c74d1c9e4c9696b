"""Cost of the per-sample payloads built from arrays: the device's truth and the controller's
telemetry, packed from their values against built and encoded.

Usage: python bench/codec_speed.py [--calls 20000] [--repeats 5]

The baseline is the general path, ``encode(RigTruth.from_truth(...))`` and
``encode(TelemetryFn(...))``: a message object built from the array, then packed
field by field. Ours is ``encode_values``, which packs the same bytes from the values in one
go (checked equal here). Prints the median time per call of each over the repeats, and their
ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from lab.core import messages as msgs
from lab.core.fuzzy_neural import FuzzyNeural


def per_call_us(f: Callable[[], bytes], calls: int) -> float:
    t0 = time.perf_counter_ns()
    for _ in range(calls):
        f()
    return (time.perf_counter_ns() - t0) / calls / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    truth = np.linspace(-1.0, 1.0, 2 * len(msgs.TRUTH_VALUES))
    telemetry, names = msgs.telemetry_of(FuzzyNeural), [t.name for t in FuzzyNeural.telemetry]
    terms = np.linspace(-1.0, 1.0, 2 * len(names)).reshape(2, len(names))
    error = np.array([0.01, -0.02])
    fields = {n: (float(terms[0, i]), float(terms[1, i])) for i, n in enumerate(names)}
    stamp = msgs.stamp_from_ns(1_700_000_000_123_456_789)
    pairs = {
        "truth": (
            lambda: msgs.encode(msgs.RigTruth.from_truth(stamp, 42, truth)),
            lambda: msgs.encode_values(msgs.RigTruth, stamp, 42, truth),
        ),
        "telemetry": (
            lambda: msgs.encode(telemetry(stamp, 42, (float(error[0]), float(error[1])), **fields)),
            lambda: msgs.encode_values(telemetry, stamp, 42, msgs.telemetry_values(error, terms)),
        ),
    }
    for name, (general, packed) in pairs.items():
        assert general() == packed()
        times = []
        for f in (general, packed):
            per_call_us(f, 1000)  # warm-up
            times.append(statistics.median(per_call_us(f, args.calls) for _ in range(args.repeats)))
        print(
            f"{name:10} built and encoded {times[0]:6.2f} us, encode_values {times[1]:6.2f} us "
            f"per call: encode_values is {times[0] / times[1]:.1f}x the general path"
        )


if __name__ == "__main__":
    main()
