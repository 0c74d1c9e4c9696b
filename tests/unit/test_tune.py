"""`lab tune`: differential evolution on the in-process loop, on tiny budgets, one process."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lab import config, runplan
from lab.cli import app
from lab.core import JOINTS, loop, scoring, tuning
from lab.core.pid import Pid

runner = CliRunner()


def problem(kind: str, seconds: float = 4.0, steps_s: float = 20.0) -> tuning.Problem:
    """Tuning on a short circle, validated on the steps' first step (at 15 s)."""
    p = runplan.plan(kind, "circle", model="reduced", duration_s=seconds)
    v = runplan.plan(kind, "steps", model="reduced", duration_s=steps_s)
    cfg, chosen = p.config, p.controller
    base, checked = (scoring.score(cfg.rig, chosen.make(), r.reference, p.dt) for r in (p, v))
    names = tuning.gains(chosen.found.cls, chosen.values)
    return tuning.Problem(
        cfg.rig,
        chosen.found.cls,
        chosen.values,
        p.reference,
        p.dt,
        tuple(names),
        "max",
        base,
        v.reference,
        checked,
    )


@pytest.mark.parametrize("kind", ["pid", "fpid"])
def test_tuned_gains_beat_the_configured_ones_and_repeat(kind: str) -> None:
    prob = problem(kind)
    seen: list[tuple[int, int, float]] = []
    first = tuning.tune(prob, 16, seed=1, progress=lambda *a: seen.append(a))
    again = tuning.tune(prob, 16, seed=1)
    assert first.values == again.values and first.cost == again.cost
    assert first.improved  # below 2.0: the configured gains, which the first population holds
    after = scoring.score(prob.rig, prob.cls(first.config), prob.reference, prob.dt)
    for joint, m in after.metrics.items():
        assert m.max_abs_error_deg < prob.baseline.metrics[joint].max_abs_error_deg
    assert [s[0] for s in seen] == list(range(1, first.generations + 1))
    assert first.evaluations <= 16 + len(prob.gains) * 2


def test_the_chosen_gains_are_not_worse_on_the_validation_trajectory() -> None:
    prob = problem("pid")
    tuned = tuning.tune(prob, 12, seed=3)
    assert tuned.improved
    checked = scoring.score(prob.rig, prob.cls(tuned.config), prob.validation, prob.dt)
    base = prob.validation_baseline
    for joint in JOINTS:
        for key in tuning.CHECKED:
            assert getattr(checked.metrics[joint], key) <= getattr(base.metrics[joint], key)
    assert tuning.verdict(prob.rig, base, checked) == ""
    # Gains that track the circle better still but overshoot the step are not chosen.
    aggressive = {"kp_v_per_deg": 17.45, "ti_s": 0.0758, "td_s": 0.0862}
    harsh = prob.cls(tuning.apply(prob.cls, prob.values, list(prob.gains), aggressive.values()))
    on_circle = scoring.score(prob.rig, harsh, prob.reference, prob.dt)
    assert tuning.cost(prob, on_circle) < tuned.cost
    harsh.reset(np.zeros(2))
    on_steps = scoring.score(prob.rig, harsh, prob.validation, prob.dt)
    assert tuning.worse(base, on_steps) and tuning.excess(prob.rig, base, on_steps) > 0
    u = [g.to_unit(aggressive[g.name]) for g in prob.gains]
    assert tuning.evaluate(prob, np.array(u)) > tuning.INFEASIBLE


def test_an_evaluation_is_exact_up_to_the_cap_and_above_it_beyond() -> None:
    """What keeps the capped search that of exact evaluations."""
    prob = problem("pid", steps_s=40.0)  # two steps
    sets = [
        {g.name: prob.values[g.name] for g in prob.gains},  # 2.0
        {"kp_v_per_deg": 17.45, "ti_s": 0.0758, "td_s": 0.0862},  # worse on the steps
        {"kp_v_per_deg": 0.3, "ti_s": 5.0, "td_s": 0.0},  # worse on both
        {"kp_v_per_deg": 4.0, "ti_s": 0.5, "td_s": 0.005},
        {"kp_v_per_deg": 20.0, "ti_s": 0.02, "td_s": 0.1},
    ]
    for gains in sets:
        u = np.array([g.to_unit(gains[g.name]) for g in prob.gains])
        exact = tuning.evaluate(prob, u)
        for cap in (0.5, 1.5, 2.0, 2.5, 3.0, 3.5, exact):
            value = tuning.evaluate(prob, u, cap)
            assert value == exact if exact <= cap else value > cap, (gains, cap, exact, value)


