"""Where controllers come from: names (entry points, the built-ins among them), files and
modules; `lab controllers`; and [controllers.<name>] checked against the declarations."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lab import runplan
from lab.cli import app
from lab.errors import ConfigError
from lab.plugins import PluginError, resolve

runner = CliRunner()

MINE = '''
import numpy as np
import lab


class Mine(lab.Controller):
    """Proportional, in one file."""

    name = "mine"
    parameters = (lab.Parameter("k_per_deg", "1/deg", 0.2, (0.0, 5.0), tune=True),)
    telemetry = (lab.Term("e", "deg"),)

    def reset(self, duty0):
        pass

    def step(self, measured_deg, reference_deg, dt):
        self.terms[:, 0] = reference_deg - measured_deg
        return np.clip(self.params["k_per_deg"] * self.terms[:, 0], -1, 1)
'''


def _file(tmp_path: Path, text: str = MINE, name: str = "mine.py") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_lab_controllers_lists_what_each_declares() -> None:
    result = runner.invoke(app, ["controllers", "--json"])
    assert result.exit_code == 0, result.output
    found = {c["name"]: c for c in json.loads(result.stdout)}
    assert {"pid", "fpid", "fn"} <= set(found)
    kp = next(p for p in found["pid"]["parameters"] if p["name"] == "kp_v_per_deg")
    assert (kp["unit"], kp["default"], kp["tune"]) == ("V/deg", 1.0, [0.1, 20.0])
    assert found["pid"]["origin"].startswith("built-in") and found["pid"]["kernel"]
    assert [t["name"] for t in found["fpid"]["telemetry"]] == ["p", "i", "fuzzy", "u"]
    text = runner.invoke(app, ["controllers", "fn"])
    assert text.exit_code == 0 and "dead_zone_deg" in text.stdout and "w3" in text.stdout


def test_a_file_controller_is_found_and_listed(tmp_path: Path) -> None:
    spec = f"{_file(tmp_path)}:Mine"
    found = resolve(spec)
    assert found.name == "mine" and found.origin == f"file {tmp_path / 'mine.py'}"
    result = runner.invoke(app, ["controllers", spec, "--json"])
    assert result.exit_code == 0, result.output
    (mine,) = json.loads(result.stdout)
    assert mine["kernel"] is False and mine["parameters"][0]["tune"] == [0.0, 5.0]
    p = runplan.plan(spec, "circle", duration_s=0.1)
    assert p.controller.name == "mine" and set(p.controllers) >= {"mine", "pid", "fpid", "fn"}


@pytest.mark.parametrize(
    ("spec", "text", "message"),
    [
        ("nope", None, "unknown controller 'nope' (known: "),
        ("{tmp}/missing.py:Mine", None, "controller file not found"),
        ("{tmp}/mine.py:Other", MINE, "has no class 'Other'"),
        ("{tmp}/mine.py:Mine", "raise RuntimeError('broken on purpose')", "RuntimeError: broken"),
        ("{tmp}/mine.py:Mine", "import no_such_module_here", "ModuleNotFoundError"),
        ("{tmp}/mine.py:Mine", MINE.replace("    def step", "    def stop"), "define step"),
        ("{tmp}/mine.py:Mine", MINE.replace("(0.0, 5.0)", "(1.0, 5.0)"), "outside"),
        ("no_such_package.mod:Mine", None, "controller module no_such_package.mod"),
    ],
)
def test_a_bad_controller_is_one_line_and_exit_2(
    tmp_path: Path, spec: str, text: str | None, message: str
) -> None:
    if text is not None:
        _file(tmp_path, text)
    spec = spec.format(tmp=tmp_path)
    with pytest.raises(PluginError, match=message.replace("(", r"\(")):
        resolve(spec)
    result = runner.invoke(app, ["sim", "--controller", spec, "--duration", "0.1"])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("[controllers.nosuch]\nk = 1\n", "controllers.nosuch: no controller named 'nosuch'"),
        ("[controllers.pid]\nkp_v_per_deg = 2000.0\n", "controllers.pid.kp_v_per_deg = 2000"),
        ("[controllers]\nu_max_v = 12.0\n", "controllers.u_max_v: expected a table"),
        ("[controllers.mine]\nk_per_deg = 9.0\n", "controllers.mine.k_per_deg = 9 is outside"),
    ],
)
def test_controller_tables_are_checked_against_the_declarations(
    tmp_path: Path, toml: str, message: str
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        runplan.plan(f"{_file(tmp_path)}:Mine", "circle", None, 0.1, cfg)
