"""What keeps the rig safe, with real processes: the watchdog after a killed controller, the
soft limits against a wrong-signed gain, and `lab estop`.

Every figure is read from the run's recording (samples, stamps, events), never from the
wall clock of the test. Each `lab up` runs on its own rig and hub port, in its own process
group (killed at teardown).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from test_up import (
    RUN_TIMEOUT_S,
    STOP_TIMEOUT_S,
    LiveRun,
    daemons_of,
    json_out,
    read_recording,
    running,
    started_run,
    up_argv,
    wait_state,
)
from typer.testing import CliRunner

from lab import config
from lab.bus import BusConfig, Fifo, joiner
from lab.cli import app
from lab.core import JOINTS, rig
from lab.core import messages as msgs
from lab.core.loop import simulate
from lab.outcome import ESTOP_EXIT
from lab.recording import is_unfinished
from lab.runplan import plan

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from conftest import Children, OpenBus

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[2]
DEG = np.pi / 180
COAST = 1.5 * DEG  # how far a joint runs on past a soft limit once its duty is zeroed, at most


def recorded(path: Path, rig_name: str, cls: type[msgs.Message]) -> np.ndarray:
    """Every recorded message of ``cls``, decoded, in sample order."""
    table = msgs.decode_many(cls, read_recording(path).payloads[msgs.key(cls, rig_name)])
    return table[np.argsort(table["sample"], kind="stable")]


def events(path: Path, rig_name: str) -> list[msgs.Event]:
    payloads = read_recording(path).payloads[msgs.key(msgs.Event, rig_name)]
    return [msgs.decode(msgs.Event, p) for p in payloads]


def test_a_killed_controller_elsewhere_leaves_both_joints_at_0_v_and_fails_the_run(
    children: Children, sessions: OpenBus, hub: BusConfig, tmp_path: Path
) -> None:
    """The controller runs beside `lab up --only ...` (as on another host) and is SIGKILLed
    mid-run: the device's watchdog zeroes the rig, and `lab up`, which sees its liveliness
    token go without a last event, fails the run naming it, with the recording finished."""
    path = tmp_path / "run.mcap"
    options = ("--mode", "realtime", "--duration", "60")
    here = ("--only", "device,trajectory,recorder", "--record", str(path), "--json")
    session = sessions(joiner(hub))
    up = children.run(up_argv(hub.rig, hub.listen[0], *options, *here))
    daemon = (sys.executable, "-m", "lab", "daemon", "controller")
    controller = children.run([*daemon, "--rig", hub.rig, "--listen", hub.listen[0], *options])
    sent = Fifo(session, msgs.loop_key(msgs.Command, hub.rig))  # every command, as it is put
    seen = wait_state(session, hub.rig, up, 300, RUN_TIMEOUT_S)
    run = LiveRun(up, seen, daemons_of(up.pid), Fifo(session, msgs.key(msgs.Event, hub.rig)))
    controller.kill()
    assert up.proc.wait(timeout=STOP_TIMEOUT_S) == 1
    out = json_out(up)
    assert [f for f in out["faults"] if f.startswith("controller is gone")], out["faults"]
    assert out["loop"]["samples"] < 60001  # stopped, not run to the end
    assert not [d for d in run.daemons.values() if running(d)]
    assert not is_unfinished(path)

    cfg = config.load()
    silent = round(cfg.run.watchdog_ms * 1e-3 / cfg.run.sample_time_s)  # 20 samples of 1 ms
    put = [r.seq for r in iter(lambda: sent.get(0), None)]  # its commands, then the kill
    last = max(put)
    # the recording lacks at most the block the killed controller had not put yet: at most
    # `block` commands (which span more samples where a loaded controller missed some)
    recorded_last = int(recorded(path, hub.rig, msgs.Command)["sample"].max())
    assert sum(seq > recorded_last for seq in put) <= cfg.run.block, (recorded_last, last)
    truth = recorded(path, hub.rig, msgs.RigTruth)
    after = truth[truth["sample"] >= last + silent + 2]
    assert len(after) > 100, f"the run stopped at {truth['sample'].max()}, {last} the last command"
    np.testing.assert_array_equal(after["voltage"], 0.0)  # exactly 0 V on both joints
    assert np.any(truth[truth["sample"] <= last]["voltage"] != 0.0)  # it was moving before
    kinds = (msgs.EventKind.WATCHDOG, msgs.EventKind.WATCHDOG_CLEARED)
    watchdog = [e for e in events(path, hub.rig) if e.daemon == "device" and e.kind in kinds]
    tripped = max(watchdog, key=lambda e: e.sample)  # the last change: tripped, for good
    # 20 ms of silence by the device's clock, counted from the last command's arrival, which
    # a loaded machine may delay by a sample or two: the same slack as above.
    assert tripped.kind == msgs.EventKind.WATCHDOG and tripped.sample <= last + silent + 2
    assert tripped.detail["silent_ms"] >= cfg.run.watchdog_ms
    held = truth[truth["sample"] > tripped.sample]  # truth k: the voltage held over step k - 1
    np.testing.assert_array_equal(held["voltage"], 0.0)  # 0 V from the trip's sample on


def test_an_estop_gives_0_v_within_one_sample_and_ends_the_run_with_its_exit_code(
    children: Children, sessions: OpenBus, hub: BusConfig, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    run = started_run(children, sessions, hub, "realtime", path, "--json", at_least=300)
    # In process: a fresh `lab` process can take seconds to start on a loaded 2-core box.
    estop = CliRunner().invoke(app, ["estop", "--rig", hub.rig, "--connect", hub.listen[0]])
    assert estop.exit_code == 0, estop.output
    assert estop.stdout.startswith("e-stop: both joints at 0 V from sample "), estop.stdout
    k = int(estop.stdout.split()[-1])
    assert run.child.proc.wait(timeout=STOP_TIMEOUT_S) == ESTOP_EXIT
    out = json_out(run.child)
    assert out["estop"] == {"sample": k, "by": "estop"} and "faults" not in out
    assert out["daemons"] == dict.fromkeys(msgs.DAEMONS, 0)
    assert not [d for d in run.daemons.values() if running(d)]
    assert not is_unfinished(path)

    logged = sorted(events(path, hub.rig), key=lambda e: msgs.stamp_to_ns(e.stamp))
    assert [(e.daemon, e.kind) for e in logged if "estop" in e.kind] == [  # request, reply
        ("estop", msgs.EventKind.ESTOP),
        ("device", msgs.EventKind.ESTOPPED),
    ]
    estopped = next(e for e in logged if e.kind == msgs.EventKind.ESTOPPED)
    assert estopped.sample == k
    truth = recorded(path, hub.rig, msgs.RigTruth)
    states = recorded(path, hub.rig, msgs.RigState)
    np.testing.assert_array_equal(states["sample"], np.arange(len(states)))
    # truth k + 1 holds the voltage over sample k, the first published after the estopped event
    stamp = msgs.stamp_to_ns(estopped.stamp)
    stamps = states["stamp"].astype([("sec", np.int64), ("nanosec", np.int64)])
    published = stamps["sec"] * 1_000_000_000 + stamps["nanosec"]
    assert np.flatnonzero(published > stamp)[0] == k + 1  # within one sample of the event
    assert k + 1 in truth["sample"]
    np.testing.assert_array_equal(truth[truth["sample"] > k]["voltage"], 0.0)


def test_a_wrong_signed_gain_stops_at_the_soft_limits_and_lockstep_still_equals_lab_sim(
    children: Children, hub: BusConfig, tmp_path: Path
) -> None:
    """From the margin below the upper soft limits, a reference moving away: the reversed PID
    drives both joints up, into their limits, where the device holds them."""
    reference = tmp_path / "away.csv"
    reference.write_text("t,boom_deg,arm_deg\n0,72,82\n2,70,80\n")
    gain = ROOT / "configs" / "reversed_gain.toml"
    path = tmp_path / "run.mcap"
    args = ("--controller", "pid", "--trajectory", str(reference), "--config", str(gain))
    up = children.run(
        up_argv(
            hub.rig, hub.listen[0], *args, "--mode", "lockstep", "--record", str(path), "--json"
        )
    )
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()
    assert "faults" not in json_out(up)

    p = plan("pid", str(reference), None, None, gain)
    bounds, stops = rig.soft_bounds(p.config.rig), np.array(rig.joint_limits(p.config.rig))
    limits = [e for e in events(path, hub.rig) if e.kind == msgs.EventKind.LIMIT]
    assert [e.detail["joint"] for e in limits] == ["arm", "boom"], limits  # once each
    for e in limits:
        j = JOINTS.index(e.detail["joint"])
        assert e.detail["limit_rad"] == bounds[j, 1] <= e.detail["angle_rad"]
        assert e.detail["duty"] > 0  # asked: further up
    truth = recorded(path, hub.rig, msgs.RigTruth)
    angle = truth["angle"]
    assert np.all(angle < stops[:, 1] - 0.5 * DEG)  # never on an end stop
    assert np.all(angle[-1] >= bounds[:, 1]) and np.all(angle.max(axis=0) <= bounds[:, 1] + COAST)
    np.testing.assert_array_equal(truth["voltage"][-1], 0.0)

    sim = simulate(p.config.rig, p.controllers["pid"].make(), p.reference, p.dt)
    state = recorded(path, hub.rig, msgs.RigState)
    command = recorded(path, hub.rig, msgs.Command)
    np.testing.assert_array_equal(state["counts"], sim.counts)
    np.testing.assert_array_equal(command["duty"], sim.duty)
    np.testing.assert_array_equal(truth["voltage"], sim.truth[:, 14:16])  # limits applied alike
