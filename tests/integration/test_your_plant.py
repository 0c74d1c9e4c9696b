"""A plant written from the README alone, in a file outside the package, through what the lab
does with a rig: lab plants, lab sim, lockstep (equal to lab sim bit for bit), realtime runs
with each of the paper's controllers recorded without truth, lab report, and a plant that
fails mid-run (a fault, the output off, exit 1, the recording complete)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import Children
from test_up import assert_equals_lab_sim, json_out, up_argv
from test_your_controller import ROOT, RUN_S, lab_cli, readme_block
from typer.testing import CliRunner

from lab import analysis
from lab.bus import BusConfig
from lab.cli import app
from lab.core import messages as msgs
from lab.recording import Recording, is_unfinished

DURATION_S = 3.0


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The README's plant, written to a file as its reader would."""
    path = tmp_path_factory.mktemp("mine") / "my_motor.py"
    path.write_text(readme_block("# my_motor.py"))
    return f"{path}:MyMotor"


def test_lab_plants_and_lab_sim_take_it(spec: str) -> None:
    (mine,) = lab_cli("plants", spec)
    assert (mine["name"], mine["simulated"], mine["truth"]) == ("my_motor", True, False)
    assert [p["name"] for p in mine["parameters"]] == ["gain_rad_s", "tau_s"]
    out = lab_cli("sim", "--plant", spec, "-c", "fpid", "--duration", str(DURATION_S))
    assert out["plant"] == "my_motor"
    assert all(m["max_abs_error_deg"] < 1.0 for m in out["metrics"].values()), out["metrics"]


def test_lockstep_equals_lab_sim(
    children: Children, hub: BusConfig, spec: str, tmp_path: Path
) -> None:
    path = tmp_path / "mine.mcap"
    args = ("--plant", spec, "-c", "fn", "--duration", str(DURATION_S), "--mode", "lockstep")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--record", str(path), "--json"))
    assert up.proc.wait(timeout=RUN_S) == 0, up.stderr_tail()
    out = json_out(up)
    assert out["plant"] == "my_motor"
    assert_equals_lab_sim(path, hub.rig, "fn", "circle", DURATION_S, out, plant=spec)


@pytest.mark.parametrize("controller", ["pid", "fpid", "fn"])
def test_a_realtime_run_is_recorded_without_truth_and_reported(
    children: Children, hub: BusConfig, spec: str, tmp_path: Path, controller: str
) -> None:
    path = tmp_path / "mine.mcap"
    args = ("--plant", spec, "-c", controller, "--duration", str(DURATION_S), "--json")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args, "--record", str(path)))
    assert up.proc.wait(timeout=RUN_S) == 0, up.stderr_tail()
    assert json_out(up)["loop"]["samples"] == round(DURATION_S * 1000) + 1
    recording = Recording(path)
    assert msgs.key(msgs.RigTruth, hub.rig) not in recording.channels
    assert msgs.key(msgs.RigState, hub.rig) in recording.channels
    assert json.loads(recording.metadata["run"]["config_json"])["rig"]["plant"] == spec
    assert recording.metadata["run"]["plant"] == "my_motor"
    df = analysis.load(path)
    assert df["boom_deg"].notna().all() and not [c for c in df if "_true_" in c]
    report = tmp_path / "report"
    result = CliRunner().invoke(app, ["report", str(path), "--out", str(report)])
    assert result.exit_code == 0, result.output
    assert not (report / "pressures.png").exists() and (report / "joints.png").exists()


FAILING = '''
import sys
from pathlib import Path

import lab

sys.path.insert(0, str(Path(__file__).parent))  # the README's file, beside this one
from my_motor import MyMotor  # noqa: E402


class Failing(MyMotor):
    """The README's motor, whose drive goes silent after a second."""

    name = "failing"
    simulated = False

    def read(self):
        self.reads = getattr(self, "reads", 0) + 1
        if self.reads > 1000:
            raise lab.PlantFault("drive 2 silent for 3 SYNCs")
        return super().read()

    def off(self):
        with open(self.params["off_file"], "a") as f:
            f.write("off\\n")


Failing.parameters = (*MyMotor.parameters, lab.Parameter("off_file", "", ""))
'''


def test_a_plant_that_fails_mid_run_stops_it_output_off(
    children: Children, hub: BusConfig, spec: str, tmp_path: Path
) -> None:
    folder = Path(spec.rpartition(":")[0]).parent
    (folder / "failing.py").write_text(FAILING)
    off = tmp_path / "off.txt"
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[plants.failing]\noff_file = "{off}"\n')
    path = tmp_path / "failed.mcap"
    args = ("--plant", f"{folder / 'failing.py'}:Failing", "--config", str(cfg), "--json")
    up = children.run(
        up_argv(hub.rig, hub.listen[0], *args, "--duration", "10", "--record", str(path))
    )
    assert up.proc.wait(timeout=RUN_S) == 1, up.stderr_tail()
    out = json_out(up)
    assert out["faults"] == ["device: drive 2 silent for 3 SYNCs"], out["faults"]
    assert off.read_text().splitlines()[0] == "off"  # the output off, at least once
    events = analysis.load_topics(path)[msgs.key(msgs.Event, hub.rig)]
    assert "fault" in set(events["kind"])
    assert not is_unfinished(path)  # closed by the recorder: complete


def test_the_example_dc_motor_runs_realtime(children: Children, hub: BusConfig) -> None:
    spec = f"{ROOT / 'examples' / 'plants' / 'dc_motor.py'}:DcMotor"
    args = ("--plant", spec, "-c", "fn", "--duration", str(DURATION_S), "--no-record", "--json")
    up = children.run(up_argv(hub.rig, hub.listen[0], *args))
    assert up.proc.wait(timeout=RUN_S) == 0, up.stderr_tail()
    out = json_out(up)
    assert out["plant"] == "dc_motor" and out["loop"]["samples"] == round(DURATION_S * 1000) + 1
