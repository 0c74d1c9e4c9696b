"""The plant API: where plants come from (the built-in excavator, files), `lab plants`, the
[plants.<name>] tables, what a plant that is not simulated or has no truth changes, and the
example plant under examples/plants run by the paper's controllers."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import lab
from lab import runplan
from lab.analysis.frames import frame_from_sim
from lab.cli import app
from lab.core.excavator import Excavator
from lab.core.limits import hold
from lab.core.loop import simulate
from lab.core.units import DEG_PER_RAD
from lab.errors import ConfigError
from lab.plugins import PLANTS, PluginError, available, resolve

runner = CliRunner()
DC_MOTOR = Path(__file__).resolve().parents[2] / "examples" / "plants" / "dc_motor.py"
DC_SPEC = f"{DC_MOTOR}:DcMotor"

BENCH = '''
import numpy as np
import lab


class Bench(lab.Plant):
    """A rig on the wall clock: a joint that holds still, read by its encoder."""

    name = "bench"
    parameters = (lab.Parameter("port", "", "can0"), lab.Parameter("node", "", 3, (1, 127)))

    def configure(self, q0, dt):
        self.reads = 0

    def read(self):
        self.reads += 1
        if self.reads > FAIL_AFTER:
            raise OSError("drive 3 is silent")
        return np.zeros(2, dtype=np.int64), np.zeros(2)

    def write(self, duty, dt):
        pass

    def off(self):
        pass


FAIL_AFTER = 10**9
'''


def _file(tmp_path: Path, text: str = BENCH) -> str:
    path = tmp_path / "bench.py"
    path.write_text(text)
    return f"{path}:Bench"


def _one_line(result: object) -> str:
    lines = result.stderr.strip().splitlines()  # type: ignore[attr-defined]
    assert len(lines) == 1, lines
    return lines[0]


def test_lab_plants_lists_the_excavator_and_a_file_plant() -> None:
    assert available(PLANTS)["excavator"].cls is Excavator
    result = runner.invoke(app, ["plants", "--json"])
    assert result.exit_code == 0, result.output
    (excavator,) = [p for p in json.loads(result.stdout) if p["name"] == "excavator"]
    assert excavator["simulated"] and excavator["truth"]
    assert excavator["origin"].startswith("built-in")
    result = runner.invoke(app, ["plants", DC_SPEC, "--json"])
    assert result.exit_code == 0, result.output
    (dc,) = json.loads(result.stdout)
    assert (dc["name"], dc["simulated"], dc["truth"]) == ("dc_motor", True, False)
    substeps = next(p for p in dc["parameters"] if p["name"] == "substeps")
    assert (substeps["default"], substeps["bounds"]) == (4, [1, 1000])


def test_the_excavators_read_and_write_give_lab_sims_samples_bit_for_bit() -> None:
    """What the device does a sample (read, step, hold, write) equals the jitted loop."""
    p = runplan.plan("fpid", "circle", duration_s=1.0)
    batch = simulate(p.make_plant(), p.controller.make(), p.reference, p.dt)
    plant, c = p.make_plant(), p.controller.make()
    plant.configure(tuple(p.reference.angle[0]), p.dt)
    plant.activate()
    applied, bounds = np.zeros(2), plant.limits()
    for k in range(len(p.reference)):
        counts, angles = plant.read()
        np.testing.assert_array_equal(counts, batch.counts[k])
        np.testing.assert_array_equal(plant.truth(), batch.truth[k])
        duty = c.step(angles * DEG_PER_RAD, p.reference.angle[k] * DEG_PER_RAD, p.dt)
        np.testing.assert_array_equal(duty, batch.duty[k])
        hold(angles, duty, bounds, applied)
        plant.write(applied, p.dt)


@pytest.mark.parametrize("controller", ["pid", "fpid", "fn"])
def test_the_example_plant_is_tracked_by_each_paper_controller(controller: str) -> None:
    sim = lab.sim(controller, "circle", duration=10.0, plant=DC_SPEC)
    assert sim.metrics["max_abs_error_deg"].max() < 1.5
    assert "boom_true_deg" not in sim.frame and "boom_deg" in sim.frame  # no truth: no columns
    assert sim.result.truth is None


def test_a_plant_without_truth_gives_a_frame_without_its_columns() -> None:
    p = runplan.plan("pid", "steps", duration_s=0.5, plant=DC_SPEC)
    result = simulate(p.make_plant(), p.controller.make(), p.reference, p.dt)
    df = frame_from_sim(result, (0.61, 0.47))
    assert not [c for c in df if "pressure" in c or "_true_" in c]
    assert len(df) == len(p.reference) and df["boom_err_deg"].notna().all()


def test_plants_tables_are_checked_against_the_declarations(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[plants.dc_motor]\nsubsteps = 2.5\n")
    with pytest.raises(ConfigError, match=r"plants\.dc_motor\.substeps: expected an integer"):
        runplan.plan("pid", "steps", config_path=cfg, plant=DC_SPEC)
    cfg.write_text("[plants.nosuch]\nk = 1\n")
    result = runner.invoke(app, ["sim", "--config", str(cfg), "--duration", "0.1"])
    assert result.exit_code == 2
    assert "plants.nosuch: no plant named 'nosuch'" in _one_line(result)
    cfg.write_text(f'[rig]\nplant = "{DC_SPEC}"\n\n[plants.dc_motor]\ninertia_kg_m2 = 2.0\n')
    p = runplan.plan("pid", "steps", config_path=cfg)
    assert p.plant.name == "dc_motor" and p.plant.values["inertia_kg_m2"] == 2.0


def test_a_plant_on_the_wall_clock_is_refused_by_lab_sim_and_lockstep(tmp_path: Path) -> None:
    spec = _file(tmp_path)
    p = runplan.plan("pid", "steps", duration_s=0.1, plant=spec)
    assert p.plant.values == {"port": "can0", "node": 3}
    for argv in (["sim"], ["up", "--mode", "lockstep", "--no-record"]):
        result = runner.invoke(app, [*argv, "--plant", spec, "--duration", "0.1"])
        assert result.exit_code == 2, result.output
        assert "needs a simulated plant" in _one_line(result)
    with pytest.raises(ConfigError, match=r"lab\.sim needs a simulated plant"):
        lab.sim("pid", plant=spec)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("    def write", "    def wrote"), "does not define write()"),
        (('"bench"', '"Bench"'), "is not lowercase"),
        (("(1, 127)", "(4, 127)"), "node = 3 is outside [4, 127]"),
        (("lab.Plant", "object"), "is not a subclass of lab.Plant"),
    ],
)
def test_a_bad_plant_is_one_line_and_exit_2(
    tmp_path: Path, change: tuple[str, str], message: str
) -> None:
    spec = _file(tmp_path, BENCH.replace(*change))
    with pytest.raises(PluginError, match=re.escape(message)):
        resolve(spec, PLANTS)
    result = runner.invoke(app, ["sim", "--plant", spec, "--duration", "0.1"])
    assert result.exit_code == 2, result.output
    assert message in _one_line(result)


def test_a_plant_that_fails_is_one_line_naming_it(tmp_path: Path) -> None:
    text = BENCH.replace("FAIL_AFTER = 10**9", "FAIL_AFTER = 5").replace(
        "    name = ", "    simulated = True\n    name = "
    )
    result = runner.invoke(app, ["sim", "--plant", _file(tmp_path, text), "--duration", "0.1"])
    assert result.exit_code == 1, result.output
    assert _one_line(result) == "lab: plant bench: OSError: drive 3 is silent"


def test_parameters_may_be_integers_and_free_strings() -> None:
    node = lab.Parameter("node", "", 3, (1, 127))
    assert node.kind is int and node.check(5) == 5
    for bad in (2.5, True, 200):
        with pytest.raises(ValueError, match="node"):
            node.check(bad)
    port = lab.Parameter("port", "", "can0")
    assert port.kind is str and port.check("vcan1") == "vcan1"
    with pytest.raises(ValueError, match="expected a string"):
        port.check(3)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ('eds = "/no/such/drive.eds"', "plants.canopen.eds: file not found: /no/such/drive.eds"),
        ("boom_node = 0", "plants.canopen.boom_node = 0 is outside [1, 127]"),
        ("arm_node = 1", "plants.canopen.arm_node: the boom drive's node id too (1)"),
    ],
)
def test_the_canopen_plants_table_is_refused_before_any_run(
    tmp_path: Path, table: str, message: str
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[plants.canopen]\n{table}\n")
    result = runner.invoke(app, ["up", "--plant", "canopen", "--config", str(cfg)])
    assert result.exit_code == 2, result.output
    assert message in _one_line(result)
