"""The device's loop logic, without its bus and clock: deadlines, late commands, the watchdog,
the soft limits and the e-stop.

Per sample k the device publishes state k (:meth:`DeviceLoop.sent`, which gives the deadline
of command k), hands over every command that arrives (:meth:`DeviceLoop.command`) until the
one of sample k or the deadline, then takes the duty to apply over the sample
(:meth:`DeviceLoop.close`, given the encoder angles of state k):

- lockstep: command k is due ``lockstep_timeout_s`` after state k went out; without it the
  run fails (:class:`LockstepTimeout`);
- realtime: command k is due at ``t0 + k T + command_deadline T``; without it the command
  counts as late and the previous one is held. Once no fresh command (the one of the sample
  closing) came for ``watchdog_ms`` (counted from the start), the duty is zero from that
  sample on, with a ``watchdog`` event, until a fresh command clears it
  (``watchdog_cleared``). Silence counts both in samples (the rig's time: a device that
  runs behind and catches up does not stretch it) and on the wall clock since the last
  fresh command arrived, whichever is longer.
- both: the duty held is zeroed on a joint it drives past a soft limit
  (:func:`lab.core.limits.hold`, as ``lab sim`` does), with a ``limit`` event when the held
  duty starts to press into that limit (not again until it lets go); after
  :meth:`DeviceLoop.estop` the duty is zero for the rest of the run.

In realtime, every half second of samples ``close`` adds a ``progress`` event: the loop so far
(samples, late commands, the p99 of state->command), which ``lab status`` shows live.

Every time is an integer in ns passed in by the caller, on two clocks: ``now_ns`` a steady
clock (deadlines, ticks), ``wall_ns`` the clock of the bus's receive stamps (latency,
watchdog). The state-to-command latency of a sample is taken from the first command of that
sample seen, whichever sample the loop is at; so is the command's transport, from its stamp
(the controller's put, on the same wall clock) to its arrival.
"""

from __future__ import annotations

import numpy as np

from lab.core import JOINTS
from lab.core.durations import Durations
from lab.core.limits import hold
from lab.core.messages import EventKind, Notice
from lab.errors import LabError


class LockstepTimeout(LabError):
    """No command came for a sample within lockstep_timeout_s."""


PROGRESS_EVERY_S = 0.5  # realtime: how often the loop says how it goes (a ``progress`` event)
PROGRESS_LAG = 100  # samples whose command may still come: left out of a progress's p99


