"""The trajectory and inverse-kinematics generator as a process on the bus.

It publishes the reference of each sample ahead of the rig: a window of ``WINDOW`` samples
at the start, then, on each state k, every reference up to k + WINDOW. The controller joins
state and reference by sample index, so the trajectory adds no hop to the loop's critical
path (device -> controller -> device).
"""

from __future__ import annotations

import time

from lab import bus
from lab.core import messages as msgs
from lab.daemon import Daemon

WINDOW = 200  # samples published ahead of the rig's latest state
STATE_WAIT_S = 0.1


def run(d: Daemon) -> None:
    ref = d.run.plan.reference
    n = len(ref)
    states = bus.Latest(d.session, msgs.key(msgs.RigState, d.rig))
    pub = d.publisher(msgs.Reference, bus.Flow.LOOP)
    sent = 0

    def publish_to(last: int) -> None:
        nonlocal sent
        stamp = msgs.stamp_from_ns(time.time_ns())
        while sent <= min(last, n - 1):
            k = sent
            message = msgs.Reference(
                stamp, k, tuple(ref.angle[k]), tuple(ref.rate[k]), float(ref.x[k]), float(ref.y[k])
            )
            pub.put(msgs.encode(message), k)
            sent += 1

    try:
        d.ready()
        d.wait_start()
        publish_to(WINDOW - 1)
        while sent < n and not d.stop.is_set():
            received = states.get(STATE_WAIT_S)
            d.poll_events()
            if received is not None and received.seq is not None:
                publish_to(received.seq + WINDOW)
    finally:
        states.close()
        pub.close()
