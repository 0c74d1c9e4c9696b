"""The controller: PID, FPID or FN as a process on the bus, switchable while it runs.

On each state k it takes reference k (published ahead by the trajectory daemon, joined by
sample index), steps the active controller and publishes command k and telemetry k. A
``switch`` event (``lab switch``) changes the controller between samples: the new one starts
from the last command (bumpless) and a ``switched`` event confirms it.
"""

from __future__ import annotations

import time

import numpy as np

from lab import bus
from lab.core import controllers as ctl
from lab.core import messages as msgs
from lab.errors import LabError
from lab.runtime.daemon import Daemon

REFERENCE_WAIT_S = 0.1  # slice of waiting for a reference, between checks for a stop


class MissingReference(LabError):
    """The reference of a sample never arrived."""


def run(d: Daemon) -> None:
    plan = d.run.plan
    cfg, dt = plan.config, plan.dt
    states = bus.Latest(d.session, msgs.key(msgs.RigState, d.rig))
    references = bus.Fifo(d.session, msgs.key(msgs.Reference, d.rig))
    command_pub = d.publisher(msgs.Command, bus.Flow.LOOP)
    telemetry_pub = d.publisher(msgs.Telemetry, bus.Flow.TELEMETRY)
    controller = ctl.make(plan.kind, cfg.controllers)
    duty = np.zeros(2)
    pending: list[ctl.Kind] = []

    def on_switch(event: msgs.Event) -> None:
        name = str(event.detail.get("controller", "")).upper()
        if name in ctl.Kind.__members__:
            pending.append(ctl.Kind[name])
        else:
            # bad input from the bus: refused, not a fault of the run (lab up fails on faults)
            d.emit("switch_refused", error=f"unknown controller {event.detail.get('controller')!r}")

    d.handlers["switch"] = on_switch
    refs: dict[int, np.ndarray] = {}
    timeout = cfg.run.lockstep_timeout_s
    try:
        d.ready()
        d.wait_start()
        while not d.stop.is_set():
            received = states.get(REFERENCE_WAIT_S)
            d.poll_events()
            if received is None:
                continue
            try:
                state = msgs.decode(msgs.RigState, received.payload)
            except msgs.MessageError:
                continue  # malformed input on the bus moves nothing
            k = state.sample
            if pending:
                kind = pending[-1]
                pending.clear()
                if kind != controller.kind:
                    controller = ctl.make(kind, cfg.controllers)
                    controller.reset(duty)
                    d.emit("switched", k, controller=kind.name.lower())
            deadline = time.monotonic() + timeout
            while k not in refs:
                received_ref = references.get(REFERENCE_WAIT_S)
                if received_ref is not None:
                    try:
                        ref = msgs.decode(msgs.Reference, received_ref.payload)
                    except msgs.MessageError:
                        continue
                    refs[ref.sample] = np.array(ref.angle)
                else:
                    d.check_stop()
                    if time.monotonic() > deadline:
                        raise MissingReference(f"no reference for sample {k} within {timeout:g} s")
            for old in [i for i in refs if i < k]:
                del refs[old]
            duty = controller.step(np.array(state.angle), refs.pop(k), dt)
            stamp = msgs.stamp_from_ns(time.time_ns())
            command_pub.put(
                msgs.encode(msgs.Command(stamp, k, tuple(duty), int(controller.kind))), k
            )
            t = controller.terms
            telemetry = msgs.Telemetry(
                stamp,
                k,
                int(controller.kind),
                tuple(t[:, ctl.T_ERR]),
                tuple(t[:, ctl.T_P]),
                tuple(t[:, ctl.T_I]),
                tuple(t[:, ctl.T_D]),
                tuple(t[:, ctl.T_FUZZY]),
                tuple(t[:, ctl.T_W : ctl.T_W + 3].ravel()),
                tuple(t[:, ctl.T_VOLT]),
            )
            telemetry_pub.put(msgs.encode(telemetry), k)
            if k == len(plan.reference) - 1:
                break
    finally:
        states.close()
        references.close()
        command_pub.close()
        telemetry_pub.close()
