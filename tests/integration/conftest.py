"""Shared fixtures for integration tests: free loopback ports, bus sessions, child processes.

Every test gets its own rig name and hub port, so tests never hear each other. Child
processes run in their own session (process group) and are killed by that id at
teardown, grandchildren included, whatever the test did. The rigs' credentials, made on
first use, are kept in a folder of the test session (``XDG_CONFIG_HOME``), children's too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import queue
import random
import signal
import socket
import subprocess
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO

import pytest
import zenoh

from lab.bus import BusConfig, open_session, with_rig
from lab.config import load_section


@pytest.fixture(scope="session", autouse=True)
def terminal_signals() -> Iterator[None]:
    """Children start with SIGINT's default action, as a terminal's foreground job does, even
    when the suite runs with SIGINT ignored (a background job of a shell without job control):
    exec keeps an ignored signal ignored, and resets a handled one to its default."""
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.fixture(scope="session", autouse=True)
def credentials_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """``XDG_CONFIG_HOME`` of this test session and its children, where rigs' credentials go."""
    home = tmp_path_factory.mktemp("config")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("XDG_CONFIG_HOME", str(home))
        yield home


def _free_port(host: str = "127.0.0.1") -> int:
    """A port on ``host`` whose next port was free too (a hub's viewers listen there), picked
    below the OS's range for outgoing links' ports: one the OS picked there could be taken by
    any process's next outgoing link before the test's hub binds it."""
    low = _ephemeral_low()
    while True:
        port = random.randrange(10000, low - 1)
        with (
            socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s,
            socket.socket(socket.AF_INET, socket.SOCK_STREAM) as after,
        ):
            try:
                s.bind((host, port))
                after.bind((host, port + 1))
            except OSError:
                continue
            return port


def _ephemeral_low() -> int:
    """The lowest port the OS gives outgoing links (Linux: ip_local_port_range)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


@pytest.fixture(scope="session")
def free_port() -> Callable[[str], int]:
    """``free_port(host)``: a TCP port, and the one after it, that were free on ``host`` a moment
    ago (the OS picks it)."""
    return _free_port


@pytest.fixture
def rig() -> str:
    """A rig name no other test uses."""
    return f"t{uuid.uuid4().hex[:10]}"


@pytest.fixture
def hub(rig: str) -> BusConfig:
    """The default [bus] config with this test's rig name (as ``--rig`` gives it: the
    configured rig's credentials) and a free loopback hub port."""
    base = with_rig(load_section("bus", BusConfig), rig)
    return dataclasses.replace(base, listen=(f"tcp/127.0.0.1:{_free_port()}",))


OpenBus = Callable[..., zenoh.Session]


@pytest.fixture
def sessions() -> Iterator[OpenBus]:
    """``open_session`` that closes every session it opened at teardown, newest first."""
    opened: list[zenoh.Session] = []

    def open_(cfg: BusConfig, **kwargs: object) -> zenoh.Session:
        session = open_session(cfg, **kwargs)  # type: ignore[arg-type]
        opened.append(session)
        return session

    yield open_
    for session in reversed(opened):
        session.close()


class Child:
    """A child process whose stdout lines are collected by a reader thread."""

    def __init__(self, argv: Sequence[str]) -> None:
        self.argv = list(argv)
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,  # own process group: killpg(pid) reaches grandchildren
        )
        self._lines: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self._reader = threading.Thread(target=self._read, args=(self.proc.stdout,), daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)

    def expect(self, text: str, timeout: float) -> str:
        """Wait up to ``timeout`` s for a stdout line containing ``text``; return it."""
        try:
            while (line := self._lines.get(timeout=timeout)) is not None:
                if text in line:
                    return line
        except queue.Empty:
            raise AssertionError(f"no {text!r} from child within {timeout} s") from None
        self.proc.wait(timeout=timeout)
        raise AssertionError(
            f"child exited ({self.proc.returncode}) before {text!r}: {self.stderr_tail()}"
        )

    def finish(self, timeout: float) -> int:
        """Close the child's stdin (its cue to exit) and wait for its exit code."""
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        return self.proc.wait(timeout=timeout)

    def kill(self) -> None:
        """SIGKILL the child's process group, by id, and reap the child."""
        with contextlib.suppress(ProcessLookupError):  # the group is gone already
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stderr_tail(self) -> str:
        """The last lines of stderr; only once the child has exited."""
        assert self.proc.stderr is not None and self.proc.returncode is not None
        return " | ".join(self.proc.stderr.read().strip().splitlines()[-12:])

    def close(self) -> None:
        self.kill()
        self._reader.join(timeout=5)
        for stream in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()


class Children:
    """Starts child processes and always kills them at teardown."""

    def __init__(self) -> None:
        self._children: list[Child] = []

    def python(self, code: str, *args: str) -> Child:
        """Run ``sys.executable -c code args...``."""
        return self.run([sys.executable, "-c", code, *args])

    def run(self, argv: Sequence[str]) -> Child:
        child = Child(argv)
        self._children.append(child)
        return child

    def close(self) -> None:
        for child in self._children:
            child.close()


@pytest.fixture
def children() -> Iterator[Children]:
    owner = Children()
    try:
        yield owner
    finally:
        owner.close()


@pytest.fixture(scope="module")
def module_children() -> Iterator[Children]:
    """Like ``children``, shared by the tests of one module (runs that several tests inspect)."""
    owner = Children()
    try:
        yield owner
    finally:
        owner.close()