@pytest.mark.parametrize("kind", ["pid", "fpid"])
def test_a_search_with_each_trial_capped_at_its_parent_is_the_exact_search(
    kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    prob = problem(kind, steps_s=40.0)
    ran = {"samples": 0}
    advance = loop.Run.advance

    def counted(run: loop.Run, until: int) -> None:
        before = run.done
        advance(run, until)
        ran["samples"] += run.done - before

    monkeypatch.setattr(loop.Run, "advance", counted)
    capped = tuning.tune(prob, 24, seed=2)
    capped_samples, ran["samples"] = ran["samples"], 0
    exact = tuning.tune(prob, 24, seed=2, mapper=lambda f, xs, caps: map(f, xs))
    assert capped == exact
    assert capped_samples != ran["samples"]  # the caps changed how far runs went, not the search


def test_a_run_scored_span_by_span_is_bounded_from_below_then_scored_whole() -> None:
    p = runplan.plan("pid", "steps", model="reduced", duration_s=40.0)
    cfg = p.config
    whole = scoring.score(cfg.rig, p.controller.make(), p.reference, p.dt)
    scorer = scoring.Scorer(cfg.rig, p.controller.make(), p.reference, p.dt)
    seen = []
    while not scorer.finished:
        seen.append((scorer.advance(), scorer.share))
    assert [share for _, share in seen[:2]] == [1000 / 40001, 2000 / 40001]
    assert seen[-1] == (whole, 1.0)
    for (earlier, _), (later, _) in itertools.pairwise(seen):  # the bounds only grow
        for j in JOINTS:
            for key in tuning.CHECKED:
                assert getattr(earlier.metrics[j], key) <= getattr(later.metrics[j], key)
                assert getattr(earlier.metrics[j], key) <= getattr(whole.metrics[j], key)


def test_another_seed_searches_elsewhere() -> None:
    prob = problem("pid")
    assert tuning.tune(prob, 12, seed=3).values != tuning.tune(prob, 12, seed=4).values


def test_saturating_and_unstable_gains_are_refused() -> None:
    p = runplan.plan("pid", "steps", model="reduced", duration_s=20.0)
    cfg = p.config
    base = scoring.score(cfg.rig, p.controller.make(), p.reference, p.dt)
    assert tuning.verdict(cfg.rig, base, base) == ""
    bang = Pid({"kp_v_per_deg": 500.0})
    why = tuning.verdict(cfg.rig, base, scoring.score(cfg.rig, bang, p.reference, p.dt))
    assert "saturated" in why
    hunting = Pid({"kp_v_per_deg": 0.05, "ti_s": 0.005})
    why = tuning.verdict(cfg.rig, base, scoring.score(cfg.rig, hunting, p.reference, p.dt))
    assert "unstable" in why or "saturated" in why


def test_unknown_gain_and_impossible_bounds_are_refused() -> None:
    values = Pid().params
    with pytest.raises(tuning.TuneError, match="unknown gain 'kd'"):
        tuning.gains(Pid, values, {"kd": (0.0, 1.0)})
    with pytest.raises(tuning.TuneError, match="unknown gain 'derivative_filter_s'"):
        tuning.gains(Pid, values, {"derivative_filter_s": (0.0, 1.0)})  # declared untunable
    with pytest.raises(tuning.TuneError, match="low < high"):
        tuning.gains(Pid, values, {"kp_v_per_deg": (5.0, 1.0)})
    with pytest.raises(tuning.TuneError, match="outside"):
        tuning.gains(Pid, values, {"kp_v_per_deg": (2.0, 5.0)})
    with pytest.raises(tuning.TuneError, match="outside the declared"):
        tuning.gains(Pid, values, {"ti_s": (-1.0, 5.0)})  # Ti must be > 0


def test_tune_writes_gains_lab_sim_takes(tmp_path: Path) -> None:
    out = tmp_path / "fpid.toml"
    args = ["tune", "-c", "fpid", "--model", "reduced", "--evaluations", "16", "--workers", "1"]
    result = runner.invoke(app, [*args, "--json", "--out", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["tuned_on"] == "circle" and summary["validated_on"] == "steps"
    assert set(summary["before"]) == set(summary["after"]) == {"circle", "steps"}
    assert "generation 1/" in result.stderr
    steps = summary["before"]["steps"]
    for joint, metrics in summary["after"]["steps"].items():
        for key in tuning.CHECKED:
            assert metrics[key] <= steps[joint][key]
    tuned = config.load(out).controllers["fpid"]
    assert tuned["k1_per_deg"] == pytest.approx(summary["tuned"]["k1_per_deg"])
    sim = runner.invoke(app, ["sim", "-c", "fpid", "--duration", "1", "--config", str(out)])
    assert sim.exit_code == 0, sim.output


def test_tune_refuses_when_no_gains_are_not_worse_on_the_validation(tmp_path: Path) -> None:
    out = tmp_path / "pid.toml"
    args = ["tune", "-c", "pid", "--model", "reduced", "--evaluations", "12", "--workers", "1"]
    result = runner.invoke(app, [*args, "--json", "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert "lab: refused: no gains of 12 tried beat the configured ones" in result.stderr
    assert json.loads(result.stdout)["after"] == json.loads(result.stdout)["before"]
    assert not out.exists()


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--bound", "kp_v_per_deg=5,1"], "low < high"),
        (["--bound", "kd=0,1"], "unknown gain"),
        (["--evaluations", "0"], "--evaluations"),
        (["--objective", "peak"], "peak"),
    ],
)
def test_bad_tune_input_is_one_line(extra: list[str], needle: str) -> None:
    result = runner.invoke(
        app, ["tune", "-c", "pid", "--model", "reduced", "--workers", "1", *extra]
    )
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr


def test_compare_takes_tuned_configs_as_columns(tmp_path: Path) -> None:
    tuned = tmp_path / "tuned_pid.toml"
    tuned.write_text("[controllers.pid]\nkp_v_per_deg = 3.0\nti_s = 0.5\n")
    base = tmp_path / "base.toml"
    base.write_text("[rig]\nmodel = 'reduced'\n")
    out = tmp_path / "compare"
    args = ["compare", "--duration", "2", "--out", str(out), "--config", str(tuned)]
    result = runner.invoke(app, [*args, "--config", str(base)])
    assert result.exit_code == 0, result.output
    md = (out / "compare.md").read_text()
    heads = next(line for line in md.splitlines() if line.startswith("| joint"))
    assert "| PID tuned_pid |" in heads and "| FN |" in heads
    assert "reduced" in md
    twice = runner.invoke(app, [*args, "--config", str(base), "--config", str(base)])
    assert twice.exit_code == 2 and "at most one" in twice.stderr
