"""Cost of encoding the device's truth: packed from the truth vector against built and encoded.

Usage: python bench/codec_speed.py [--calls 20000] [--repeats 5]

The baseline is the general path, ``encode(RigTruth.from_truth(...))``: a message object
built from the vector, then packed field by field. Ours is ``encode_values``, which packs the
same bytes from the vector in one go (checked equal here). Prints the median time per call
of each over the repeats, and their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from lab.core import messages as msgs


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
    stamp = msgs.stamp_from_ns(1_700_000_000_123_456_789)

    def general() -> bytes:
        return msgs.encode(msgs.RigTruth.from_truth(stamp, 42, truth))

    def packed() -> bytes:
        return msgs.encode_values(msgs.RigTruth, stamp, 42, truth)

    assert general() == packed()
    times = {}
    for name, f in (("encode(from_truth)", general), ("encode_values", packed)):
        per_call_us(f, 1000)  # warm-up
        times[name] = statistics.median(per_call_us(f, args.calls) for _ in range(args.repeats))
        print(f"{name:20} {times[name]:7.2f} us per call")
    ratio = times["encode(from_truth)"] / times["encode_values"]
    print(f"encode_values is {ratio:.1f}x the general path")


if __name__ == "__main__":
    main()
