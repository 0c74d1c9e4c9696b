"""When the recorder may close its file, without its bus and clock.

After the device's ``finished`` event (:meth:`Drain.finished`) the recorder records until
every loop topic has reached the last sample; after that, or after a stop, it records
``drain_s`` more (lossy topics may still trickle in), and closes once nothing is queued.
Once every other daemon of the run has ended (its ``exited``, ``stopped`` or ``fault``
event recorded: :meth:`Drain.ended`), nothing more comes, and ``settle_s`` after the last of
those is enough. Times are integer ns on a steady clock, passed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping


class Drain:
    """The end of a recording of the topics ``loop_keys`` (each must reach the last sample),
    which the daemons ``others`` publish."""

    def __init__(
        self,
        drain_s: float,
        loop_keys: Collection[str],
        others: Collection[str] = (),
        settle_s: float = 0.1,
    ) -> None:
        self.drain_ns = int(drain_s * 1e9)
        self.settle_ns = int(settle_s * 1e9)
        self.loop_keys = loop_keys
        self.final: int | None = None  # the device's last sample, once it finished
        self.until_ns: float = math.inf  # when the drain ends; inf while it has not begun
        self._running = set(others)  # the daemons not ended yet
        self._quiet_ns: float = math.inf  # when the last of them ended; inf while one runs

    def finished(self, sample: int) -> None:
        """The device ran its last sample, ``sample``."""
        self.final = sample

    def ended(self, daemon: str, now_ns: int) -> None:
        """``daemon``'s last event was recorded at ``now_ns``: it publishes nothing more."""
        if daemon in self._running:
            self._running.discard(daemon)
            if not self._running:
                self._quiet_ns = now_ns

    def update(
        self, now_ns: int, stopped: bool, lasts: Callable[[], Mapping[str, int | None]]
    ) -> None:
        """At ``now_ns``, begin the drain if a stop came (``stopped``) or every loop topic
        reached the final sample; ``lasts()``: the last sample recorded of each topic so far
        (asked for only while the drain waits for them)."""
        if self.until_ns == math.inf and (
            stopped or (self.final is not None and self._reached(lasts(), self.final))
        ):
            self.until_ns = now_ns + self.drain_ns
        if self.until_ns != math.inf:
            self.until_ns = min(self.until_ns, self._quiet_ns + self.settle_ns)

    def _reached(self, lasts: Mapping[str, int | None], final: int) -> bool:
        return all(k in lasts and (lasts[k] or 0) >= final for k in self.loop_keys)

    def over(self, now_ns: int, backlog: int) -> bool:
        """Whether to close now: the drain is over and ``backlog`` (samples queued) is 0."""
        return now_ns > self.until_ns and backlog == 0
