"""Faults of the recording: a recorder killed mid-run and restarted, segments, a full disk;
and malformed payloads on the bus, counted by the daemons that refuse them.

Each `lab up` runs on its own rig and hub port, in its own process group (killed at
teardown). Waits are on bus samples and process exits, never sleeps.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from test_up import RUN_TIMEOUT_S, daemons_of, json_out, running, up_argv, wait_state
from typer.testing import CliRunner

import lab
from lab import analysis
from lab.bus import BusConfig, Flow, Publisher, joiner, viewer_endpoints
from lab.cli import app
from lab.core import messages as msgs
from lab.recording import TruncatedRecordingWarning, is_unfinished
from lab.recording.segments import segment_paths

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from conftest import Children, OpenBus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]


def _recorder_pids(up_pid: int) -> tuple[int, int | None]:
    """(the recorder, its standby or None) among the daemons of `lab up` ``up_pid``."""
    active, spare = None, None
    for children in Path(f"/proc/{up_pid}/task").glob("*/children"):
        for pid in map(int, children.read_text().split()):
            try:
                argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
            except FileNotFoundError:
                continue
            if "daemon" in argv and "recorder" in argv:
                if "--standby" in argv:
                    spare = pid
                else:
                    active = pid
    assert active is not None, "no recorder running"
    return active, spare


def test_a_killed_recorder_restarts_into_the_next_segment_and_load_joins_them(
    children: Children, sessions: OpenBus, hub: BusConfig, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    duration_s = 6.0
    session = sessions(joiner(hub))
    child = children.run(
        up_argv(
            hub.rig,
            hub.listen[0],
            "--mode",
            "realtime",
            "--duration",
            str(duration_s),
            "--record",
            str(path),
            "--restart",
            "recorder",
            "--json",
        )
    )
    seen = wait_state(session, hub.rig, child, 2000, RUN_TIMEOUT_S)
    active, spare = _recorder_pids(child.pid)
    assert spare is not None, "no standby recorder beside the recorder"
    os.kill(active, signal.SIGKILL)
    assert child.proc.wait(timeout=RUN_TIMEOUT_S) == 0, child.stderr_tail()
    out = json_out(child)
    assert out["restarts"] == [{"daemon": "recorder", "exit_code": -signal.SIGKILL}]
    assert out["daemons"]["recorder"] == 0
    parts = segment_paths(path)
    assert [p.name for p in parts] == ["run-000.mcap", "run-001.mcap"], parts
    assert out["segments"] == [str(parts[1])]  # what the second recorder wrote
    assert not any(is_unfinished(p) for p in parts)  # the first recovered by the second
    assert (tmp_path / "run-000.mcap.truncated").exists()
    first, second = (lab.load(p) for p in parts)
    # the first segment ends at the dead recorder's last flush (up to a second before the kill);
    # the standby's ring starts the second no later than that and before the kill
    assert second["sample"].min() <= min(first["sample"].max() + 1, seen.sample)
    joined = lab.load(path)
    samples = len(first) + len(second)
    assert len(joined) == int(duration_s * 1000) + 1 and samples >= len(joined)
    missing = joined["boom_deg"].isna().sum()
    assert missing <= 1000, f"{missing} states missing (at most 1 s)"  # 1 kHz
    assert joined["sample"].is_monotonic_increasing
    assert lab.load([str(tmp_path / "run-*.mcap")]).equals(joined)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 2 MB tmpfs mounted on a folder of its own (root only; skipped elsewhere)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
        capture_output=True,
        text=True,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        with contextlib.suppress(subprocess.CalledProcessError):
            subprocess.run(["umount", "-l", str(disk)], check=True, capture_output=True)


def test_a_full_disk_is_a_fault_naming_it_and_the_file_reads_to_its_last_flush(
    children: Children, sessions: OpenBus, hub: BusConfig, small_disk: Path
) -> None:
    path = small_disk / "run.mcap"
    session = sessions(joiner(hub))
    child = children.run(
        up_argv(
            hub.rig,
            hub.listen[0],
            "--mode",
            "realtime",
            "--duration",
            "120",
            "--compression",
            "none",
            "--record",
            str(path),
            "--json",
        )
    )
    wait_state(session, hub.rig, child, 0, RUN_TIMEOUT_S)
    daemons = daemons_of(child.pid)
    assert child.proc.wait(timeout=RUN_TIMEOUT_S) == 1, child.stderr_tail()
    out = json_out(child)
    full = [f for f in out["faults"] if "No space left on device" in f]
    assert full and str(small_disk) in full[0] and full[0].startswith("recorder: "), out["faults"]
    assert out["daemons"]["recorder"] == 1
    assert {k: v for k, v in out["daemons"].items() if k != "recorder"} == {
        "device": 0,
        "controller": 0,
        "trajectory": 0,
    }
    assert not [d for d in daemons.values() if running(d)]
    assert out["loop"]["samples"] < 120_000  # the run stopped on the fault
    with pytest.warns(TruncatedRecordingWarning):
        df = lab.load(path)
    k = df["sample"].to_numpy()
    assert len(k) > 500 and k[0] == 0 and (k[1:] > k[:-1]).all()  # samples up to a flush


def test_malformed_payloads_are_counted_by_topic_and_publisher_shown_and_recorded(
    children: Children, sessions: OpenBus, hub: BusConfig, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    session = sessions(joiner(hub))
    child = children.run(
        up_argv(
            hub.rig, hub.listen[0], "--mode", "realtime", "--duration", "30", "--record", str(path)
        )
    )
    wait_state(session, hub.rig, child, 500, RUN_TIMEOUT_S)
    me = str(session.info.zid())
    command_key = msgs.loop_key(msgs.Command, hub.rig)  # where the loop listens
    state_key = msgs.loop_key(msgs.RigState, hub.rig)
    lab_status = [sys.executable, "-m", "lab", "status", "--rig", hub.rig, "--json"]

    def seen(shown: dict) -> bool:
        device, controller = shown.get("device", {}), shown.get("controller", {})
        return device.get(command_key, {}).get(me, 0) >= 1 and (
            controller.get(state_key, {}).get(me, 0) >= 1
        )

    shown: dict = {}
    with (
        Publisher(session, command_key, Flow.LOOP, "application/cdr") as commands,
        Publisher(session, state_key, Flow.LOOP, "application/cdr") as states,
    ):
        # a newer state or command may replace junk before the loop takes it, and lab status
        # sees the counts' periodic event only within its window: try again until both show
        while not seen(shown) and child.proc.poll() is None:
            for _ in range(5):
                commands.put(b"\x00\x01junk")
                states.put(b"not a state")
            status = children.run([*lab_status, "--connect", viewer_endpoints(hub)[0]])
            assert status.proc.wait(timeout=60) == 0, status.stderr_tail()
            shown = json.loads(status.expect("{", 10.0))["malformed"]
    assert seen(shown), shown
    stop = CliRunner().invoke(app, ["stop", "--rig", hub.rig, "--connect", hub.listen[0]])
    assert stop.exit_code == 0, stop.output  # the rest of the run adds nothing here
    assert child.proc.wait(timeout=RUN_TIMEOUT_S) == 0, child.stderr_tail()
    recorded = analysis.info(path)["malformed"]
    assert set(recorded["device"]) == {command_key} and recorded["device"][command_key][me] >= 1
    assert set(recorded["controller"]) == {state_key}
