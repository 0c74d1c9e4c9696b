"""Campaign files into runs, runs into rows, rows into a resumable table and its report."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import lab
from lab.campaign import drive, executor, spec, summary, table
from lab.campaign.rows import row
from lab.errors import ConfigError

SHORT = '"trajectory.circle.laps" = [0.05]\n'  # 1 s of the circle: a run takes milliseconds
DRAWS = """
[draws]
count = 3
[draws.parameters]
"rig.mmp.coulomb_n_m" = { distribution = "uniform", relative = 0.2 }
"rig.mmp.bulk_modulus_pa" = { distribution = "normal", absolute = 5e7 }
"""


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def campaign(tmp_path: Path, axes: str = 'controller = ["pid", "fn"]\n', extra: str = DRAWS):
    return spec.load(write(tmp_path, f"[campaign]\nseed = 3\n[axes]\n{axes}{SHORT}{extra}"))


def test_the_grid_crosses_every_axis_for_every_draw_and_pairs_the_draws(tmp_path: Path) -> None:
    c = campaign(tmp_path, 'controller = ["pid", "fn"]\ntrajectory = ["circle", "steps"]\n')
    assert len(c.runs) == 3 * 2 * 2 and [r.index for r in c.runs] == list(range(12))
    combos = {(r.labels["controller"], r.labels["trajectory"], r.draw) for r in c.runs}
    assert len(combos) == 12
    for d in range(3):  # every controller and trajectory of a draw meets the same rig
        drawn = [r.drawn for r in c.runs if r.draw == d]
        assert all(x == drawn[0] for x in drawn)
        assert drawn[0]["rig.mmp.coulomb_n_m"] == drawn[0]["rig.mmp.coulomb_n_m"]
        assert (
            c.runs[4 * d].overrides["rig"]["mmp"]["coulomb_n_m"] == drawn[0]["rig.mmp.coulomb_n_m"]
        )


def test_draws_are_the_seeds_and_each_key_keeps_its_own_when_another_is_added(
    tmp_path: Path,
) -> None:
    one = campaign(tmp_path)
    again = campaign(tmp_path)
    assert [r.drawn for r in one.runs] == [r.drawn for r in again.runs]
    assert one.digest == again.digest
    fewer = "\n".join(x for x in DRAWS.splitlines() if "bulk_modulus" not in x)
    alone = campaign(tmp_path, extra=fewer)
    assert [r.drawn["rig.mmp.coulomb_n_m"] for r in alone.runs] == [
        r.drawn["rig.mmp.coulomb_n_m"] for r in one.runs
    ]
    other = spec.load(write(tmp_path, (tmp_path / "c.toml").read_text().replace("3", "4", 1)))
    assert other.runs[0].drawn != one.runs[0].drawn and other.digest != one.digest


def test_uniform_and_normal_draws_about_the_nominal_value() -> None:
    rel = spec.Draw("rig.mmp.coulomb_n_m", "uniform", 0.2, True).values(0.04, 2000, 0)
    assert rel.min() >= 0.04 * 0.8 and rel.max() <= 0.04 * 1.2
    assert rel.min() < 0.04 * 0.81 and rel.max() > 0.04 * 1.19
    ab = spec.Draw("rig.mmp.bulk_modulus_pa", "normal", 5e7, False).values(7e8, 4000, 0)
    assert abs(np.mean(ab) - 7e8) < 5e6 and abs(np.std(ab) - 5e7) < 3e6


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ("[campaign]\nseeds = 1\n", "campaign.seeds: unknown key"),
        ("[axes]\ncontroller = []\n", "axes.controller: expected a non-empty array"),
        ('[axes]\n"rig.mmp.nope" = [1.0]\n', "'rig.mmp.nope' is not a configuration key"),
        ('[axes]\n"rig.mmp.bore_m" = ["wide"]\n', "axes.rig.mmp.bore_m: 'wide' is not a float"),
        ('[axes]\ncontroller = ["pid", "pid"]\n', "axes.controller: a value is given twice"),
        ("[draws]\ncount = 2\n", "draws: a count > 0 needs [draws.parameters]"),
        (
            '[draws]\ncount = 2\n[draws.parameters]\n"rig.mmp.bore_m" = { distribution = "beta",'
            " relative = 0.1 }\n",
            "draws.parameters.rig.mmp.bore_m.distribution: 'beta' is not",
        ),
        (
            '[draws]\ncount = 2\n[draws.parameters]\n"rig.mmp.bore_m" = { distribution = "normal",'
            " relative = -0.1 }\n",
            "relative: expected a number > 0",
        ),
        (
            '[draws]\ncount = 2\n[draws.parameters]\n"rig.model" = { distribution = "normal",'
            " absolute = 1 }\n",
            "draws.parameters.rig.model: not a number",
        ),
        (
            '[draws]\ncount = 2\n[draws.parameters]\n"run.block" = { distribution = "normal",'
            " absolute = 1 }\n",
            "only [rig] keys are drawn",
        ),
        ('[campaign]\nreference = "fn"\n', "campaign.reference: 'fn' is not on the controller"),
        ("[variants.x]\nkp_v_per_deg = 1.0\n", "variants.x: expected a table with controller"),
        ('[axes]\n"controllers.pid.kp_v_per_deg" = [1e6]\n', "run 0 (controller fpid"),
        ('[axes]\ncontroller = ["nope"]\n', "unknown controller 'nope'"),
    ],
)
def test_bad_campaigns_are_one_line_naming_the_file_and_key(
    tmp_path: Path, text: str, names: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        spec.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and names in message and "\n" not in message


def test_a_drawn_rig_that_the_rig_refuses_is_refused_before_anything_runs(tmp_path: Path) -> None:
    text = (
        '[draws]\ncount = 40\n[draws.parameters]\n"rig.mmp.bore_m" = { distribution = "normal",'
        " relative = 5.0 }\n"
    )
    with pytest.raises(ConfigError, match=r"draw \d+\): .*bore"):
        spec.load(write(tmp_path, text))


def test_a_row_is_the_runs_metrics_as_lab_sim_gives_them(tmp_path: Path) -> None:
    c = campaign(tmp_path, 'controller = ["fn"]\n')
    r = c.runs[1]
    out = row(r)
    d = r.drawn
    path = write(
        tmp_path,
        f"[trajectory.circle]\nlaps = 0.05\n[rig.mmp]\ncoulomb_n_m = {d['rig.mmp.coulomb_n_m']!r}"
        f"\nbulk_modulus_pa = {d['rig.mmp.bulk_modulus_pa']!r}\n",
        "drawn.toml",
    )
    run = lab.sim("fn", "circle", config=path)
    for joint in ("boom", "arm"):
        for metric, value in run.metrics.loc[joint].items():
            assert out[f"{joint}_{metric}"] == pytest.approx(value, rel=1e-12, abs=1e-12)
    assert out["run"] == 1 and out["draw"] == 1 and out["controller"] == "fn"
    assert out["failed"] == "" and isinstance(out["settled"], bool)
    assert 0 <= out["boom_saturated_share"] <= 1


def test_a_variant_is_a_controller_of_its_own_with_its_values(tmp_path: Path) -> None:
    c = campaign(
        tmp_path,
        'controller = ["pid", "hot"]\n',
        '[variants.hot]\ncontroller = "pid"\nkp_v_per_deg = 40.0\n',
    )
    rows = [row(r) for r in c.runs]
    assert [x["controller"] for x in rows] == ["pid", "hot"]
    assert rows[0]["boom_max_abs_error_deg"] != rows[1]["boom_max_abs_error_deg"]
    assert c.runs[1].controller == "pid" and c.runs[1].parameters == {"kp_v_per_deg": 40.0}


def test_an_interrupted_campaign_resumes_to_the_same_table(tmp_path: Path) -> None:
    c = campaign(tmp_path)
    whole = drive.execute(c, tmp_path / "whole", workers=1)
    assert list(whole["run"]) == list(range(len(c.runs)))
    part = tmp_path / "part"
    store = table.Store(part, c)
    for r in c.runs[:2]:
        store.add(row(r))
    store.close()
    with open(part / table.ROWS, "a") as f:
        f.write('{"run": 2, "contr')  # a line cut short by the interruption
    seen: list[tuple[int, int]] = []
    resumed = drive.execute(c, part, workers=1, progress=lambda d, t: seen.append((d, t)))
    assert seen[0] == (2, len(c.runs)) and seen[-1] == (len(c.runs), len(c.runs))
    pd.testing.assert_frame_equal(resumed, whole, check_exact=True)
    pd.testing.assert_frame_equal(lab.load_campaign(part), whole, check_exact=True)
    assert (part / table.CSV).read_bytes() == (tmp_path / "whole" / table.CSV).read_bytes()
    lines = (part / table.ROWS).read_text().splitlines()
    assert sorted(json.loads(x)["run"] for x in lines) == list(range(len(c.runs)))
    assert {"report.md", "max_error.png", "paired.png"} <= {p.name for p in part.iterdir()}


def test_a_folder_holds_one_campaign(tmp_path: Path) -> None:
    drive.execute(campaign(tmp_path), tmp_path / "out", workers=1)
    other = campaign(tmp_path, 'controller = ["pid"]\n')
    with pytest.raises(ConfigError, match="holds the rows of another campaign"):
        table.Store(tmp_path / "out", other)
    with pytest.raises(ConfigError, match="no campaign table"):
        lab.load_campaign(tmp_path / "nothing")


def test_the_report_ranks_and_pairs_controllers_on_the_same_draw(tmp_path: Path) -> None:
    c = dataclasses.replace(campaign(tmp_path, 'controller = ["pid", "fn"]\n'), reference="fn")
    df = pd.DataFrame(
        {
            "controller": ["pid", "fn"] * 3,
            "trajectory": "circle",
            "trajectory.circle.laps": 0.05,
            "draw": [0, 0, 1, 1, 2, 2],
            "repetition": 0,
            "boom_max_abs_error_deg": [1.0, 0.5, 1.0, 2.0, 3.0, 1.0],
            "failed": "",
        }
    )
    shares = summary.lowest(df, c, "boom_max_abs_error_deg")
    assert shares.to_dict() == {"pid": pytest.approx(1 / 3), "fn": pytest.approx(2 / 3)}
    diff = summary.paired(df, c, "boom_max_abs_error_deg")
    assert list(diff["pid"]) == [0.5, -1.0, 2.0]


def test_a_worker_without_this_lab_is_refused_by_name() -> None:
    mine = executor.sources()
    assert mine is not None
    executor.check({"tcp://127.0.0.1:1": mine}, "tcp://s:8786")
    elsewhere = (mine[0], "/site-packages/lab", mine[2])  # the same sources, installed apart
    executor.check({"tcp://127.0.0.1:1": elsewhere}, "tcp://s:8786")
    with pytest.raises(ConfigError, match=r"worker tcp://127.0.0.1:2 cannot import this lab"):
        executor.check({"tcp://127.0.0.1:1": mine, "tcp://127.0.0.1:2": ImportError("no")}, "s")
    other = (mine[0], "/elsewhere/lab", "0" * 12)
    with pytest.raises(ConfigError, match=r"worker tcp://h:3 runs lab .* from /elsewhere/lab"):
        executor.check({"tcp://h:3": other}, "s")


def test_the_serial_executor_and_the_worker_count() -> None:
    with executor.executor(1) as ex:
        assert list(ex.map(pow, [2, 3], [2, 2])) == [4, 9]
        assert isinstance(ex.submit(int, "x").exception(), ValueError)
    assert executor.workers(3) == 3 and executor.workers(0) >= 1
    with pytest.raises(ConfigError, match="--workers must be >= 0"):
        executor.workers(-1)


def test_lab_campaign_refuses_bad_input_in_one_line_with_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer.testing import CliRunner

    from lab.cli import app

    monkeypatch.chdir(tmp_path)
    bad = write(tmp_path, "[axes]\ncontroller = []\n")
    for args in (
        ["campaign", str(bad)],
        ["campaign", str(bad), "--workers", "2", "--cluster", "x"],
    ):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2
        assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert not (tmp_path / "campaigns").exists()


def test_anyones_controller_and_plant_are_axis_values_as_built_ins_are(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2] / "examples"
    controller = f"{root / 'controllers' / 'sliding_mode.py'}:SlidingMode"
    plant = f"{root / 'plants' / 'dc_motor.py'}:DcMotor"
    c = campaign(tmp_path, f'controller = ["pid", "{controller}"]\nplant = ["{plant}"]\n', "")
    rows = [row(r) for r in c.runs]
    assert [x["controller"] for x in rows] == ["pid", controller]
    assert {x["plant"] for x in rows} == {"dc_motor"} and all(x["failed"] == "" for x in rows)
    assert all(np.isfinite(x["arm_rms_error_deg"]) for x in rows)


def test_the_readmes_campaign_file_loads_as_written(tmp_path: Path) -> None:
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = readme[readme.index("## Campaigns") :]
    block = section[section.index("```toml\n") + len("```toml\n") :]
    (tmp_path / "base.toml").write_text("")  # the base config it names, beside it
    c = spec.load(write(tmp_path, block[: block.index("```")], "readme.toml"))
    assert len(c.runs) == 4 * 2 * 2 * 2 * 50 and c.reference == "fn"
    assert {r.labels["controller"] for r in c.runs} == {"pid", "fpid", "fn", "pid-tuned"}
    tuned = next(r for r in c.runs if r.labels["controller"] == "pid-tuned")
    assert tuned.controller == "pid" and tuned.parameters == {"kp_v_per_deg": 13.46}
