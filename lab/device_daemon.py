"""The device: the simulated rig (MMP dynamics, encoder, PWM) as a process on the bus.

Each sample k it publishes the encoder state k (and the simulator's truth), takes command k
and holds it for T (zero-order hold), the same order as ``lab.core.loop``:

- lockstep: it waits for command k however long it takes (up to ``lockstep_timeout_s``), so
  the run is deterministic and equals ``lab sim`` bit for bit;
- realtime: it ticks at 1/T on the wall clock; a command k that is not there by
  ``command_deadline`` x T is late: the previous duty is held, and after ``watchdog_ms``
  without any command the PWM goes to zero (a ``watchdog`` event).

Its ``finished`` event carries the loop statistics: samples, late and missing commands, and
the state-to-command latency p50/p99 in microseconds, measured here.
"""

from __future__ import annotations

import time

import numpy as np

from lab import bus
from lab.core import messages as msgs
from lab.core import rig
from lab.errors import LabError
from lab.runtime.daemon import Daemon


class LockstepTimeout(LabError):
    """No command came for a sample within lockstep_timeout_s."""


def run(d: Daemon) -> None:
    plan = d.run.plan
    cfg, dt = plan.config, plan.dt
    n = len(plan.reference)
    plant = rig.Rig(cfg.rig, (float(plan.reference.angle[0, 0]), float(plan.reference.angle[0, 1])))
    state_pub = d.publisher(msgs.RigState, bus.Flow.LOOP)
    truth_pub = d.publisher(msgs.RigTruth, bus.Flow.TELEMETRY)
    commands = bus.Latest(d.session, msgs.key(msgs.Command, d.rig))
    realtime = d.run.mode == "realtime"
    sent_ns = np.zeros(n, dtype=np.int64)
    latency_ns = np.full(n, -1, dtype=np.int64)
    late = 0
    duty = np.zeros(2)
    watchdog_ns = int(cfg.run.watchdog_ms * 1e6)
    tripped = False
    try:
        d.ready()
        d.wait_start()
        t0 = time.monotonic_ns()
        last_command_ns = time.time_ns()  # the watchdog counts silence from the start
        period_ns = int(round(dt * 1e9))
        wait_ns = (
            int(cfg.run.command_deadline * period_ns)
            if realtime
            else int(cfg.run.lockstep_timeout_s * 1e9)
        )
        for k in range(n):
            counts, angles = plant.encoder()
            now = time.time_ns()
            state = msgs.RigState(msgs.stamp_from_ns(now), k, k * dt, tuple(angles), tuple(counts))
            truth = plant.truth()
            state_pub.put(msgs.encode(state), k)
            sent_ns[k] = now
            truth_pub.put(
                msgs.encode(
                    msgs.RigTruth(
                        msgs.stamp_from_ns(now),
                        k,
                        *(tuple(truth[i : i + 2]) for i in range(0, rig.NTRUTH, 2)),
                    )
                ),
                k,
            )
            deadline = (t0 + k * period_ns if realtime else time.monotonic_ns()) + wait_ns
            got = False
            while True:
                wait = max((deadline - time.monotonic_ns()) / 1e9, 0.0)
                received = commands.get(wait if realtime else min(wait, 0.1))
                if received is None:
                    if realtime or wait == 0.0:
                        break
                    d.check_stop()
                    continue
                try:
                    command = msgs.decode(msgs.Command, received.payload)
                except msgs.MessageError:
                    continue  # malformed input on the bus moves nothing
                if 0 <= command.sample < n and latency_ns[command.sample] < 0:
                    latency_ns[command.sample] = received.received_ns - sent_ns[command.sample]
                if command.sample == k:
                    duty = np.array(command.duty)
                    last_command_ns = received.received_ns
                    got = True
                    break
            if not got:
                if not realtime:
                    raise LockstepTimeout(
                        f"no command for sample {k} within {cfg.run.lockstep_timeout_s:g} s"
                    )
                late += 1
                if not tripped and time.time_ns() - last_command_ns > watchdog_ns:
                    tripped = True
                    d.emit("watchdog", k, silent_ms=(time.time_ns() - last_command_ns) / 1e6)
                if tripped:
                    duty = np.zeros(2)
            elif tripped:
                tripped = False
                d.emit("watchdog_cleared", k)
            plant.step(duty, dt)
            if k % 100 == 0:
                d.poll_events()
                if d.stop.is_set():
                    n = k + 1
                    break
            if realtime:
                pause = (t0 + (k + 1) * period_ns - time.monotonic_ns()) / 1e9
                if pause > 0:
                    time.sleep(pause)
        measured = latency_ns[:n][latency_ns[:n] >= 0] / 1e3
        d.emit(
            "finished",
            n - 1,
            samples=n,
            late_commands=late,
            missing_commands=int(np.count_nonzero(latency_ns[:n] < 0)),
            latency_p50_us=float(np.percentile(measured, 50)) if len(measured) else None,
            latency_p99_us=float(np.percentile(measured, 99)) if len(measured) else None,
        )
    finally:
        commands.close()
        state_pub.close()
        truth_pub.close()
