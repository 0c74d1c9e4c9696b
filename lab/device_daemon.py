"""The device: the run's plant (the simulated rig, or a real one: ``lab.core.plant``) as a
process on the bus.

Each sample k it reads the plant's encoders and publishes state k on the loop's link to the
controller (and, in blocks of ``[run] block`` samples, on the state's topic, with the
simulator's truth if the plant has it), takes command k from the loop's link and writes it
to the plant, held for T (zero-order hold) within the soft limits, the same order as
``lab.core.loop``. Lockstep waits for each command, so the run equals ``lab sim`` bit for
bit; realtime ticks at 1/T on the wall clock. Events are handled every sample, just before
its duty is settled, so a ``stop`` or an ``estop`` takes effect within one sample. Deadlines,
late commands, the watchdog, the limits, the e-stop and the statistics of its ``finished``
event are :class:`lab.core.device.DeviceLoop`'s; this module is its bus and clock. The plant
is configured and activated before ``ready``; however the run ends, its output is left off,
then it is deactivated and cleaned up. A :class:`lab.core.plant.PlantFault` fails the run
(a ``fault`` event, exit 1).
"""

from __future__ import annotations

import time

from lab import bus
from lab.core import host, warm
from lab.core import messages as msgs
from lab.core.device import DeviceLoop
from lab.core.plant import Plant, failing
from lab.runtime import placement
from lab.runtime.daemon import Daemon

STOP_CHECK_S = 0.1  # lockstep: slice of waiting for a command, between checks for a stop


def run(d: Daemon) -> None:
    plan, run_cfg = d.run.plan, d.run.plan.config.run
    n, dt, realtime = len(plan.reference), plan.dt, d.run.mode == "realtime"
    q0 = plan.reference.angle[0]
    plant = plan.make_plant()
    loop = DeviceLoop(
        n,
        round(dt * 1e9),
        realtime=realtime,
        command_deadline=run_cfg.command_deadline,
        watchdog_ms=run_cfg.watchdog_ms,
        lockstep_timeout_s=run_cfg.lockstep_timeout_s,
        bounds=plant.limits(),
    )
    block = run_cfg.block
    state_pub = d.publisher(msgs.RigState, bus.Flow.LOOP, block, loop=True)
    truth_pub = d.publisher(msgs.RigTruth, bus.Flow.TELEMETRY, block) if plant.has_truth else None
    commands = bus.Latest(d.session, msgs.loop_key(msgs.Command, d.rig))
    d.handlers[msgs.EventKind.ESTOP] = lambda event: d.report(loop.estop(event.daemon))
    configured = False
    try:
        with failing(plant):
            warm.device(plan.make_plant(), dt)
            plant.configure((float(q0[0]), float(q0[1])), dt)
            configured = True
            plant.activate()
        d.ready()
        d.wait_start()
        loop.start(time.monotonic_ns(), time.time_ns())
        before = placement.cpu_times()
        for k in range(n):
            if realtime:
                loop.woke(k, time.monotonic_ns())
            with failing(plant):
                counts, angles = plant.read()
                truth = plant.truth() if truth_pub is not None else None
            now = time.time_ns()
            stamp = msgs.stamp_from_ns(now)
            state = msgs.RigState(stamp, k, k * dt, tuple(angles), tuple(counts))
            state_pub.put(msgs.encode(state), k)
            if truth_pub is not None:
                truth_pub.put(msgs.encode_values(msgs.RigTruth, stamp, k, truth), k)
            deadline = loop.sent(k, time.monotonic_ns(), now)
            while True:
                wait = max((deadline - time.monotonic_ns()) / 1e9, 0.0)
                received = commands.get(wait if realtime else min(wait, STOP_CHECK_S))
                if received is None:
                    if realtime or wait == 0.0:
                        break
                    d.check_stop()
                    continue
                try:
                    command = msgs.decode(msgs.Command, received.payload)
                except msgs.MessageError:
                    d.refuse(received)  # malformed input on the bus moves nothing
                    continue
                stamp_ns = msgs.stamp_to_ns(command.stamp)
                if loop.command(command.sample, command.duty, received.received_ns, stamp_ns):
                    break
            d.poll_events()
            d.report(*loop.close(time.time_ns(), angles))
            with failing(plant):
                plant.write(loop.duty, dt)
            if d.stop.is_set():
                break
            if realtime and (pause := loop.tick_ns(k + 1) - time.monotonic_ns()) > 0:
                time.sleep(pause / 1e9)
        for pub in (state_pub, truth_pub):
            if pub is not None:
                pub.flush()
        finished = loop.finished()
        steal = host.steal_share(before, placement.cpu_times())
        d.report(finished._replace(detail={**finished.detail, "host_steal": steal}))
    finally:
        if configured:
            _shut_down(plant)
        commands.close()
        for pub in (state_pub, truth_pub):
            if pub is not None:
                pub.close()


def _shut_down(plant: Plant) -> None:
    """Output off, deactivated, cleaned up: each step tried even if one before it fails."""
    with failing(plant):
        try:
            plant.off()
        finally:
            try:
                plant.deactivate()
            finally:
                plant.cleanup()
