"""A controller written from the README alone, in a file outside the package, through
everything the lab does: lab controllers, lab sim, lockstep (equal to lab sim bit for bit,
its telemetry recorded by term name), realtime with lab switch both ways, lab tune,
lab compare and lab report."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import Children, OpenBus
from test_up import assert_equals_lab_sim, json_out, up_argv
from test_viewer import wait_running
from typer.testing import CliRunner

from lab import analysis
from lab.bus import BusConfig
from lab.cli import app
from lab.core import messages as msgs
from lab.core.loop import simulate
from lab.recording import Recording
from lab.runplan import plan

ROOT = Path(__file__).resolve().parents[2]
RUN_S = 240.0  # a bound on a lockstep run's wall time, for a loaded machine
DURATION_S = 3.0


def readme_block(first_line: str) -> str:
    """The README's fenced code block that starts with ``first_line``."""
    blocks = re.findall(r"```\w*\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    found = [b for b in blocks if b.startswith(first_line + "\n")]
    assert len(found) == 1, f"README: {len(found)} blocks start with {first_line!r}"
    return found[0]


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The README's controller, written to a file as its reader would."""
    path = tmp_path_factory.mktemp("mine") / "my_pi.py"
    path.write_text(readme_block("# my_pi.py"))
    return f"{path}:MyPi"


def lab_cli(*args: str) -> dict:
    result = CliRunner().invoke(app, [*args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_lab_controllers_and_lab_sim_take_it(spec: str) -> None:
    (mine,) = lab_cli("controllers", spec)
    assert mine["name"] == "my_pi" and mine["kernel"] is False
    assert [p["name"] for p in mine["parameters"]] == ["kp_per_deg", "ki_per_deg_s"]
    assert [t["name"] for t in mine["telemetry"]] == ["p", "i"]
    out = lab_cli("sim", "-c", spec, "--duration", str(DURATION_S))
    assert out["controller"] == "my_pi"
    assert all(m["max_abs_error_deg"] < 1.0 for m in out["metrics"].values()), out["metrics"]


def test_lockstep_equals_lab_sim_and_records_its_telemetry_by_name(
    children: Children, hub: BusConfig, spec: str, tmp_path: Path
) -> None:
    path = tmp_path / "mine.mcap"
    args = ("--controller", spec, "--duration", str(DURATION_S), "--mode", "lockstep")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--record", str(path), "--json"))
    assert up.proc.wait(timeout=RUN_S) == 0, up.stderr_tail()
    out = json_out(up)
    assert_equals_lab_sim(path, hub.rig, spec, "circle", DURATION_S, out)

    p = plan(spec, "circle", None, DURATION_S)
    sim = simulate(p.config.rig, p.controller.make(), p.reference, p.dt)
    df = analysis.load(path)
    np.testing.assert_array_equal(df["boom_p"], sim.telemetry[0].values[:, 0, 0])
    np.testing.assert_array_equal(df["arm_i"], sim.telemetry[0].values[:, 1, 1])
    assert (df["controller"] == "my_pi").all()
    topic = msgs.rig_key(hub.rig, msgs.TELEMETRY + "my_pi")
    channel = Recording(path).channels[topic]
    assert channel.schema_name == "lab_msgs/msg/TelemetryMyPi"  # Foxglove decodes by it
    telemetry = analysis.load_topics(path)[topic]
    assert {"error_boom_rad", "p_boom", "i_arm"} <= set(telemetry.columns)

    report = tmp_path / "report"
    result = CliRunner().invoke(app, ["report", str(path), "--out", str(report)])
    assert result.exit_code == 0, result.output
    assert "my_pi" in (report / "report.md").read_text()


def test_a_realtime_run_switches_away_from_it_and_back(
    children: Children, hub: BusConfig, sessions: OpenBus, spec: str, tmp_path: Path
) -> None:
    path = tmp_path / "switched.mcap"
    args = ("--controller", spec, "--duration", "12", "--mode", "realtime", "--json")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--record", str(path)))
    wait_running(sessions, hub, msgs.DAEMONS, sample=500, up=up)
    for name in ("fpid", "my_pi"):
        argv = ["switch", name, "--rig", hub.rig, "--connect", hub.listen[0]]
        switched = CliRunner().invoke(app, argv)
        assert switched.exit_code == 0 and f"switched to {name} at sample" in switched.stdout
        wait_running(
            sessions, hub, msgs.DAEMONS, sample=int(switched.stdout.split()[-1]) + 500, up=up
        )
    assert up.proc.wait(timeout=RUN_S) == 0, up.stderr_tail()
    df = analysis.load(path)
    runs = df["controller"].dropna().astype(str)  # realtime: a telemetry may be dropped
    changes = runs[runs != runs.shift()].tolist()
    assert changes == ["my_pi", "fpid", "my_pi"], changes
    assert df["boom_p"].notna().sum() > 0 and df["boom_p_v"].notna().sum() > 0  # both terms


def test_lab_tune_and_lab_compare_take_it(spec: str, tmp_path: Path) -> None:
    tuned = tmp_path / "tuned.toml"
    base = ["-c", spec, "--model", "reduced", "--evaluations", "8", "--workers", "2"]
    result = CliRunner().invoke(app, ["tune", *base, "--out", str(tuned), "--json"])
    assert result.exit_code in (0, 1), result.output  # 1: none better (then no file)
    summary = json.loads(result.stdout)
    assert set(summary["tuned"]) == {"kp_per_deg", "ki_per_deg_s"}
    for name, value in summary["tuned"].items():
        low, high = {"kp_per_deg": (0.02, 2.0), "ki_per_deg_s": (0.01, 5.0)}[name]
        assert low <= value <= high
    out = tmp_path / "compare"
    argv = ["compare", "-c", spec, "--duration", "2", "--out", str(out)]
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 0, result.output
    heads = next(
        line for line in (out / "compare.md").read_text().splitlines() if "| joint" in line
    )
    assert "| my_pi |" in heads and "| FN |" in heads, heads


def test_its_tuned_set_runs_where_it_was_tuned(spec: str, tmp_path: Path) -> None:
    """A file's controller is known by its table once --controller names the file."""
    cfg = tmp_path / "mine.toml"
    cfg.write_text("[controllers.my_pi]\nkp_per_deg = 0.2\n")
    out = lab_cli("sim", "-c", spec, "--duration", "1", "--config", str(cfg))
    again = lab_cli("sim", "-c", spec, "--duration", "1")
    assert out["metrics"] != again["metrics"]  # the run took the table
