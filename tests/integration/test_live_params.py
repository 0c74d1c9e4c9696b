"""Live parameters: `lab set` during a realtime run takes effect at a recorded sample, a
value out of bounds is refused and changes nothing, a host without the rig's credentials
moves nothing, `lab params save` writes the live values as a config file and `lab params
load` applies one at one sample."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from conftest import Children, OpenBus
from test_up import RUN_TIMEOUT_S, json_out, read_recording, up_argv
from test_viewer import wait_running
from typer.testing import CliRunner

from lab import analysis, config
from lab.bus import BusConfig, credentials
from lab.cli import app
from lab.core import messages as msgs


def operator(hub: BusConfig, *args: str) -> object:
    return CliRunner().invoke(app, [*args, "--rig", hub.rig, "--connect", hub.listen[0]])


def test_set_during_a_realtime_run_takes_effect_at_a_recorded_sample(
    children: Children, hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    path = tmp_path / "run.mcap"
    args = ("--controller", "pid", "--duration", "120", "--mode", "realtime", "--json")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--record", str(path)))
    wait_running(sessions, hub, msgs.DAEMONS, sample=500, up=up)

    refused = operator(hub, "set", "kp_v_per_deg=5000")
    assert refused.exit_code == 2, refused.output
    assert "set refused: pid.kp_v_per_deg = 5000 is outside [-1000, 1000]" in refused.stderr
    other = tmp_path / "other-credentials"  # the rig's user, another password
    other.write_text(f"{credentials.load(hub.credentials, hub.rig).user}:another-password\n")
    other.chmod(0o600)
    stranger = tmp_path / "stranger.toml"  # refused at the handshake
    stranger.write_text(f'[bus]\ncredentials = "{other}"\n')
    unheard = operator(hub, "set", "kp_v_per_deg=9", "--config", str(stranger))
    assert unheard.exit_code == 1 and "no controller of rig" in unheard.stderr, unheard.output
    done = operator(hub, "set", "kp_v_per_deg=3", "ti_s=0.5")
    assert done.exit_code == 0, done.output
    line = done.stdout.strip()
    assert line.startswith("pid at sample ") and "kp_v_per_deg 1.0 -> 3.0, ti_s 1.0 -> 0.5" in line
    at = int(line.split()[3].rstrip(":"))
    live = operator(hub, "params", "--json")
    assert live.exit_code == 0, live.output
    values = json.loads(live.stdout)
    assert values["active"] == "pid" and values["values"]["pid"]["kp_v_per_deg"] == 3.0
    saved = tmp_path / "live.toml"
    wrote = operator(hub, "params", "save", str(saved))
    assert wrote.exit_code == 0, wrote.output
    assert config.load(saved).controllers["pid"]["ti_s"] == 0.5  # --config takes it
    back = tmp_path / "back.toml"
    back.write_text("[controllers.pid]\nkp_v_per_deg = 1.0\nti_s = 1.0\n")
    loaded = operator(hub, "params", "load", str(back))
    assert loaded.exit_code == 0 and "2 values changed" in loaded.stdout, loaded.output
    back_at = int(loaded.stdout.split("at sample ")[1].split(":")[0])
    wait_running(sessions, hub, msgs.DAEMONS, sample=back_at + 1000, up=up)
    assert operator(hub, "stop").exit_code == 0  # the run ends here, recorded
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0, up.stderr_tail()

    recorded = read_recording(path)
    events = [msgs.decode(msgs.Event, p) for p in recorded.payloads[msgs.key(msgs.Event, hub.rig)]]
    changes = [e for e in events if e.kind == msgs.EventKind.PARAMS and "changed" in e.detail]
    assert [e.sample for e in changes] == [at, back_at]  # the refused sets left no trace
    df = analysis.load(path).dropna(subset=["boom_p_v", "boom_err_deg"])
    gain = df["boom_p_v"] / df["boom_err_deg"]  # PID's p term is kp e
    moving = df["boom_err_deg"].abs() > 0.05
    np.testing.assert_allclose(gain[moving & (df["sample"] < at)], 1.0)
    np.testing.assert_allclose(gain[moving & (df["sample"] >= at) & (df["sample"] < back_at)], 3.0)
    np.testing.assert_allclose(gain[moving & (df["sample"] >= back_at)], 1.0)

    loop = json_out(up)["loop"]  # a realtime run keeps its cycle timing
    cycle, samples = loop["cycle"], loop["samples"]
    assert 0 <= cycle["wake_p50_us"] <= cycle["wake_p99_us"] <= cycle["wake_max_us"]
    assert 0 < cycle["period_p50_us"] <= cycle["period_max_us"]
    assert sum(cycle["histograms"]["wake"]) == samples
    assert sum(cycle["histograms"]["period"]) == samples - 1
    info = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert info.exit_code == 0 and json.loads(info.stdout)["loop"]["cycle"] == cycle
