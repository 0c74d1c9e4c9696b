"""The notebook API: ``lab.sim`` is `lab sim`'s loop, with any kind of controller and its
parameters checked as a config table is; ``lab.compare`` is `lab compare`'s table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import lab
from lab import analysis, runplan
from lab.analysis.compare import ROWS
from lab.cli import app
from lab.core import JOINTS, loop
from lab.core.pid import Pid
from lab.errors import ConfigError, LabError
from lab.plugins import PluginError

FAST = {"duration": 1.0, "model": "reduced"}


class Proportional(lab.Controller):
    """Plain Python: u = kp e, saturated at 12 V."""

    name = "proportional"
    parameters = (lab.Parameter("kp_v_per_deg", "V/deg", 2.0, (0.0, 100.0)),)
    telemetry = (lab.Term("u", "V"),)

    def reset(self, duty0: np.ndarray) -> None:
        self.steps = 0

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        self.steps += 1
        u = np.clip(float(self.params["kp_v_per_deg"]) * (reference_deg - measured_deg), -12, 12)
        self.terms[:, 0] = u
        return u / 12.0


class NotPid(Proportional):
    name = "pid"


def test_sim_by_name_is_lab_sims_loop_bit_for_bit() -> None:
    run = lab.sim("fpid", "circle", **FAST)
    p = runplan.plan("fpid", "circle", "reduced", 1.0)
    result = loop.simulate(p.config.rig, p.controller.make(), p.reference, p.dt)
    links = p.config.rig.links
    expected = analysis.frame_from_sim(result, (links.boom_length_m, links.arm_length_m))
    pd.testing.assert_frame_equal(run.frame, expected, check_exact=True)
    np.testing.assert_array_equal(run.result.duty, result.duty)
    assert (run.controller, run.trajectory, run.model) == ("fpid", "circle", "reduced")
    assert run.parameters == dict(p.controller.values)
    pd.testing.assert_frame_equal(run.metrics, lab.metrics(run.frame), check_exact=True)
    cli = CliRunner().invoke(
        app, ["sim", "-c", "fpid", "--model", "reduced", "--duration", "1", "--json"]
    )
    assert cli.exit_code == 0, cli.output
    for joint, metrics in json.loads(cli.stdout)["metrics"].items():
        for key, value in metrics.items():  # (the frame's error: ref deg - encoder deg)
            assert run.metrics.loc[joint, key] == pytest.approx(value, rel=1e-12, abs=1e-12)


def test_parameters_override_the_config_table_of_a_name_or_a_class(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controllers.pid]\nkp_v_per_deg = 2.0\n")
    assert lab.sim("pid", config=cfg, **FAST).parameters["kp_v_per_deg"] == 2.0
    by_name = lab.sim("pid", config=str(cfg), kp_v_per_deg=3.0, **FAST)
    by_class = lab.sim(Pid, config=cfg, kp_v_per_deg=3.0, **FAST)
    assert by_name.parameters["kp_v_per_deg"] == by_class.parameters["kp_v_per_deg"] == 3.0
    pd.testing.assert_frame_equal(by_name.frame, by_class.frame, check_exact=True)
    default = lab.sim(Pid, **FAST)
    assert default.parameters == {p.name: p.default for p in Pid.parameters}
    assert not default.frame["boom_duty"].equals(by_class.frame["boom_duty"])
    mine = tmp_path / "mine.toml"  # a class's table: known once the class is run
    mine.write_text("[controllers.proportional]\nkp_v_per_deg = 4.0\n")
    assert lab.sim(Proportional, config=mine, **FAST).parameters == {"kp_v_per_deg": 4.0}
    assert lab.sim(Proportional, config=mine, kp_v_per_deg=5.0, **FAST).parameters == {
        "kp_v_per_deg": 5.0
    }


def test_a_class_of_ones_own_runs_with_its_parameters() -> None:
    run = lab.sim(Proportional, "steps", kp_v_per_deg=5.0, **FAST)
    assert run.controller == "proportional" and run.parameters == {"kp_v_per_deg": 5.0}
    assert len(run.frame) == 1001 and run.metrics.index.tolist() == list(JOINTS)
    u = run.frame[["boom_duty", "arm_duty"]].to_numpy() * 12.0
    np.testing.assert_allclose(u, np.clip(5.0 * run.result.error_deg, -12, 12), rtol=1e-12)
    assert lab.sim(Proportional, "steps", **FAST).parameters == {"kp_v_per_deg": 2.0}


def test_an_instance_runs_as_it_is_from_a_reset() -> None:
    mine = Proportional({"kp_v_per_deg": 5.0})
    first = lab.sim(mine, "steps", **FAST)
    assert mine.steps == 1001
    again = lab.sim(mine, "steps", **FAST)  # reset first: the same run
    by_class = lab.sim(Proportional, "steps", kp_v_per_deg=5.0, **FAST)
    for other in (again, by_class):
        pd.testing.assert_frame_equal(first.frame, other.frame, check_exact=True)
    assert lab.sim(Pid(), **FAST).parameters == {p.name: p.default for p in Pid.parameters}


@pytest.mark.parametrize(
    ("controller", "parameters", "error", "message"),
    [
        ("fpid", {"nope": 1.0}, ConfigError, "fpid.nope: unknown parameter (known: u_max_v,"),
        ("pid", {"kp_v_per_deg": 5000.0}, ConfigError, "pid.kp_v_per_deg = 5000 is outside"),
        (Pid, {"kp_v_per_deg": 0.0}, ConfigError, "pid.kp_v_per_deg must be non-zero"),
        (Pid, {"td_s": True}, ConfigError, "pid.td_s: expected a number, got True"),
        (Proportional, {"kp_v_per_deg": -1.0}, ConfigError, "proportional.kp_v_per_deg = -1"),
        (Pid(), {"ti_s": 2.0}, ConfigError, "pid: an instance runs with its own parameters"),
        ("lqr", {}, PluginError, "unknown controller 'lqr'"),
        (dict, {}, PluginError, "is not a subclass of lab.Controller"),
        (42, {}, PluginError, "controller 42: expected a name"),
        (NotPid, {}, PluginError, "is named 'pid', as built-in"),
    ],
)
def test_a_bad_controller_or_parameter_is_one_line(
    controller: object, parameters: dict[str, float], error: type[LabError], message: str
) -> None:
    with pytest.raises(error) as caught:
        lab.sim(controller, **FAST, **parameters)
    text = str(caught.value)
    assert message in text and "\n" not in text, text


def test_bad_options_are_one_line() -> None:
    with pytest.raises(ConfigError, match="model: 'tiny' is not one of 'full', 'reduced'"):
        lab.sim("pid", model="tiny")
    with pytest.raises(ConfigError, match="--duration must be > 0 s"):
        lab.sim("pid", duration=-1.0)
    with pytest.raises(ConfigError, match="expected a list of controllers, got 'pid'"):
        lab.compare("pid")
    with pytest.raises(ConfigError, match="controller 'pid' is given twice"):
        lab.compare(["pid", Pid], **FAST)
    with pytest.raises(ConfigError, match="no controllers"):
        lab.compare([])


def test_compare_is_the_table_of_each_sim() -> None:
    table = lab.compare(["pid", "fn", Proportional], **FAST)
    assert table.columns.tolist() == ["PID", "FN", "proportional"]
    assert table.index.names == ["joint", "metric"]
    assert table.index.tolist() == [(j, key) for j in JOINTS for key in ROWS]
    runs = {c: lab.sim(c, **FAST) for c in ("pid", "fn")}
    runs["proportional"] = lab.sim(Proportional, **FAST)
    for column, c in zip(table.columns, runs):
        for j in JOINTS:
            assert (
                table.loc[(j, "max_abs_error_deg"), column]
                == (runs[c].metrics.loc[j, "max_abs_error_deg"])
            )
    boom = table.loc["boom"]
    assert boom.loc["max_reduction_pct", "FN"] == pytest.approx(
        100 * (1 - boom.loc["max_abs_error_deg", "FN"] / boom.loc["max_abs_error_deg", "PID"])
    )
    assert np.isnan(boom.loc["max_reduction_pct", "PID"])


def test_compare_defaults_to_the_papers_three_and_needs_pid_for_reductions() -> None:
    assert lab.compare(**FAST).columns.tolist() == ["PID", "FPID", "FN"]
    table = lab.compare(["fpid", "fn"], **FAST)
    reductions = table.xs("max_reduction_pct", level="metric")
    assert table.columns.tolist() == ["FPID", "FN"] and reductions.isna().all(axis=None)


def test_sim_and_compare_are_lab_names_loaded_on_use() -> None:
    from lab import api

    assert lab.sim is api.sim and lab.compare is api.compare
    assert {"sim", "compare"} <= set(lab.__all__) <= set(dir(lab))
