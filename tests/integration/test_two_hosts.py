"""Hosts apart: the rig, another host and a stranger in three network namespaces.

The rig host ``A`` links to the other host ``B`` over one veth pair (10.231.x.0/24) and to the
stranger ``S`` over another (10.232.x.0/24); ``A`` also has an extra /32 address on ``lo``
(10.233.x.1, as service and anycast set-ups have), which ``S`` routes to through its veth.
Namespaces share the file system, so each host's processes get their own ``XDG_CONFIG_HOME``:
``B`` holds a copy of the rig's credentials only where its config names it, ``S`` none.
The namespaces are made by the test and removed after it; it skips where they cannot be
made (not root, no iproute2).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from test_up import assert_equals_lab_sim, read_recording

from lab.bus import BusConfig, credentials
from lab.config import load_section
from lab.core import messages as msgs

if TYPE_CHECKING:
    from conftest import Child, Children

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

STARTUP_S = 120.0  # s: generous; daemons may compile numba kernels on a cold cache
EXIT_S = 60.0
HUB, VIEWERS = 7448, 7449  # the rig host's hub and its viewers' relay (the hub's port + 1)
DURATION_S = 0.5  # of the lockstep run: 501 samples

STRANGER = r"""
import json, sys, threading, time, zenoh
from lab.core import messages as msgs
rig, hub, viewers, addresses = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]

