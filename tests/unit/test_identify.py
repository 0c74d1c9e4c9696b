"""Excitation references and `lab identify`: a model fitted to simulated runs of known truth."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from test_analysis import record  # the recorder's writing of a SimResult, shared
from typer.testing import CliRunner

from lab import config, runplan
from lab.cli import app
from lab.core import excitation, loop
from lab.core import identify as ident
from lab.core.loop import SimResult
from lab.core.rig import RigParams

runner = CliRunner()
TRUTH = {  # a reduced rig unlike the default one, [boom, arm]
    "gain_extend_m_s_v": (2.3e-3, 1.6e-3),
    "gain_retract_m_s_v": (2.6e-3, 3.5e-3),
    "time_constant_s": (0.045, 0.02),
    "shift_deadzone_v": (0.3, 0.1),
}


def excite(rig: RigParams, seconds: float, kind: str = "prbs") -> SimResult:
    p = runplan.plan("pid", kind, duration_s=seconds)
    return loop.simulate(rig, p.controller.make(), p.reference, p.dt)


@pytest.fixture(scope="module")
def truth() -> RigParams:
    rig = config.load().rig
    return dataclasses.replace(
        rig, model="reduced", reduced=dataclasses.replace(rig.reduced, **TRUTH)
    )


@pytest.fixture(scope="module")
def reduced_run(truth: RigParams) -> SimResult:
    return excite(truth, 12.0)


@pytest.mark.parametrize("kind", excitation.KINDS)
def test_excitation_stays_within_its_band_and_repeats(kind: str) -> None:
    cfg = config.load().trajectory.excite
    a = runplan.plan("pid", kind, duration_s=30.0).reference
    b = runplan.plan("pid", kind, duration_s=30.0).reference
    np.testing.assert_array_equal(a.angle, b.angle)
    off = np.degrees(a.angle) - np.array(cfg.centre_deg)
    assert np.all(np.abs(off) <= np.array(cfg.amplitude_deg) + 1e-9)
    assert np.all(np.ptp(off, axis=0) > np.array(cfg.amplitude_deg))  # it moves across the band


def test_prbs_holds_many_levels_and_its_seed_decides_them() -> None:
    cfg = config.load().trajectory.excite
    t = np.arange(30001) * 1e-3
    angle, rate = excitation.angles("prbs", cfg, t)
    other, _ = excitation.angles("prbs", dataclasses.replace(cfg, seed=cfg.seed + 1), t)
    assert not np.array_equal(angle, other) and np.all(rate == 0.0)
    for j in range(2):
        levels = np.unique(angle[:, j])
        assert len(levels) >= 30 / cfg.hold_s[1]  # at least one per longest hold


def test_chirp_rate_is_the_derivative_and_bounded() -> None:
    cfg = config.load().trajectory.excite
    t = np.arange(60001) * 1e-3
    angle, rate = excitation.angles("chirp", cfg, t)
    close = np.abs(np.gradient(angle, t, axis=0) - rate)[1:-1] < 2e-4
    assert close.mean() > 0.999  # all but the samples beside the kink where the cut starts
    assert np.max(np.abs(rate)) <= math.radians(cfg.rate_deg_s) * 1.05  # the cut adds a little


def test_reduced_run_identified_as_reduced_recovers_gain_and_time_constant(
    reduced_run: SimResult, truth: RigParams
) -> None:
    start = config.load().rig
    params = ident.parameters(start, "reduced")
    found = ident.identify(
        start, "reduced", reduced_run.duty, reduced_run.measured, 1e-3, params, horizon_s=5.0
    )
    for f in found.fitted:
        if f.parameter.name != "shift_deadzone_v":
            assert f.value == pytest.approx(f.parameter.value(truth), rel=0.05), f.parameter.label
        assert f.value != f.start and 0 < f.sigma < abs(f.value)
    assert max(found.nrmse_held_out.values()) < 0.02
    assert found.fit_samples + found.held_out_samples == len(reduced_run.duty)


def test_the_override_reads_back_through_config(
    reduced_run: SimResult, truth: RigParams, tmp_path: Path
) -> None:
    start = config.load().rig
    params = ident.parameters(start, "reduced", ("gain_extend_m_s_v",))
    found = ident.identify(
        start, "reduced", reduced_run.duty, reduced_run.measured, 1e-3, params, max_evaluations=20
    )
    path = tmp_path / "identified.toml"
    path.write_text(config.dumps(found.override(), "identified"))
    back = config.load(path).rig
    assert back.model == "reduced"
    assert back.reduced.gain_extend_m_s_v == found.rig.reduced.gain_extend_m_s_v
    assert back.reduced.time_constant_s == start.reduced.time_constant_s  # not fitted: kept


def test_full_subset_moves_towards_the_truth() -> None:
    truth = config.load().rig
    run = excite(truth, 3.0)
    start = dataclasses.replace(
        truth, mmp=dataclasses.replace(truth.mmp, seal_viscous_n_s_m=4500.0)
    )
    params = ident.parameters(start, "full", ("seal_viscous_n_s_m",))
    found = ident.identify(start, "full", run.duty, run.measured, 1e-3, params, max_evaluations=8)
    (fitted,) = found.fitted
    assert abs(fitted.value - 1500.0) < 0.5 * abs(4500.0 - 1500.0)


@pytest.mark.parametrize(
    ("names", "bounds", "needle"),
    [
        (("stiffness",), None, "unknown parameter 'stiffness'"),
        (None, {"time_constant_s": (0.5, 0.1)}, "low < high"),
        (None, {"time_constant_s": (0.1, 0.5)}, "outside the bounds"),
        (("time_constant_s",), {"creep_m_s": (0.0, 1e-4)}, "not fitted"),
    ],
)
def test_bad_parameters_and_bounds_are_refused(
    names: tuple[str, ...] | None, bounds: dict[str, tuple[float, float]] | None, needle: str
) -> None:
    with pytest.raises(ident.IdentifyError, match=needle):
        ident.parameters(config.load().rig, "reduced", names, bounds)


def test_a_bound_the_rig_refuses_is_refused() -> None:
    with pytest.raises(ident.IdentifyError, match="cannot hold"):
        ident.parameters(
            config.load().rig, "full", ("bulk_modulus_pa",), {"bulk_modulus_pa": (1e8, 5e9)}
        )


@pytest.fixture(scope="module")
def recording(reduced_run: SimResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("identify") / "prbs.mcap"
    record(path, reduced_run)
    return path


def test_identify_writes_an_override_lab_sim_takes(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "identified.toml"
    result = runner.invoke(app, ["identify", str(recording), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "NRMSE held out" in result.stdout and "boom time_constant_s" in result.stdout
    sim = runner.invoke(app, ["sim", "-c", "pid", "--duration", "1", "--config", str(out)])
    assert sim.exit_code == 0, sim.output
    assert "reduced model" in sim.stdout


def _one_line_error(args: list[str], needle: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert "Traceback" not in result.output


def test_a_recording_without_duty_is_one_line(reduced_run: SimResult, tmp_path: Path) -> None:
    path = tmp_path / "no-duty.mcap"
    record(path, reduced_run, skip={"controller/command": range(len(reduced_run.duty))})
    _one_line_error(["identify", str(path)], "controller/command")


def test_bad_parameter_and_bounds_are_one_line(recording: Path) -> None:
    _one_line_error(["identify", str(recording), "--params", "stiffness"], "stiffness")
    _one_line_error(
        ["identify", str(recording), "--bound", "time_constant_s=0.5,0.1"], "low < high"
    )
    _one_line_error(["identify", str(recording), "--bound", "time_constant_s"], "NAME=LOW,HIGH")
