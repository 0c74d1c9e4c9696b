"""The canopen plant against drives emulated with the same stack (`lab emulate canopen`), on
python-can's udp_multicast bus with a hop limit of 0 (each test its own multicast group: no
datagram leaves this host, none reaches another test): the protocol as the EDS says it, a run
through the drives, the e-stop and a killed controller putting a zero duty in the drives'
RPDOs, and a killed emulator failing the run with the recording complete."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import socket
import struct
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
import pytest
from conftest import Child, Children, OpenBus
from test_up import RUN_TIMEOUT_S, STOP_TIMEOUT_S, daemons_of, json_out, up_argv, wait_state
from typer.testing import CliRunner

from lab import analysis
from lab.bus import BusConfig, joiner
from lab.cli import app
from lab.core import messages as msgs
from lab.fieldbus import drives
from lab.outcome import ESTOP_EXIT
from lab.recording import is_unfinished

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[2]
EMULATOR_S = 60.0  # a bound on the emulator's start, on a loaded machine
SILENT_SYNCS = 200  # a loaded 2-core machine may hold the emulator back for tens of ms
NODES = (1, 2)
SETTLE_S = 10.0  # a bound on the last frames' way from the master to the sniffer
SNIFFER_BUFFER = 4 << 20  # bytes of the sniffer socket's receive buffer (capped by rmem_max)


@dataclass
class Sniffer:
    """Every frame on the test's bus, as python-can receives it (its own socket)."""

    bus: can.BusABC
    frames: list[can.Message] = field(default_factory=list)
    came: threading.Condition = field(default_factory=threading.Condition)

    def on_message(self, msg: can.Message) -> None:
        with self.came:
            self.frames.append(msg)
            self.came.notify_all()

    def of(self, can_id: int) -> list[bytes]:
        """The data of every frame of ``can_id`` so far, once the master's last frames came
        (each node's NMT stop, which it sends when the device cleans up) or SETTLE_S passed:
        the frames of a run that just ended may still be on their way to this sniffer."""
        with self.came:
            self.came.wait_for(self._stopped, SETTLE_S)
            return [bytes(m.data) for m in self.frames if m.arbitration_id == can_id]

    def _stopped(self) -> bool:
        nmt = (m.data for m in self.frames if m.arbitration_id == 0)  # master -> node
        return set(NODES) <= {d[1] for d in nmt if d[0] == drives.NMT_STOP}


@dataclass(frozen=True)
class Bench:
    """The emulated drives on a bus of their own: the config naming it, the emulator, and a
    sniffer on the same group."""

    config: Path
    emulator: Child
    sniffer: Sniffer


@contextlib.contextmanager
def emulated(children: Children, config: Path, *args: str) -> Iterator[Bench]:
    """`lab emulate canopen` (with ``args``) on a multicast group of its own, written into
    ``config`` (with ``SILENT_SYNCS``), and a sniffer on it."""
    group = f"239.{random.randrange(1, 255)}.{random.randrange(255)}.{random.randrange(1, 255)}"
    table = f'[plants.canopen]\nchannel = "{group}"\nsilent_syncs = {SILENT_SYNCS}\n'
    config.write_text(config.read_text() + "\n" + table if config.exists() else table)
    bus = can.Bus(interface=drives.UDP_MULTICAST, channel=group, hop_limit=0)
    ttl = bus._multicast._socket.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL)
    assert ttl == 0  # how nothing leaves this host: no router forwards a datagram of TTL 0
    # room for the frames of a second or so while this process's sniffer thread waits for
    # the GIL or a CPU (the default 208 KiB holds some 50 ms of the bus): fewer drops
    bus._multicast._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SNIFFER_BUFFER)
    sniffer = Sniffer(bus)
    notifier = can.Notifier(bus, [sniffer.on_message])
    emulator = children.run(
        [sys.executable, "-m", "lab", "emulate", "canopen", "--config", str(config), *args]
    )
    emulator.expect("lab emulate canopen:", EMULATOR_S)
    try:
        yield Bench(config, emulator, sniffer)
    finally:
        notifier.stop()
        bus.shutdown()


@pytest.fixture
def bench(children: Children, tmp_path: Path) -> Iterator[Bench]:
    with emulated(children, tmp_path / "canopen.toml") as drives_on_a_bus:
        yield drives_on_a_bus


def _up(children: Children, hub: BusConfig, bench: Bench, *args: str) -> Child:
    argv = ("--plant", "canopen", "--config", str(bench.config), "-c", "fpid", *args, "--json")
    return children.run(up_argv(hub.rig, hub.listen[0], *argv))


