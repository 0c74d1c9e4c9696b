"""The controller: PID, FPID or FN as a process on the bus, switchable while it runs.

On each state k (from the device, on the loop's link) it takes reference k (published
ahead by the trajectory daemon, joined by sample index: :class:`lab.core.join.ReferenceJoin`),
steps the active controller and publishes command k on the loop's link (and, in blocks of
``[run] block``, on the command's topic, with telemetry k). A ``switch`` event
(``lab switch``) changes the controller between samples, bumpless
(:class:`lab.core.switch.Switchable`), and a ``switched`` event confirms it. This
module is their bus and clock.
"""

from __future__ import annotations

import math
import time

import numpy as np

from lab import bus
from lab.core import messages as msgs
from lab.core import warm
from lab.core.durations import Durations
from lab.core.fallback import FALLBACKS, Guarded
from lab.core.join import ReferenceJoin
from lab.core.units import DEG_PER_RAD
from lab.runtime.daemon import Daemon

STATE_WAIT_S = 0.1  # slice of waiting for a state, between checks for a stop
REFERENCE_POLL_S = 0.001  # how often to look again for a reference that has not come yet


def run(d: Daemon) -> None:
    plan = d.run.plan
    last = len(plan.reference) - 1
    block = plan.config.run.block
    states = bus.Latest(d.session, msgs.loop_key(msgs.RigState, d.rig))
    references = bus.Tap(d.session, msgs.key(msgs.Reference, d.rig))
    command_pub = d.publisher(msgs.Command, bus.Flow.LOOP, block, loop=True)
    kinds = {**{n: c.found.cls for n, c in plan.controllers.items()}, **FALLBACKS}
    telemetry = {  # each controller's telemetry topic, in blocks
        n: (cls := msgs.telemetry_of(kind), d.publisher(cls, bus.Flow.TELEMETRY, block))
        for n, kind in kinds.items()
    }
    active = plan.switchable()
    timing = plan.config.run
    budget_s = timing.step_budget * plan.dt if d.run.mode == "realtime" else math.inf
    guard = Guarded(active, timing.fallback, budget_s, timing.overruns)
    transport, compute = Durations(last + 1), Durations(last + 1)  # state in; state -> command
    steps = Durations(last + 1)  # the step alone
    join = ReferenceJoin(plan.config.run.lockstep_timeout_s)

    n = 0  # samples stepped
    stepped = active.name  # the controller whose telemetry went last

    def take_references() -> int:
        """Join every reference that came since the last look; how many messages came."""
        batch = references.take()
        for r in batch:
            try:
                ref = msgs.decode(msgs.Reference, r.payload)
            except msgs.MessageError:
                d.refuse(r)  # malformed input on the bus moves nothing
                continue
            join.add(ref.sample, ref.angle)
        return len(batch)

    def on_switch(event: msgs.Event) -> None:
        # bad input from the bus is refused, not a fault of the run (lab up fails on faults)
        d.report(active.request(event.detail.get("controller")))

    def on_set(event: msgs.Event) -> None:
        d.report(active.request_set(event.detail.get("tables")))

    def on_get(event: msgs.Event) -> None:
        d.emit(msgs.EventKind.PARAMS, n, values=active.values, active=active.name)

    d.handlers[msgs.EventKind.SWITCH] = on_switch
    d.handlers[msgs.EventKind.SET] = on_set
    d.handlers[msgs.EventKind.GET_PARAMS] = on_get
    try:
        warm.controller([c.make() for c in plan.controllers.values()], plan.dt)
        d.ready()
        d.wait_start()
        while not d.stop.is_set():
            received = states.get(STATE_WAIT_S)
            d.poll_events()
            if received is None:
                continue
            try:
                state = msgs.decode(msgs.RigState, received.payload)
            except msgs.MessageError:
                d.refuse(received)  # malformed input on the bus moves nothing
                continue
            k, arrived_ns = state.sample, received.received_ns
            d.report(active.apply(k), active.apply_sets(k))
            join.due(k, time.monotonic_ns())
            while (reference := join.take(k)) is None:
                if not take_references():  # reference k is behind: the trajectory lags
                    time.sleep(REFERENCE_POLL_S)
                    d.check_stop()
                    join.check(time.monotonic_ns())
            measured = np.array(state.angle)
            began = time.perf_counter()
            duty, failed = guard.step(k, measured * DEG_PER_RAD, reference * DEG_PER_RAD, plan.dt)
            spent = time.perf_counter() - began
            steps.record(k, round(spent * 1e9))
            d.report(failed, guard.timed(k, spent))
            put_ns = time.time_ns()
            stamp = msgs.stamp_from_ns(put_ns)
            command_pub.put(msgs.encode(msgs.Command(stamp, k, tuple(duty))), k)
            if active.name != stepped:  # the last one's block goes now, not at the end
                telemetry[stepped][1].flush()
                stepped = active.name
            cls, telemetry_pub = telemetry[stepped]
            terms = msgs.telemetry_values(reference - measured, active.controller.terms)
            telemetry_pub.put(msgs.encode_values(cls, stamp, k, terms), k)
            transport.record(k, arrived_ns - msgs.stamp_to_ns(state.stamp))
            compute.record(k, put_ns - arrived_ns)
            take_references()  # as they come, after the command: never a window's at once
            n = k + 1
            if k == last:
                break
        command_pub.flush()
        telemetry[stepped][1].flush()
        path = {**transport.summary("state_transport", n), **compute.summary("controller", n)}
        path |= {**steps.summary("step", n), "histograms": {"step": steps.histogram(n)}}
        d.report(msgs.Notice(msgs.EventKind.FINISHED, max(n - 1, 0), {"samples": n, **path}))
    finally:
        states.close()
        references.close()
        command_pub.close()
        for _, publisher in telemetry.values():
            publisher.close()
