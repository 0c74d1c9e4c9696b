"""What `lab up` supervises: the daemons it starts (children, by PID) and the daemons of its
run that it did not start (elsewhere: on another host, or started by hand), by liveliness.

A child that exits non-zero fails the run, but for one whose zenoh hung as it joined
(``REJOIN_EXIT``, before it was ready): ``lab up`` starts the daemons again. A daemon
elsewhere cannot be polled: it fails the run when its liveliness token goes without its
``stopped``, ``exited`` or ``fault`` event within ``GONE_GRACE_S`` (events and tokens travel
apart, so a daemon that ends well may take that long to be heard).
Killed, or cut off from the hub, it says nothing.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Iterable
from typing import Any

from lab import bus
from lab.recording.options import RecordOptions
from lab.runplan import RunOptions
from lab.runtime.daemon import COMMAND_LINE_ENV, GO, REJOIN_EXIT, RUN_ID_ENV

GONE_GRACE_S = 0.5  # s a daemon may be gone (exited, or elsewhere unseen) before its last event
Children = dict[str, subprocess.Popen[bytes]]


def spawn(
    name: str,
    opts: RunOptions,
    expect: tuple[str, ...],
    record: RecordOptions | None,
    *,
    standby: bool = False,
) -> subprocess.Popen[bytes]:
    """`lab daemon NAME` of the run as a fresh interpreter (never a fork of zenoh's process)."""
    args = [sys.executable, "-m", "lab", "daemon", name, *opts.argv(), "--expect", ",".join(expect)]
    if name == "recorder" and record is not None:
        args += record.argv() + (["--standby"] if standby else [])
    env = {**os.environ, COMMAND_LINE_ENV: os.environ.get(COMMAND_LINE_ENV, shlex.join(sys.argv))}
    env[RUN_ID_ENV] = opts.run_id  # every daemon and segment of the run carries it
    stdin = subprocess.PIPE if standby else subprocess.DEVNULL
    return subprocess.Popen(args, stdin=stdin, stdout=sys.stderr, env=env)


def restart(
    children: Children,
    spares: Children,
    restarts: list[dict[str, object]],
    opts: RunOptions,
    expect: tuple[str, ...],
    record: RecordOptions | None,
) -> None:
    """Replace each dead daemon that has a live standby by it, and start a new standby."""
    for name, spare in list(spares.items()):
        code = children[name].poll()
        if code is None or code == 0 or spare.poll() is not None:
            continue
        try:
            spare.stdin.write(GO)  # type: ignore[union-attr]  # a standby's stdin is a pipe
            spare.stdin.flush()  # type: ignore[union-attr]
        except OSError:  # the standby died too: the run fails on the dead daemon
            continue
        restarts.append({"daemon": name, "exit_code": code})
        children[name] = spare
        spares[name] = spawn(name, opts, expect, record, standby=True)


def release(spare: subprocess.Popen[bytes]) -> None:
    """Tell a standby it is not needed (end of its stdin)."""
    if spare.stdin is not None:
        with contextlib.suppress(OSError):  # it is gone already
            spare.stdin.close()


def rejoining(children: Children) -> list[str]:
    """The children that exited because their zenoh hung as they joined (``REJOIN_EXIT``)."""
    return sorted(name for name, child in children.items() if child.poll() == REJOIN_EXIT)


def check(children: Children, faults: list[str], said: set[str], exits: dict[str, float]) -> None:
    """Note in ``faults`` (once) each child that exited non-zero without its last event
    (``said``: the daemons that sent one) GONE_GRACE_S after it was first seen exited
    (``exits``: since when, monotonic s): its own fault event, if it comes, says why."""
    now = time.monotonic()
    for name, child in children.items():
        code = child.poll()
        if code in (None, 0) or name in said or now - exits.setdefault(name, now) < GONE_GRACE_S:
            continue
        fault = f"{name} exited with {code}"
        if fault not in faults:
            faults.append(fault)


def reap(children: Children, timeout: float) -> dict[str, int]:
    """Wait for the children to exit; terminate, then kill, those that do not, by PID."""
    deadline = time.monotonic() + timeout
    for child in children.values():
        try:
            child.wait(max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            child.terminate()
    for child in children.values():
        try:
            child.wait(5.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    return {name: child.returncode for name, child in children.items()}


class Elsewhere(bus.Presence):
    """The liveliness of the run's daemons that this `lab up` did not start."""

    def __init__(self, session: Any, rig: str, names: Iterable[str]) -> None:
        super().__init__(session, rig)
        self._names = frozenset(names)
        self._seen: set[str] = set()
        self._gone: dict[str, float] = {}  # since when (monotonic s), of those seen

    def check(self, said: set[str], faults: list[str]) -> None:
        """Note in ``faults`` (once) each daemon elsewhere, seen alive, that is gone longer
        than GONE_GRACE_S without its last event (``said``: the daemons that sent one)."""
        alive, now = self.alive, time.monotonic()
        for name in sorted(self._names):
            if name in alive:
                self._seen.add(name)
                self._gone.pop(name, None)
            elif name in self._seen and name not in said:
                if now - self._gone.setdefault(name, now) < GONE_GRACE_S:
                    continue
                fault = f"{name} is gone without a word (not started here: its host or link?)"
                if fault not in faults:
                    faults.append(fault)