def test_the_bus_carries_sync_pdos_and_heartbeats_as_the_eds_says(
    children: Children, hub: BusConfig, bench: Bench, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    up = _up(children, hub, bench, "--duration", "2", "--record", str(path))
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
    samples = json_out(up)["loop"]["samples"]
    sniffed = bench.sniffer
    syncs = sniffed.of(drives.load_od("", NODES[0])[0x1005].default & 0x7FF)
    seen = 0.9 * samples  # a sniffer in Python on a loaded machine may miss a datagram
    assert len(syncs) >= seen and set(syncs) == {b""}  # one SYNC a sample, no data
    for node in NODES:
        od = canopen.import_od(str(drives.DEFAULT_EDS), node)
        tpdo, rpdo = od[0x1800][1].default, od[0x1400][1].default  # COB-IDs, the EDS's
        assert (tpdo, rpdo) == (0x180 + node, 0x200 + node)
        counts = sniffed.of(tpdo)
        assert len(counts) >= seen and {len(c) for c in counts} == {4}  # INTEGER32
        duties = [struct.unpack("<h", d)[0] for d in sniffed.of(rpdo)]  # INTEGER16
        assert len(duties) >= seen and max(map(abs, duties)) <= drives.DUTY_FULL
        assert duties[-1] == 0  # deactivated: a zero duty
        states = [d[0] & 0x7F for d in sniffed.of(0x700 + node)]  # heartbeats
        assert states[0] == 0 and {127, 5} <= set(states)  # boot-up, pre-op, operational
        commands = [(d[0], d[1]) for d in sniffed.of(0)]  # NMT, master -> node
        reset, start, pre_op, stop = 0x82, 0x01, 0x80, 0x02
        assert [c for c, n in commands if n == node] == [reset, start, pre_op, stop]
    df = analysis.load(path)
    assert len(df) == samples and df["boom_deg"].notna().all()
    assert not [c for c in df if "_true_" in c]  # a real rig has no truth


def _trailing_zeros(sniffer: Sniffer, node: int) -> int:
    """How many of the node's last RPDO duties are 0."""
    duties = [struct.unpack("<h", d)[0] for d in sniffer.of(0x200 + node)]
    return len(duties) - max((i + 1 for i, d in enumerate(duties) if d != 0), default=0)


def test_a_killed_controller_puts_a_zero_duty_in_the_drives(
    children: Children, sessions: OpenBus, hub: BusConfig, bench: Bench, tmp_path: Path
) -> None:
    """The device's watchdog zeroes the duty 20 ms after the last command: every RPDO from
    its trip to the end of the run carries 0 (read from the bus)."""
    path = tmp_path / "run.mcap"
    up = _up(children, hub, bench, "--duration", "30", "--record", str(path))
    wait_state(sessions(joiner(hub)), hub.rig, up, 500, RUN_TIMEOUT_S)
    os.kill(daemons_of(up.pid)["controller"].pid, signal.SIGKILL)
    assert up.proc.wait(timeout=STOP_TIMEOUT_S) == 1  # a dead controller fails the run
    events = analysis.load_topics(path)[msgs.key(msgs.Event, hub.rig)]
    tripped = events.loc[events["kind"] == "watchdog", "sample"].max()  # the last trip
    assert not (events.loc[events["kind"] == "watchdog_cleared", "sample"] > tripped).any()
    (last,) = events.loc[(events["kind"] == "finished") & (events["daemon"] == "device"), "sample"]
    for node in NODES:  # the samples from the trip on, and the deactivation's
        assert _trailing_zeros(bench.sniffer, node) >= last - tripped, (node, tripped, last)


def test_an_estop_puts_a_zero_duty_in_the_drives(
    children: Children, sessions: OpenBus, hub: BusConfig, bench: Bench
) -> None:
    up = _up(children, hub, bench, "--duration", "30", "--no-record")
    wait_state(sessions(joiner(hub)), hub.rig, up, 500, RUN_TIMEOUT_S)
    estop = CliRunner().invoke(app, ["estop", "--rig", hub.rig, "--connect", hub.listen[0]])
    assert estop.exit_code == 0, estop.output
    k = int(estop.stdout.split()[-1])
    assert up.proc.wait(timeout=STOP_TIMEOUT_S) == ESTOP_EXIT
    out = json_out(up)
    assert out["estop"]["sample"] == k
    for node in NODES:  # from the e-stop's sample to the end of the run, then deactivated
        assert _trailing_zeros(bench.sniffer, node) >= out["loop"]["samples"] - k


def test_a_killed_emulator_is_a_fault_within_its_syncs_and_the_recording_is_complete(
    children: Children, sessions: OpenBus, hub: BusConfig, bench: Bench, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    up = _up(children, hub, bench, "--duration", "30", "--record", str(path))
    seen = wait_state(sessions(joiner(hub)), hub.rig, up, 500, RUN_TIMEOUT_S)
    bench.emulator.kill()
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 1, up.stderr_tail()
    out = json_out(up)
    silent = f"silent for {SILENT_SYNCS} SYNCs"  # the boom drive or the arm drive
    assert out["faults"][0].startswith("device: ") and silent in out["faults"][0], out["faults"]
    assert out["loop"]["samples"] > seen.sample
    assert not is_unfinished(path)
    events = analysis.load_topics(path)[msgs.key(msgs.Event, hub.rig)]
    assert "fault" in set(events["kind"])


def test_the_soft_limits_put_a_zero_duty_in_the_drive_the_controller_pushes(
    children: Children, hub: BusConfig, tmp_path: Path
) -> None:
    """A reversed PID gain from just below the upper soft limits ([rig.limits]: the canopen
    plant's own, in degrees): the device holds each joint there, with a zero duty in its
    drive's RPDO while the recorded command still pushes up."""
    reference = tmp_path / "away.csv"
    reference.write_text("t,boom_deg,arm_deg\n0,72,82\n2,70,80\n")
    config = tmp_path / "gain.toml"
    config.write_text((ROOT / "configs" / "reversed_gain.toml").read_text())
    with emulated(children, config, "-t", str(reference)) as on_bus:
        path = tmp_path / "run.mcap"
        argv = ("--plant", "canopen", "--config", str(config), "-c", "pid", "-t", str(reference))
        up = children.run(up_argv(hub.rig, hub.listen[0], *argv, "--record", str(path)))
        assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
        df = analysis.load(path)
        events = analysis.load_topics(path)[msgs.key(msgs.Event, hub.rig)]
        limited = events.loc[events["kind"] == "limit"]
        assert len(limited) >= 2, limited  # each joint, at least once
        for j, node in zip(("boom", "arm"), NODES):
            # realtime: commands may miss, many on a loaded host; those that came push up
            pushed = df[f"{j}_duty"].iloc[-100:].dropna()
            assert len(pushed) and (pushed > 0).all()
            assert _trailing_zeros(on_bus.sniffer, node) >= 100  # the drive holds 0
