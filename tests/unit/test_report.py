"""lab.analysis.report and lab.analysis.compare write valid, non-blank PNG figures and a
markdown page."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from lab import analysis as la
from lab import runplan
from lab.analysis import compare, report
from lab.core import loop
from lab.core import messages as m
from lab.core.durations import HISTOGRAM_EDGES_US
from lab.errors import LabError
from lab.recording import RecordingWriter

PNG = b"\x89PNG\r\n\x1a\n"


def sim(controller: str, trajectory: str, duration: float, model: str = "full") -> pd.DataFrame:
    p = runplan.plan(controller, trajectory, model, duration)
    return la.frame_from_sim(
        loop.simulate(p.config.rig, p.controller.make(), p.reference, p.dt),
        la.default_links(),
    )


def assert_picture(path: Path) -> None:
    """A PNG file whose pixels are not all one colour (something was drawn)."""
    data = path.read_bytes()
    assert data[:8] == PNG and len(data) > 10_000, path
    pixels = imread(path)
    assert pixels.ndim == 3 and min(pixels.shape[:2]) >= 400
    assert pixels[..., :3].std() > 0.05, f"{path} looks blank"
    assert (pixels[..., :3].mean(axis=2) < 0.5).mean() > 0.005, f"{path} has almost no dark ink"


def test_report_writes_the_figures_and_a_page(tmp_path: Path) -> None:
    df = sim("fn", "circle", 2.0)
    files = report.write_report(
        df, tmp_path / "out", "FN circle", {"controller": "fn", "nested": {"x": 1}}
    )
    names = [f.name for f in files]
    assert names == [
        "joints.png",
        "errors.png",
        "path.png",
        "duty.png",
        "pressures.png",
        "report.md",
    ]
    for f in files[:-1]:
        assert_picture(f)
    page = files[-1].read_text()
    assert page.startswith("# FN circle") and "| controller | fn |" in page and "nested" not in page
    assert all(f"]({n})" in page for n in names[:-1])
    boom = la.metrics(df).loc["boom", "max_abs_error_deg"]
    assert f"| joint 1 (boom) | {boom:.3f} |" in page and "Step responses" not in page


def test_report_of_a_step_run_lists_the_steps(tmp_path: Path) -> None:
    df = sim("pid", "steps", 16.0, model="reduced")
    page = report.write_report(df, tmp_path, "PID steps")[-1].read_text()
    assert "## Step responses" in page and "| boom | 1 | 15.000 | 12.000 | 21.000 |" in page


def test_report_skips_figures_it_has_no_columns_for(tmp_path: Path) -> None:
    df = sim("pid", "circle", 0.5, model="reduced").drop(columns=["boom_pressure_a_mpa"])
    files = report.write_report(df[["boom_duty", "arm_duty"]], tmp_path, "duty only")
    assert [f.name for f in files] == ["duty.png", "report.md"]
    assert "Not available" in files[-1].read_text()


def test_report_file_reads_a_recording(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RecordingWriter(path) as w:
        w.start({"controller": "pid", "trajectory": "circle", "sample_time_s": "0.001"}, time_ns=0)
        for k in range(300):
            a = (0.3 + 1e-4 * k, 0.9 - 1e-4 * k)
            w.write(
                m.key(m.RigState, "r1"),
                m.encode(m.RigState(m.Time(0, k), k, k * 1e-3, a, (0, 0))),
                k,
            )
            ref = m.Reference(m.Time(0, k), k, (a[0] + 0.01, a[1] - 0.01), (0.0, 0.0), 0.6, 0.5)
            w.write(m.key(m.Reference, "r1"), m.encode(ref), k)
    files = report.report_file(path)
    assert files[-1] == tmp_path / "run_report" / "report.md"
    page = files[-1].read_text()
    assert "| file | run.mcap |" in page and "| joint 2 (arm) | 0.573 |" in page  # 0.01 rad
    for f in files[:-1]:
        assert_picture(f)


def test_compare_on_the_circle_stands_beside_the_paper(tmp_path: Path) -> None:
    result = compare.compare("circle", "sim", tmp_path, duration=2.0)
    assert [f.name for f in result.files] == [
        "compare_joints.png",
        "compare_errors.png",
        "compare_path.png",
        "compare_duty.png",
        "compare.md",
    ]
    for f in result.files[:-1]:
        assert_picture(f)
    t = result.table
    assert list(t.columns) == ["PID", "PID paper", "FPID", "FPID paper", "FN", "FN paper"]
    assert t.loc[("arm", "max_abs_error_deg"), "PID paper"] == 3.0
    assert t.loc[("boom", "p2p_error_deg"), "FPID paper"] == 1.4
    assert t.loc[("arm", "max_reduction_pct"), "FN paper"] == 80.0
    ours = {c: la.metrics(df) for c, df in result.frames.items()}
    assert t.loc[("boom", "max_abs_error_deg"), "FN"] == ours["fn"].loc["boom", "max_abs_error_deg"]
    expected = 100 * (
        1 - ours["fpid"].loc["arm", "p2p_error_deg"] / ours["pid"].loc["arm", "p2p_error_deg"]
    )
    assert t.loc[("arm", "p2p_reduction_pct"), "FPID"] == pytest.approx(expected)
    assert np.isnan(t.loc[("boom", "max_reduction_pct"), "PID"])
    page = result.files[-1].read_text()
    assert "beside the paper's" in page and "| 1.6 |" in page and "by max error: ours" in page
    assert "These runs are 2 s long (--duration); the paper's values are of its whole" in page
    assert "as the paper's Figs 23-25." in page and "| model | full |" in page


def test_lab_compare_prints_its_table_as_lab_sim_prints_metrics(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from lab.cli import app

    out = CliRunner().invoke(app, ["compare", "--duration", "0.5", "--out", str(tmp_path)])
    assert out.exit_code == 0, out.output
    head = next(line for line in out.output.splitlines() if "metric" in line)
    assert all(c in head for c in ("joint", "PID", "PID paper", "FPID", "FN paper"))
    assert "max |e| (deg)" in out.output and str(tmp_path / "compare.md") in out.output


def test_compare_on_steps_shows_ours_and_the_step_responses(tmp_path: Path) -> None:
    result = compare.compare("steps", out_dir=tmp_path, model="reduced", duration=16.0)
    assert "PID paper" not in result.table.columns
    assert all(len(s) == 2 for s in result.steps.values())
    page = result.files[-1].read_text()
    assert (
        "## Step responses" in page
        and "### FN" in page
        and "paper" not in page.split("## Figures")[0]
    )


def test_compare_runs_takes_any_runner(tmp_path: Path) -> None:
    frames = {c: sim(c, "circle", 0.3, model="reduced") for c in compare.CONTROLLERS}
    calls: list[str] = []

    def runner(controller: str) -> pd.DataFrame:
        calls.append(controller)
        return frames[controller]

    result = compare.compare("circle", "lockstep", tmp_path, runner=runner)
    assert calls == ["pid", "fpid", "fn"] and result.mode == "lockstep"
    assert "(lockstep)" in result.files[-1].read_text()


def test_compare_without_a_runner_for_lockstep_is_one_error(tmp_path: Path) -> None:
    with pytest.raises(LabError, match="lockstep"):
        compare.compare("circle", "lockstep", tmp_path)


def test_the_latency_plot_draws_the_loop_s_histograms_against_the_deadline(
    tmp_path: Path,
) -> None:
    df = sim("pid", "circle", 0.5)
    bins = len(HISTOGRAM_EDGES_US) - 1
    latency, step = [0] * bins, [0] * bins
    latency[25], latency[26], step[15] = 400, 100, 500  # about 200-250 us, and 35 us
    loop = {"cycle": {"histograms": {"latency": latency, "step": step, "wake": [0] * bins}}}
    files = report.write_report(df, tmp_path / "out", "PID", loop=loop, deadline_us=800.0)
    assert [f.name for f in files][-2:] == ["latency.png", "report.md"]
    assert_picture(files[-2])
    assert "![latency](latency.png)" in files[-1].read_text()
    assert report.plot_latency({"cycle": {"histograms": {}}}, tmp_path / "x.png", "", None) is None
    assert report.plot_latency(None, tmp_path / "x.png", "", None) is None


def test_captions_cite_the_paper_figures_of_the_trajectory_and_controller() -> None:
    steps, circle = report.captions("steps", ["fpid"]), report.captions("circle", ["fn"])
    assert steps["joints"].endswith("as the paper's Fig. 18.") and "Fig" not in steps["path"]
    assert circle["joints"].endswith("Fig. 22.") and circle["path"].endswith("Fig. 25.")
    assert report.captions("circle", ["pid", "fpid", "fn"])["errors"].endswith("Figs 20-22.")
    assert report.captions("circle", ["mine"])["path"].endswith("Figs 23-25.")
    assert "Fig" not in " ".join(report.captions("prbs", ["pid"]).values())


def test_a_run_report_names_its_traces_by_the_controller(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    df = sim("pid", "circle", 0.5, model="reduced")
    drawn: dict[str, list[str]] = {}
    save = report._save

    def keep(fig: Figure, path: Path) -> Path:  # what each figure's first panel shows
        drawn[path.stem] = fig.axes[0].get_legend_handles_labels()[1]
        return save(fig, path)

    monkeypatch.setattr(report, "_save", keep)
    meta = {"controller": "pid", "trajectory": "circle"}
    page = report.write_report(df, tmp_path, "PID", meta)[-1].read_text()
    assert "Joint angles (encoder) against the reference, as the paper's Fig. 20." in page
    assert drawn["duty"] == ["pid"] and drawn["joints"] == ["reference", "pid"]


def test_the_duty_of_several_runs_is_drawn_a_run_a_row_on_shared_axes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    frames = {c: sim(c, "circle", 0.3, model="reduced") for c in ("pid", "fn")}
    shown: list[Figure] = []
    save = report._save
    monkeypatch.setattr(report, "_save", lambda fig, path: shown.append(fig) or save(fig, path))
    assert report.plot_duty(frames, tmp_path / "duty.png", "duty") is not None
    (fig,) = shown
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["pid: joint 1 (boom)", "pid: joint 2 (arm)", "fn: joint 1 (boom)",
                      "fn: joint 2 (arm)"]  # fmt: skip
    assert all(ax.get_ylim() == (-1.05, 1.05) and len(ax.lines) == 1 for ax in fig.axes)


def test_a_line_breaks_between_trigger_windows_not_at_a_lost_sample() -> None:
    t = np.arange(20_000) * 1e-3
    y = np.sin(t)
    kept = (t < 5) | (t >= 8)  # two windows, 3 s left out between them
    y[123] = np.nan  # a lossy topic lost one sample
    tt, yy = report._envelope(t[kept], y[kept])
    gaps = np.flatnonzero(np.isnan(yy))
    assert len(gaps) == 1 and tt[gaps[0] - 1] < 5 <= 8 <= tt[gaps[0] + 1]
    assert len(yy) <= report.MAX_POINTS + 8  # still an envelope: its points' budget kept