class DeviceLoop:
    """The device's loop logic over ``samples`` samples of ``period_ns`` each, within the soft
    limits ``bounds`` (rad, [joint, (min, max)]: ``rig.soft_bounds``)."""

    def __init__(
        self,
        samples: int,
        period_ns: int,
        *,
        realtime: bool,
        command_deadline: float,
        watchdog_ms: float,
        lockstep_timeout_s: float,
        bounds: np.ndarray,
    ) -> None:
        self.samples = samples
        self.period_ns = period_ns
        self.realtime = realtime
        self.lockstep_timeout_s = lockstep_timeout_s
        self.wait_ns = (
            int(command_deadline * period_ns) if realtime else int(lockstep_timeout_s * 1e9)
        )
        self.watchdog_ns = int(watchdog_ms * 1e6)
        self.bounds = np.array(bounds, dtype=np.float64)
        self.asked = np.zeros(2)  # the duty of the command held
        self.duty = np.zeros(2)  # what to apply over the sample: asked, less limits and zeros
        self.late = 0
        self.tripped = False
        self.estopped: int | None = None  # the first sample the e-stop zeroed
        self.done = 0  # samples closed
        self._pressing = [0, 0]  # per joint: the limit the held duty presses into (-1 min, 1 max)
        self._sent_ns = np.zeros(samples, dtype=np.int64)
        self._latency = Durations(samples)
        self._transport = Durations(samples)
        self._wake = Durations(samples)  # realtime: how late each tick woke the device
        self._period = Durations(samples)  # realtime: tick to tick
        self._woke_ns: int | None = None
        self._t0_ns = 0
        self._last_command_ns = 0
        self._fresh = 0  # the sample of the last fresh command (the start counts as one)
        self._k = -1
        self._got = False
        self._progress_every = max(1, round(PROGRESS_EVERY_S * 1e9 / period_ns))

    def start(self, now_ns: int, wall_ns: int) -> None:
        """The run starts: sample 0 ticks at ``now_ns``; the watchdog counts from ``wall_ns``."""
        self._t0_ns = now_ns
        self._last_command_ns = wall_ns

    def tick_ns(self, k: int) -> int:
        """When sample ``k`` starts in realtime (steady clock, ns)."""
        return self._t0_ns + k * self.period_ns

    def woke(self, k: int, now_ns: int) -> None:
        """Realtime: the device woke for sample ``k`` at ``now_ns`` (steady clock)."""
        self._wake.record(k, now_ns - self.tick_ns(k))
        if self._woke_ns is not None:
            self._period.record(k, now_ns - self._woke_ns)
        self._woke_ns = now_ns

    def sent(self, k: int, now_ns: int, wall_ns: int) -> int:
        """State ``k`` went out at ``now_ns`` (``wall_ns``); returns when command k is due."""
        self._k, self._got = k, False
        self._sent_ns[k] = wall_ns
        return (self.tick_ns(k) if self.realtime else now_ns) + self.wait_ns

    def command(
        self,
        sample: int,
        duty: tuple[float, float],
        received_ns: int,
        stamp_ns: int | None = None,
    ) -> bool:
        """A command for ``sample`` arrived at ``received_ns`` (wall), put at ``stamp_ns`` (its
        stamp, if known); True if it is the one the current sample waits for (then taken)."""
        if 0 <= sample < self.samples:
            self._latency.record(sample, received_ns - int(self._sent_ns[sample]))
            if stamp_ns is not None:
                self._transport.record(sample, received_ns - stamp_ns)
        if sample != self._k:
            return False
        self.asked[:] = duty
        self._last_command_ns = received_ns
        self._got = True
        return True

    def close(self, wall_ns: int, angle: np.ndarray) -> tuple[Notice, ...]:
        """The wait for the current command is over, at ``wall_ns``, with the encoder at
        ``angle`` (rad): ``duty`` is what to apply over the sample; returns the events of the
        sample (watchdog, limits). LockstepTimeout in lockstep without the command."""
        k, notices = self._k, ()
        self.done = k + 1
        if self._got:
            self._fresh = k
            if self.tripped:
                self.tripped = False
                notices = (Notice(EventKind.WATCHDOG_CLEARED, k),)
        elif not self.realtime:
            raise LockstepTimeout(f"no command for sample {k} within {self.lockstep_timeout_s:g} s")
        else:
            self.late += 1
            silent_ns = max((k - self._fresh) * self.period_ns, wall_ns - self._last_command_ns)
            if not self.tripped and silent_ns >= self.watchdog_ns:
                self.tripped = True
                notices = (Notice(EventKind.WATCHDOG, k, {"silent_ms": silent_ns / 1e6}),)
        if self.realtime and self.done % self._progress_every == 0:
            notices += (self.progress(),)
        if self.tripped or self.estopped is not None:
            self.duty.fill(0.0)
            return notices
        held = hold(angle, self.asked, self.bounds, self.duty)
        if held or self._pressing[0] or self._pressing[1]:
            notices += self._limits(k, angle, held)
        return notices

    def _limits(self, k: int, angle: np.ndarray, held: int) -> tuple[Notice, ...]:
        """The ``limit`` events of sample k, the joints ``held`` (bit mask) at ``angle``."""
        notices = []
        for j, joint in enumerate(JOINTS):
            asked = float(self.asked[j])
            if held >> j & 1:
                side = 1 if asked > 0 else -1
                if self._pressing[j] != side:
                    self._pressing[j] = side
                    limit = float(self.bounds[j, 1 if side > 0 else 0])
                    detail = {
                        "joint": joint,
                        "angle_rad": float(angle[j]),
                        "limit_rad": limit,
                        "duty": asked,
                    }
                    notices.append(Notice(EventKind.LIMIT, k, detail))
            elif asked * self._pressing[j] <= 0:  # it lets go: stops, or drives back
                self._pressing[j] = 0
        return tuple(notices)

    def estop(self, by: str) -> Notice:
        """Zero the duty from the sample not closed yet to the end of the run (latched); the
        ``estopped`` event names that first sample and who asked (``by``), on every request."""
        if self.estopped is None:
            self.estopped = self.done
        return Notice(EventKind.ESTOPPED, self.estopped, {"by": by})

    def progress(self) -> Notice:
        """The ``progress`` event of the samples closed so far: how many, the late commands,
        and the p99 of state->command latency (us, to 10 us) of all but the last
        PROGRESS_LAG samples. ``close`` adds one every PROGRESS_EVERY_S in realtime."""
        p99 = self._latency.running_quantile(max(self.done - PROGRESS_LAG, 0), 0.99)
        detail = {"samples": self.done, "late_commands": self.late, "latency_p99_us": p99}
        return Notice(EventKind.PROGRESS, self.done - 1, detail)

    def finished(self) -> Notice:
        """The ``finished`` event of the samples closed so far: counts, the state-to-command
        latency, the command's transport and (realtime) the ticks' wake-up lateness and
        period, in us, with the histograms of latency, wake and period."""
        return Notice(
            EventKind.FINISHED,
            self.done - 1,
            {
                "samples": self.done,
                "late_commands": self.late,
                "missing_commands": self._latency.missing(self.done),
                **self._latency.summary("latency", self.done),
                **self._transport.summary("command_transport", self.done),
                **self._wake.summary("wake", self.done),
                **self._period.summary("period", self.done),
                "histograms": {
                    "latency": self._latency.histogram(self.done),
                    "wake": self._wake.histogram(self.done),
                    "period": self._period.histogram(self.done),
                },
            },
        )
