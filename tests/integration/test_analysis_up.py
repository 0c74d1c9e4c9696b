"""Analysis of real recordings: `lab up` in lockstep, then load, info, report and compare."""

from __future__ import annotations

import json
import sys
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pytest

import lab
from lab.analysis import default_links, frame_from_sim
from lab.core.loop import simulate
from lab.runplan import plan

if TYPE_CHECKING:
    from conftest import Children

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

RUN_TIMEOUT_S = 240.0
PNG = b"\x89PNG\r\n\x1a\n"


def lab_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "lab", *args]


@pytest.fixture(scope="module")
def recording(
    module_children: Children, tmp_path_factory: pytest.TempPathFactory, free_port
) -> Path:  # type: ignore[no-untyped-def]
    path = tmp_path_factory.mktemp("up") / "fn-circle.mcap"
    child = module_children.run(
        lab_cmd(
            "up",
            "-c",
            "fn",
            "-t",
            "circle",
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--record",
            str(path),
            "--rig",
            f"r{uuid.uuid4().hex[:8]}",
            "--listen",
            f"tcp/127.0.0.1:{free_port('127.0.0.1')}",
            "--json",
        )
    )
    assert child.proc.wait(RUN_TIMEOUT_S) == 0, child.stderr_tail()
    return path


def test_load_gives_what_was_published(recording: Path) -> None:
    """The frame of the recording equals the frame of the same run simulated in process."""
    df = lab.load(recording)
    p = plan("fn", "circle", None, 0.5)
    expected = frame_from_sim(
        simulate(p.config.rig, p.controller.make(), p.reference, p.dt), default_links()
    )
    assert len(df) == 501
    for column in (
        "boom_deg",
        "arm_ref_deg",
        "arm_err_deg",
        "boom_duty",
        "arm_pressure_a_mpa",
        "boom_w1",
    ):
        np.testing.assert_array_equal(
            df[column].to_numpy(), expected[column].to_numpy(), err_msg=column
        )
    pd.testing.assert_frame_equal(lab.metrics(df), lab.metrics(expected))


def test_info_json_describes_the_run(children: Children, recording: Path) -> None:
    child = children.run(lab_cmd("info", str(recording), "--json"))
    assert child.proc.wait(60) == 0
    out = json.loads(child.expect("{", 10))
    assert (
        out["samples"] == 501
        and out["run"]["controller"] == "fn"
        and out["run"]["mode"] == "lockstep"
    )
    assert all(t.get("missing", 0) == 0 for t in out["topics"].values())
    assert set(out["metrics"]) == {"boom", "arm"}


def test_report_writes_figures_and_a_page(
    children: Children, recording: Path, tmp_path: Path
) -> None:
    child = children.run(lab_cmd("report", str(recording), "--out", str(tmp_path)))
    assert child.proc.wait(120) == 0, child.stderr_tail()
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) >= 4 and all(p.read_bytes()[:8] == PNG for p in pngs)
    page = (tmp_path / "report.md").read_text()
    assert all(p.name in page for p in pngs)


def test_compare_in_lockstep_runs_each_controller(
    children: Children, tmp_path: Path, free_port
) -> None:  # type: ignore[no-untyped-def]
    child = children.run(
        lab_cmd("compare", "--mode", "lockstep", "--duration", "0.3", "--out", str(tmp_path))
    )
    assert child.proc.wait(3 * RUN_TIMEOUT_S) == 0, child.stderr_tail()
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == [
        "fn-circle.mcap",
        "fpid-circle.mcap",
        "pid-circle.mcap",
    ]
    page = (tmp_path / "compare.md").read_text()
    assert "paper" in page.lower() and "FPID" in page
    assert "| model | full |" in page  # as the in-process page says it
