"""`lab campaign` and `lab tune` on a local pool and on a Dask cluster (a `dask scheduler`
and two `dask worker` processes on loopback): the same table and the same gains wherever
they run, a worker killed mid-campaign, a campaign interrupted and resumed, and a worker
that runs another lab refused by name."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd
import pytest

import lab

if TYPE_CHECKING:
    from conftest import Child, Children

pytestmark = [pytest.mark.integration, pytest.mark.timeout(900)]

RUN_TIMEOUT_S = 600.0
DASK = str(Path(sys.executable).with_name("dask"))
CAMPAIGN = """
[campaign]
seed = 7
reference = "fn"

[axes]
controller = ["pid", "fpid", "fn"]
"trajectory.circle.laps" = [1.0]

[draws]
count = 6

[draws.parameters]
"rig.mmp.coulomb_n_m" = { distribution = "uniform", relative = 0.2 }
"rig.mmp.displacement_m3_rad" = { distribution = "normal", relative = 0.05 }
"""
RUNS = 18


def until(
    condition: Callable[[], bool], what: str, child: Child, timeout: float = RUN_TIMEOUT_S
) -> None:
    """Wait for ``condition`` (a file's contents), polled while ``child`` runs; AssertionError
    if it exits first or after ``timeout``."""
    end = time.monotonic() + timeout
    while not condition():
        if child.proc.poll() is not None:
            raise AssertionError(
                f"no {what}: exited {child.proc.returncode}, {child.stderr_tail()}"
            )
        if time.monotonic() > end:
            raise AssertionError(f"no {what} within {timeout} s")
        time.sleep(0.02)


def rows_in(folder: Path) -> int:
    path = folder / "rows.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0


def start(children: Children, argv: list[str], env: dict[str, str] | None = None) -> Child:
    """A dask process with its log on stdout (where Child reads lines), ``env`` set for it."""
    assigned = [f"{k}={shlex.quote(v)}" for k, v in (env or {}).items()]
    return children.run(["sh", "-c", " ".join(["exec", "env", *assigned, *argv, "2>&1"])])


def cluster(children: Children, workers: int, env: dict[str, str] | None = None):
    """A scheduler on loopback and ``workers`` single-threaded workers without nannies (a
    killed worker stays dead); the scheduler's address and the workers' children."""
    scheduler = start(
        children, [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
    )
    address = scheduler.expect("Scheduler at:", 120).split("Scheduler at:")[1].strip()
    argv = [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
    started = [start(children, [*argv, "--host", "127.0.0.1"], env) for _ in range(workers)]
    for w in started:
        w.expect("Registered to:", 120)
    return address, started


@pytest.fixture(scope="module")
def dask_cluster(module_children: Children) -> tuple[str, list[Child]]:
    return cluster(module_children, 2)


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("campaign") / "grid.toml"
    path.write_text(CAMPAIGN)
    return path


def lab_campaign(children: Children, file: Path, out: Path, *options: str) -> Child:
    return children.run(
        [sys.executable, "-m", "lab", "campaign", str(file), "--out", str(out), *options]
    )


def finished(child: Child) -> None:
    assert child.proc.wait(RUN_TIMEOUT_S) == 0, child.stderr_tail()


@pytest.fixture(scope="module")
def local(module_children: Children, campaign_file: Path) -> Iterator[Path]:
    out = campaign_file.parent / "local"
    finished(lab_campaign(module_children, campaign_file, out, "--workers", "2"))
    yield out


def test_local_and_cluster_give_the_same_table_bit_for_bit(
    children: Children, campaign_file: Path, local: Path, dask_cluster: tuple[str, list[Child]]
) -> None:
    out = campaign_file.parent / "cluster"
    child = lab_campaign(children, campaign_file, out, "--cluster", dask_cluster[0])
    line = child.expect("runs (", RUN_TIMEOUT_S)
    finished(child)
    assert f"on cluster {dask_cluster[0]}" in line
    mine, theirs = lab.load_campaign(local), lab.load_campaign(out)
    assert len(mine) == RUNS and list(mine["run"]) == list(range(RUNS))
    pd.testing.assert_frame_equal(mine, theirs, check_exact=True)
    assert (local / "runs.csv").read_bytes() == (out / "runs.csv").read_bytes()
    assert mine["failed"].eq("").all() and mine["boom_max_abs_error_deg"].gt(0).all()


def test_a_worker_killed_mid_campaign_loses_no_row_and_doubles_none(
    module_children: Children, campaign_file: Path, local: Path
) -> None:
    address, (victim, survivor) = cluster(module_children, 2)
    out = campaign_file.parent / "killed"
    child = lab_campaign(module_children, campaign_file, out, "--cluster", address)
    until(lambda: rows_in(out) >= 2, "first rows", child)
    assert rows_in(out) < RUNS
    os.kill(victim.pid, signal.SIGKILL)
    finished(child)
    assert victim.proc.wait(60) == -signal.SIGKILL and survivor.proc.poll() is None
    runs = [json.loads(x)["run"] for x in (out / "rows.jsonl").read_text().splitlines()]
    assert sorted(runs) == list(range(RUNS))
    pd.testing.assert_frame_equal(
        lab.load_campaign(out), lab.load_campaign(local), check_exact=True
    )


def test_an_interrupted_campaign_resumes_to_the_uninterrupted_table(
    children: Children, campaign_file: Path, local: Path
) -> None:
    out = campaign_file.parent / "interrupted"
    child = lab_campaign(children, campaign_file, out, "--workers", "2")
    until(lambda: rows_in(out) >= 3, "first rows", child)
    os.killpg(child.pid, signal.SIGINT)  # Ctrl-C reaches the terminal's whole group
    assert child.proc.wait(RUN_TIMEOUT_S) == 130
    assert "lab: interrupted" in child.stderr_tail()
    kept = rows_in(out)
    assert 3 <= kept < RUNS and not (out / "runs.parquet").exists()
    again = lab_campaign(children, campaign_file, out, "--workers", "2")
    line = again.expect("runs (", RUN_TIMEOUT_S)
    finished(again)
    assert f"({RUNS - kept} run now" in line
    pd.testing.assert_frame_equal(
        lab.load_campaign(out), lab.load_campaign(local), check_exact=True
    )


def test_a_worker_with_another_lab_is_refused_by_name(
    children: Children, campaign_file: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "site"
    shutil.copytree(Path(lab.__file__).parent, copy / "lab")
    with open(copy / "lab" / "core" / "pid.py", "a") as f:
        f.write("# another lab\n")
    address, _ = cluster(children, 1, {"PYTHONPATH": str(copy)})
    child = lab_campaign(children, campaign_file, tmp_path / "out", "--cluster", address)
    assert child.proc.wait(RUN_TIMEOUT_S) == 2
    tail = child.stderr_tail()
    assert f"lab: --cluster {address}: worker tcp://127.0.0.1:" in tail
    assert f"from {copy / 'lab'}" in tail and "install the same lab on every worker" in tail
    assert "Traceback" not in tail and not (tmp_path / "out" / "rows.jsonl").exists()


def tuned(children: Children, *where: str) -> dict[str, object]:
    argv = [sys.executable, "-m", "lab", "tune", "-c", "fpid", "--model", "reduced"]
    child = children.run([*argv, "--evaluations", "16", "--seed", "5", *where, "--json"])
    line = child.expect('"tuned"', RUN_TIMEOUT_S)
    finished(child)
    return dict(json.loads(line))


def test_lab_tune_finds_the_same_gains_in_one_process_a_pool_and_a_cluster(
    children: Children, dask_cluster: tuple[str, list[Child]]
) -> None:
    alone, pooled = tuned(children, "--workers", "1"), tuned(children, "--workers", "2")
    clustered = tuned(children, "--cluster", dask_cluster[0])
    assert alone["workers"] == 1 and pooled["workers"] == 2
    assert clustered["cluster"] == dask_cluster[0]
    for other in (pooled, clustered):
        assert other["tuned"] == alone["tuned"] and other["evaluations"] == alone["evaluations"]
        assert other["after"] == alone["after"]
