"""Two hosts: the rig in one network namespace, a viewer in another, linked by a veth pair.

The namespaces and their 10.231.x.0/24 link are made by the test and removed after it; it
skips where network namespaces cannot be made (not root, no iproute2).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from conftest import Children

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

STARTUP_S = 120.0


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@pytest.fixture
def hosts() -> Iterator[tuple[str, str, str]]:
    """(rig namespace, viewer namespace, the rig host's address)."""
    if shutil.which("ip") is None:
        pytest.skip("no iproute2")
    tag = uuid.uuid4().hex[:6]
    rig, viewer, net = f"lab{tag}r", f"lab{tag}v", int(tag[:2], 16)
    try:
        _ip("netns", "add", rig)
        _ip("netns", "add", viewer)
        _ip("link", "add", f"r{tag}", "type", "veth", "peer", "name", f"v{tag}")
        _ip("link", "set", f"r{tag}", "netns", rig)
        _ip("link", "set", f"v{tag}", "netns", viewer)
        _ip("-n", rig, "addr", "add", f"10.231.{net}.1/24", "dev", f"r{tag}")
        _ip("-n", viewer, "addr", "add", f"10.231.{net}.2/24", "dev", f"v{tag}")
        for ns, dev in ((rig, f"r{tag}"), (viewer, f"v{tag}")):
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        for ns in (rig, viewer):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        pytest.skip(f"cannot make network namespaces here: {exc}")
    try:
        yield rig, viewer, f"10.231.{net}.1"
    finally:
        for ns in (rig, viewer):  # deleting a namespace deletes its end of the veth pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def lab_in(children: Children, ns: str, *args: str):  # type: ignore[no-untyped-def]
    return children.run(["ip", "netns", "exec", ns, sys.executable, "-m", "lab", *args])


def test_a_viewer_on_another_host_watches_the_joints_but_cannot_move_the_rig(
    children: Children, hosts: tuple[str, str, str]
) -> None:
    rig, viewer, address = hosts
    run = lab_in(
        children,
        rig,
        "up",
        "--mode",
        "realtime",
        "--duration",
        "15",
        "--no-record",
        "--listen",
        "tcp/0.0.0.0:7448",
        "--json",
    )
    echo = lab_in(
        children, viewer, "echo", "rig/state", "--connect", f"tcp/{address}:7448", "--count", "5"
    )
    first = echo.expect("rig/state sample=", STARTUP_S)
    assert first.startswith("lab/excavator/rig/state sample=")
    assert echo.proc.wait(timeout=60) == 0
    switch = lab_in(children, viewer, "switch", "fn", "--connect", f"tcp/{address}:7448")
    assert switch.proc.wait(timeout=60) == 1  # refused: the viewer's host is not trusted
    summary = run.expect('"controller"', STARTUP_S)
    assert run.proc.wait(timeout=60) == 0
    assert '"controller": "fpid"' in summary
