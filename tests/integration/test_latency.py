"""`lab latency`: the bare tick and the bare zenoh ping-pong on the loop pair's CPUs, the
host's steal, and a verdict whose exit code scripts can read."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

TIMEOUT_S = 120.0


def lab_latency(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lab", "latency", *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )


def test_it_measures_both_limits_at_the_run_s_sample_time(tmp_path: Path) -> None:
    half = tmp_path / "2khz.toml"
    half.write_text("[run]\nsample_time_s = 0.0005\n")
    done = lab_latency("--duration", "0.5", "--config", str(half), "--json")
    out = json.loads(done.stdout)
    assert done.returncode == (0 if out["holds"] else 1), done.stderr
    assert out["sample_time_s"] == 0.0005 and out["deadline_us"] == pytest.approx(400.0)
    assert out["holds"] == (out["reasons"] == [])
    tick, pingpong = out["tick"], out["pingpong"]
    assert tick["wakes"] >= 900 and pingpong["rate_hz"] == 2000.0  # 0.5 s at 2 kHz, about
    assert 0 < pingpong["p50_us"] <= pingpong["p99_us"] <= pingpong["max_us"]
    assert 0 <= pingpong["over_deadline"] <= 1 and 0 <= tick["p50_us"] <= tick["p99_us"]
    assert out["host_steal"] is None or 0 <= out["host_steal"] < 1
    placed = out["placements"]  # the config's first, then the others tried
    assert [(p["cpus"], p["realtime_priority"]) for p in placed] == [
        ("auto", 0),
        ("none", 0),
        ("auto", 50),
    ]
    assert placed[0]["over_deadline"] == pingpong["over_deadline"]
    assert placed[1]["loop_cpus"] is None
    assert placed[0]["priority_applied"] and placed[1]["priority_applied"]  # no SCHED_FIFO
    measured = [p for p in placed if p["priority_applied"]]
    best = min(measured, key=lambda p: (p["over_deadline"], p["p99_us"]))
    assert out["suggested"] == {k: best[k] for k in ("cpus", "realtime_priority")}


def test_its_text_ends_in_one_verdict_line() -> None:
    done = lab_latency("--duration", "0.3")
    lines = done.stdout.strip().splitlines()
    assert lines[0].startswith("tick every 1 ms") and lines[1].startswith("zenoh ping-pong")
    assert lines[2].startswith('ping-pong by placement, over the deadline / p99: cpus "auto", ')
    assert lines[3].startswith("measured best: [run] cpus = ")
    verdict = "this host holds T = 1 ms with margin"
    assert (
        lines[-1] == verdict if done.returncode == 0 else lines[-1].startswith("this host does not")
    )


def test_a_bad_config_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nsample_time_s = -1\n")
    done = lab_latency("--config", str(bad))
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "sample_time_s" in done.stderr