def open_(mode, endpoint):
    conf = {"mode": mode, "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))

def relay(address):  # a client of the relay, once the hub is up
    while True:
        try:
            return open_("client", f"tcp/{address}:{viewers}")
        except zenoh.ZError:
            time.sleep(0.1)

report = {"refused": [], "states": {}, "injected": 0}
relays = {a: relay(a) for a in addresses}
for a, session in relays.items():
    report["states"][a] = 0
    def count(sample, a=a):
        report["states"][a] += 1
    session.declare_subscriber(msgs.key(msgs.RigState, rig), count)
for a in addresses:  # the hub itself, without credentials
    try:
        open_("client", f"tcp/{a}:{hub}").close()
    except zenoh.ZError:
        report["refused"].append(a)
peers = [open_("peer", f"tcp/{a}:{hub}") for a in addresses]  # retried in the background
everyone = [*relays.values(), *peers]
tokens = [s.liveliness().declare_token(msgs.rig_key(rig, "alive/" + name))
          for s in everyone for name in ("controller", "stranger")]
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
print("injecting", flush=True)
k = 0
while not done.is_set():
    stamp = msgs.stamp_from_ns(time.time_ns())
    moves = [
        (msgs.Command, msgs.Command(stamp, k % 501, (1.0, -1.0))),
        (msgs.Event, msgs.Event.of("stranger", msgs.EventKind.STOP, k, time.time_ns())),
        (msgs.Event, msgs.Event.of("stranger", msgs.EventKind.SWITCH, k, time.time_ns(),
                                   controller="pid")),
    ]
    for s in everyone:
        for cls, msg in moves:
            s.put(msgs.key(cls, rig), msgs.encode(msg), attachment=(k % 501).to_bytes(8, "little"))
    report["injected"] += 1
    k += 1
    time.sleep(0.005)
for token in tokens:
    token.undeclare()
for s in everyone:
    s.close()
print(json.dumps(report), flush=True)
"""

WITNESS = r"""
import dataclasses, json, sys, threading
from lab.bus import BusConfig, Fifo, joiner, open_session, with_rig
from lab.config import load_section
from lab.core import messages as msgs
rig, hub = sys.argv[1], sys.argv[2]
cfg = joiner(dataclasses.replace(with_rig(load_section("bus", BusConfig), rig), listen=(hub,)))
seen = set()
with open_session(cfg) as session, Fifo(session, msgs.key(msgs.Event, rig)) as events:
    alive = session.liveliness().declare_subscriber(
        msgs.rig_key(rig, "alive/*"), lambda s: seen.add(str(s.key_expr).rsplit("/", 1)[1]),
        history=True)
    print("watching", flush=True)
    sys.stdin.read()
    alive.undeclare()
    daemons = set()
    while (received := events.get(0)) is not None:
        daemons.add(msgs.decode(msgs.Event, received.payload).daemon)
print(json.dumps({"alive": sorted(seen), "events_from": sorted(daemons)}), flush=True)
"""


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@dataclass(frozen=True, slots=True)
class Hosts:
    rig: str  # namespace of the rig host A
    other: str  # namespace of the other host B
    stranger: str  # namespace of the stranger S
    rig_address: str  # A on the A-B link
    stranger_side: str  # A on the A-S link
    alias: str  # the extra address on A's lo, routed from S
    other_address: str  # B on the A-B link


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    if shutil.which("ip") is None:
        pytest.skip("no iproute2")
    tag = uuid.uuid4().hex[:6]
    a, b, s, net = f"lab{tag}a", f"lab{tag}b", f"lab{tag}s", int(tag[:2], 16)
    names = (a, b, s)
    try:
        for ns in names:
            _ip("netns", "add", ns)
        for (left, right), (ns_l, ns_r), prefix in (
            ((f"a{tag}", f"b{tag}"), (a, b), "10.231"),
            ((f"q{tag}", f"s{tag}"), (a, s), "10.232"),
        ):
            _ip("link", "add", left, "type", "veth", "peer", "name", right)
            _ip("link", "set", left, "netns", ns_l)
            _ip("link", "set", right, "netns", ns_r)
            _ip("-n", ns_l, "addr", "add", f"{prefix}.{net}.1/24", "dev", left)
            _ip("-n", ns_r, "addr", "add", f"{prefix}.{net}.2/24", "dev", right)
            _ip("-n", ns_l, "link", "set", left, "up")
            _ip("-n", ns_r, "link", "set", right, "up")
        for ns in names:
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", a, "addr", "add", f"10.233.{net}.1/32", "dev", "lo")
        _ip("-n", s, "route", "add", f"10.233.{net}.1/32", "via", f"10.232.{net}.1")
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        for ns in names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        pytest.skip(f"cannot make network namespaces here: {exc}")
    try:
        yield Hosts(
            a, b, s, f"10.231.{net}.1", f"10.232.{net}.1", f"10.233.{net}.1", f"10.231.{net}.2"
        )
    finally:
        for ns in names:  # deleting a namespace deletes its ends of the veth pairs
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def in_ns(children: Children, ns: str, home: Path, *argv: str) -> Child:
    """``argv`` run by this interpreter in namespace ``ns``, with ``home`` as XDG_CONFIG_HOME."""
    home.mkdir(exist_ok=True)
    env = ["env", f"XDG_CONFIG_HOME={home}"]
    return children.run(["ip", "netns", "exec", ns, *env, sys.executable, *argv])


def other_host_config(tmp_path: Path, rig: str, hosts: Hosts) -> Path:
    """B's config: its daemons listen on its own interfaces and join A's hub with a copy of
    the rig's credentials (those of the configured rig, which `--rig` keeps; made here, as
    A's first run would)."""
    made = credentials.load("", load_section("bus", BusConfig).rig)
    copy = tmp_path / "b-credentials"
    shutil.copyfile(made.path, copy)
    copy.chmod(0o600)
    path = tmp_path / "b.toml"
    path.write_text(
        f'[bus]\nrig = "{rig}"\nlisten = ["tcp/0.0.0.0:{HUB}"]\n'
        f'connect = ["tcp/{hosts.rig_address}:{HUB}"]\ncredentials = "{copy}"\n'
    )
    return path


def test_a_viewer_on_another_host_watches_and_an_operator_there_switches_and_stops(
    children: Children, hosts: Hosts, tmp_path: Path, credentials_home: Path, rig: str
) -> None:
    b_config = str(other_host_config(tmp_path, rig, hosts))
    b_home = tmp_path / "b"
    run = in_ns(children, hosts.rig, credentials_home, "-m", "lab", "up", "--rig", rig,
                "--mode", "realtime", "--duration", "60", "--no-record",
                "--listen", f"tcp/0.0.0.0:{HUB}", "--json")  # fmt: skip
    viewer = f"tcp/{hosts.rig_address}:{VIEWERS}"
    echo = in_ns(children, hosts.other, b_home, "-m", "lab", "echo", "rig/state", "--rig", rig,
                 "--connect", viewer, "--count", "5", "--follow")  # fmt: skip
    assert echo.expect(f"lab/{rig}/rig/state sample=", STARTUP_S)
    assert echo.proc.wait(timeout=EXIT_S) == 0
    status = in_ns(children, hosts.other, b_home, "-m", "lab", "status", "--rig", rig,
                   "--connect", viewer, "--json")  # fmt: skip
    assert {"device", "controller", "trajectory"} <= set(
        json.loads(status.expect('"alive"', EXIT_S))["alive"]
    )
    hub = f"tcp/{hosts.rig_address}:{HUB}"
    refused = in_ns(children, hosts.other, b_home, "-m", "lab", "switch", "fn", "--rig", rig,
                    "--connect", hub)  # fmt: skip
    assert refused.proc.wait(timeout=EXIT_S) == 1  # no credentials on B's default path
    switch = in_ns(children, hosts.other, b_home, "-m", "lab", "switch", "fn",
                   "--config", b_config)  # fmt: skip
    assert "switched to fn at sample" in switch.expect("switched", EXIT_S)
    stop = in_ns(children, hosts.other, b_home, "-m", "lab", "stop", "--config", b_config)
    assert "the device stopped at sample" in stop.expect("stopped", EXIT_S)
    summary = json.loads(run.expect('"controller"', EXIT_S))
    assert run.proc.wait(timeout=EXIT_S) == 0, summary.get("faults")
    assert summary["loop"]["samples"] < summary["samples"]  # stopped early


def test_across_two_hosts_a_lockstep_run_equals_lab_sim_and_strangers_move_nothing(
    children: Children, hosts: Hosts, tmp_path: Path, credentials_home: Path, rig: str
) -> None:
    b_config = str(other_host_config(tmp_path, rig, hosts))
    record = tmp_path / "run.mcap"
    plan = ["--mode", "lockstep", "--duration", str(DURATION_S), "--controller", "fpid"]
    witness = in_ns(children, hosts.rig, credentials_home, "-c", WITNESS, rig,
                    f"tcp/0.0.0.0:{HUB}")  # fmt: skip
    up = in_ns(children, hosts.rig, credentials_home, "-m", "lab", "up", "--rig", rig,
               "--only", "device", "--listen", f"tcp/0.0.0.0:{HUB}", "--record", str(record),
               "--json", *plan)  # fmt: skip
    stranger = in_ns(children, hosts.stranger, tmp_path / "s", "-c", STRANGER, rig, str(HUB),
                     str(VIEWERS), hosts.stranger_side, hosts.alias)  # fmt: skip
    witness.expect("watching", STARTUP_S)
    stranger.expect("injecting", STARTUP_S)  # linked to the relay, refused by the hub
    daemons = []
    for name in ("controller", "trajectory", "recorder"):
        extra = ["--record", str(record)] if name == "recorder" else []
        daemons.append(in_ns(children, hosts.other, tmp_path / "b", "-m", "lab", "daemon", name,
                             "--config", b_config, *plan, *extra))  # fmt: skip
    assert up.proc.wait(timeout=STARTUP_S + EXIT_S) == 0, up.stderr_tail()
    for daemon in daemons:  # the recorder has closed its file once it exited
        assert daemon.proc.wait(timeout=EXIT_S) == 0, daemon.stderr_tail()
    out = json.loads(up.expect('"controller"', EXIT_S))
    assert stranger.finish(EXIT_S) == 0
    seen = json.loads(stranger.expect('"refused"', EXIT_S))
    assert witness.finish(EXIT_S) == 0
    watched = json.loads(witness.expect('"alive"', EXIT_S))

    assert_equals_lab_sim(record, rig, "fpid", "circle", DURATION_S, out)  # moved nothing
    assert seen["refused"] == [hosts.stranger_side, hosts.alias]  # no link to the hub
    assert all(n > 0 for n in seen["states"].values()), seen  # but it could watch
    assert seen["injected"] > 0
    assert set(watched["alive"]) == set(msgs.DAEMONS) and "stranger" not in watched["events_from"]
    recorded = read_recording(record)
    events = [msgs.decode(msgs.Event, p) for p in recorded.payloads[msgs.key(msgs.Event, rig)]]
    assert {e.daemon for e in events} == {*msgs.DAEMONS, "up"}, {e.daemon for e in events}
