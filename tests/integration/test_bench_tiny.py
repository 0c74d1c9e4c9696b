"""Bench scripts (pingpong, loop_realtime, campaign_scaling, ...) run on a tiny size, on loopback.

No timing is asserted (the machine is shared): only that the script ran and measured.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # fixtures' types; tests/ is not a package
    from conftest import Children

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("rate", ["1000", "0"])
def test_pingpong_measures_round_trips(children: Children, rate: str) -> None:
    script = str(ROOT / "bench" / "pingpong.py")
    child = children.run([sys.executable, script, "--seconds", "0.5", "--json", "--rate", rate])
    assert child.proc.wait(timeout=120) == 0, child.stderr_tail()
    out = json.loads(child.expect("{", 10.0))
    assert out["round_trips"] > 0
    assert out["p50_us"] > 0
    assert set(out["cpu_share"]) == {"device", "controller"}


def test_pingpong_compares_authenticated_sessions_with_open_ones(children: Children) -> None:
    script = str(ROOT / "bench" / "pingpong.py")
    argv = [sys.executable, script, "--auth", "--repeats", "1", "--seconds", "0.5", "--json"]
    child = children.run(argv)
    assert child.proc.wait(timeout=120) == 0, child.stderr_tail()
    out = json.loads(child.expect("{", 10.0))
    assert [len(runs) for runs in out["runs"].values()] == [1, 1]
    assert all(run["round_trips"] > 0 for runs in out["runs"].values() for run in runs)
    assert out["ratio"]["p50_us"] > 0


@pytest.mark.parametrize("viewer", [[], ["--viewer"]])
def test_loop_realtime_measures_lab_and_its_baselines(
    children: Children, viewer: list[str]
) -> None:
    script = str(ROOT / "bench" / "loop_realtime.py")
    sizes = ["--duration", "1", "--baseline-s", "0.5", "--sample-s", "0.05"]  # /proc: 20 Hz
    child = children.run([sys.executable, script, *sizes, "--json", *viewer])
    assert child.proc.wait(timeout=140) == 0, child.stderr_tail()
    summary = json.loads(child.expect("{", 10.0))["summary"]
    assert summary["lab.loop.samples"] == 1001
    assert summary["pingpong.round_trips"] > 0
    assert {"device", "controller", "recorder"} <= {
        k.rsplit(".", 1)[1] for k in summary if k.startswith("lab.cpu_share.")
    }


def test_run_all_writes_every_table_between_its_markers(children: Children, tmp_path) -> None:
    out = tmp_path / "BENCHMARKS.md"
    out.write_text(
        "# Benchmarks\n\nbefore\n\n<!-- run_all:begin -->\nold\n<!-- run_all:end -->\nafter\n"
    )
    script = str(ROOT / "bench" / "run_all.py")
    child = children.run([sys.executable, script, "--tiny", "--out", str(out)])
    assert child.proc.wait(timeout=280) == 0, child.stderr_tail()
    text = out.read_text()
    assert text.startswith("# Benchmarks\n\nbefore\n\n<!-- run_all:begin -->\n")
    assert text.endswith("<!-- run_all:end -->\nafter\n")
    assert "\nold\n" not in text
    table = [line for line in text.splitlines() if line.startswith("| `")]
    scripts = {line.split("`")[1] for line in table}
    assert scripts == {
        "loop_realtime",
        "loop_lockstep",
        "recorder_rate",
        "fuzzy_speed",
        "sim_speed",
        "load_speed",
        "controller_speed",
    }
    assert all(line.count(" | ") == 4 for line in table)  # script, figure, lab, baseline, ratio


@pytest.mark.parametrize(
    ("figure", "argv"),
    [
        ("encode_values is", ["codec_speed.py", "--calls", "100", "--repeats", "1"]),
        ("full model, baseline", ["rig_substep.py", "--reference-us", "10", "--substeps-us", "50"]),
        ("largest deviation", ["realtime_fidelity.py", "--duration", "1"]),
        (
            "fn (configured)",
            ["identify_tune.py", "--seconds", "6", "--evaluations", "6", "--duration", "1"],
        ),
        ("ns cpu/message", ["record_compression.py", "--minutes", "0.05", "--repeats", "1"]),
        ("launch to exit, recording", ["startup.py", "--pairs", "1", "--duration", "0.1"]),
        ("hung in a zenoh call", ["joins.py", "--rounds", "1", "--sessions", "2"]),
    ],
    ids=[
        "codec_speed",
        "rig_substep",
        "realtime_fidelity",
        "identify_tune",
        "record_compression",
        "startup",
        "joins",
    ],
)
def test_the_other_scripts_run_on_a_tiny_size(
    children: Children, figure: str, argv: list[str]
) -> None:
    child = children.run([sys.executable, str(ROOT / "bench" / argv[0]), *argv[1:]])
    assert figure in child.expect(figure, 240.0)
    assert child.proc.wait(timeout=60) == 0, child.stderr_tail()


@pytest.mark.timeout(240)
def test_view_realtime_measures_the_loop_with_and_without_a_client(children: Children) -> None:
    script = str(ROOT / "bench" / "view_realtime.py")
    child = children.run([sys.executable, script, "--duration", "1", "--json"])
    assert child.proc.wait(timeout=200) == 0, child.stderr_tail()
    out = json.loads(child.expect("{", 10.0))
    assert set(out["late_commands"]) == {"alone", "view"} and len(out["rows"]) == 2
    assert out["client"]["state_messages"] > 0 and out["client"]["channels"] >= 5


def test_campaign_scaling_measures_each_executor(children: Children) -> None:
    script = str(ROOT / "bench" / "campaign_scaling.py")
    argv = [sys.executable, script, "--draws", "1", "--laps", "0.05", "--repeats", "1", "--json"]
    child = children.run(argv)
    line = child.expect("{", 140.0)
    assert child.proc.wait(timeout=60) == 0, child.stderr_tail()
    out = json.loads(line)
    assert out["runs"] == 3 and [len(out[k]) for k in ("serial_s", "cluster_s")] == [1, 1]
    assert [r["what"].split(":")[0] for r in out["rows"]] == [
        "serial, in process",
        "1 worker",
        "2 workers",
        "cluster",
    ]
