"""A live session reproduced: a lockstep run with `lab set`, `lab switch` and `lab params
load` at the samples they happened to take, re-run by `lab sim --events` (and lab.sim with
``events=``), equals its recording bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from conftest import Children, OpenBus
from test_live_params import operator
from test_up import RUN_TIMEOUT_S, up_argv
from test_viewer import wait_running
from typer.testing import CliRunner

import lab
from lab.bus import BusConfig
from lab.cli import app
from lab.core import messages as msgs

AFTER = 1500  # samples to run between two operations


def _taken_at(stdout: str) -> int:
    """The sample an operator command reports its change was taken at."""
    return int(stdout.split("at sample ")[1].split(":")[0].split()[0])


def test_lab_sim_events_reproduces_a_lockstep_session_bit_for_bit(
    children: Children, hub: BusConfig, sessions: OpenBus, tmp_path: Path
) -> None:
    path = tmp_path / "session.mcap"
    args = ("--controller", "pid", "--duration", "120", "--mode", "lockstep")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--record", str(path)))
    wait_running(sessions, hub, msgs.DAEMONS, sample=AFTER, up=up)
    loaded = tmp_path / "fpid.toml"
    loaded.write_text("[controllers.fpid]\nbeta = 4.0\nalpha = 5.0\n")
    taken = []
    for command in (
        ("set", "kp_v_per_deg=2.5", "td_s=0.01"),
        ("switch", "fpid"),
        ("params", "load", str(loaded)),
        ("switch", "pid"),
    ):
        done = operator(hub, *command)
        assert done.exit_code == 0, done.output
        taken.append(_taken_at(done.stdout) if "at sample " in done.stdout else None)
        wait_running(sessions, hub, msgs.DAEMONS, sample=(taken[-1] or 0) + AFTER, up=up)
    assert operator(hub, "stop").exit_code == 0
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 0

    recorded = lab.load(path).dropna(subset=["boom_duty", "arm_duty"])
    assert len(recorded) > 4 * AFTER
    ran = recorded["controller"].astype(str)
    assert ran[ran != ran.shift()].tolist() == ["pid", "fpid", "pid"]
    replayed = lab.sim("pid", trajectory=path, events=path).frame.iloc[recorded["sample"]]
    for column in replayed.columns:
        if column == "controller":
            pd.testing.assert_series_equal(replayed[column].astype(str), ran)
        elif column in recorded:
            np.testing.assert_array_equal(replayed[column], recorded[column], err_msg=column)

    cli = CliRunner().invoke(
        app, ["sim", "-c", "pid", "-t", str(path), "--events", str(path), "--json"]
    )
    assert cli.exit_code == 0, cli.output
    out = json.loads(cli.stdout)
    assert out["events"] == {"path": str(path), "switches": 2, "sets": 2}
