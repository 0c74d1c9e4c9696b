"""The device's loop logic, without its bus and clock: deadlines, late commands, the watchdog.

Per sample k the device publishes state k (:meth:`DeviceLoop.sent`, which gives the deadline
of command k), hands over every command that arrives (:meth:`DeviceLoop.command`) until the
one of sample k or the deadline, then takes the duty to hold (:meth:`DeviceLoop.close`):

- lockstep: command k is due ``lockstep_timeout_s`` after state k went out; without it the
  run fails (:class:`LockstepTimeout`);
- realtime: command k is due at ``t0 + k T + command_deadline T``; without it the command
  counts as late and the previous duty is held. After ``watchdog_ms`` without any command
  (counted from the start) the duty goes to zero with a ``watchdog`` event; the next command
  clears it (``watchdog_cleared``).

Every time is an integer in ns passed in by the caller, on two clocks: ``now_ns`` a steady
clock (deadlines, ticks), ``wall_ns`` the clock of the bus's receive stamps (latency,
watchdog). The state-to-command latency of a sample is taken from the first command of that
sample seen, whichever sample the loop is at; so is the command's transport, from its stamp
(the controller's put, on the same wall clock) to its arrival.
"""

from __future__ import annotations

import numpy as np

from lab.core.durations import Durations
from lab.core.messages import EventKind, Notice
from lab.errors import LabError


class LockstepTimeout(LabError):
    """No command came for a sample within lockstep_timeout_s."""


class DeviceLoop:
    """The device's loop logic over ``samples`` samples of ``period_ns`` each."""

    def __init__(
        self,
        samples: int,
        period_ns: int,
        *,
        realtime: bool,
        command_deadline: float,
        watchdog_ms: float,
        lockstep_timeout_s: float,
    ) -> None:
        self.samples = samples
        self.period_ns = period_ns
        self.realtime = realtime
        self.lockstep_timeout_s = lockstep_timeout_s
        self.wait_ns = (
            int(command_deadline * period_ns) if realtime else int(lockstep_timeout_s * 1e9)
        )
        self.watchdog_ns = int(watchdog_ms * 1e6)
        self.duty = np.zeros(2)
        self.late = 0
        self.tripped = False
        self.done = 0  # samples closed
        self._sent_ns = np.zeros(samples, dtype=np.int64)
        self._latency = Durations(samples)
        self._transport = Durations(samples)
        self._t0_ns = 0
        self._last_command_ns = 0
        self._k = -1
        self._got = False

    def start(self, now_ns: int, wall_ns: int) -> None:
        """The run starts: sample 0 ticks at ``now_ns``; the watchdog counts from ``wall_ns``."""
        self._t0_ns = now_ns
        self._last_command_ns = wall_ns

    def tick_ns(self, k: int) -> int:
        """When sample ``k`` starts in realtime (steady clock, ns)."""
        return self._t0_ns + k * self.period_ns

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
        self.duty = np.array(duty)
        self._last_command_ns = received_ns
        self._got = True
        return True

    def close(self, wall_ns: int) -> Notice | None:
        """The wait for the current command is over, at ``wall_ns``: ``duty`` is what to hold
        over the sample; returns a watchdog event, if any. LockstepTimeout in lockstep
        without the command."""
        k, notice = self._k, None
        self.done = k + 1
        if self._got:
            if self.tripped:
                self.tripped = False
                notice = Notice(EventKind.WATCHDOG_CLEARED, k)
            return notice
        if not self.realtime:
            raise LockstepTimeout(f"no command for sample {k} within {self.lockstep_timeout_s:g} s")
        self.late += 1
        silent_ns = wall_ns - self._last_command_ns
        if not self.tripped and silent_ns > self.watchdog_ns:
            self.tripped = True
            notice = Notice(EventKind.WATCHDOG, k, {"silent_ms": silent_ns / 1e6})
        if self.tripped:
            self.duty = np.zeros(2)
        return notice

    def finished(self) -> Notice:
        """The ``finished`` event of the samples closed so far: counts, the state-to-command
        latency and the command's transport (us)."""
        return Notice(
            EventKind.FINISHED,
            self.done - 1,
            {
                "samples": self.done,
                "late_commands": self.late,
                "missing_commands": self._latency.missing(self.done),
                **self._latency.summary("latency", self.done),
                **self._transport.summary("command_transport", self.done),
            },
        )
