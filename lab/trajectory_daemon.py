"""The trajectory and inverse-kinematics generator as a process on the bus.

It publishes the reference of each sample ahead of the rig: a window of ``WINDOW`` samples
at the start, then every ``POLL_S`` it looks at the newest state k and publishes every
reference up to k + WINDOW. The controller joins state and reference by sample index, so the
trajectory adds no hop to the loop's critical path (device -> controller -> device), and by
polling rather than waking on each state it leaves the loop's CPU to the loop. WINDOW /
POLL_S bounds the loop rate it keeps ahead of: 50 kHz. They travel in blocks of up to BLOCK
samples a message.
"""

from __future__ import annotations

import time

from lab import bus
from lab.core import messages as msgs
from lab.runtime.daemon import Daemon

WINDOW = 1000  # samples published ahead of the rig's latest state
POLL_S = 0.02  # how often it looks at the rig's progress
BLOCK = 100  # references a message at most (each look sends what it owes in blocks)


def run(d: Daemon) -> None:
    ref = d.run.plan.reference
    n = len(ref)
    states = bus.Latest(d.session, msgs.key(msgs.RigState, d.rig))
    pub = d.publisher(msgs.Reference, bus.Flow.LOOP, BLOCK)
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
        pub.flush()

    try:
        d.ready()
        d.wait_start()
        publish_to(WINDOW - 1)
        while sent < n and not d.stop.is_set():
            time.sleep(POLL_S)
            d.poll_events()
            received = states.poll()
            if received is not None and received.seq is not None:
                publish_to(received.seq + WINDOW)
    finally:
        states.close()
        pub.close()
