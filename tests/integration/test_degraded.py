"""A realtime run that ran to its end but missed its deadlines says so: exit 0, and the
summary and ``--json`` carry a ``degraded`` verdict with its reasons; `lab info` shows the
watchdog's trips. The run is degraded on
purpose, by a controller that sleeps past the deadline, never by timing the host."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from collections.abc import Callable

    from conftest import Children

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

RUN_TIMEOUT_S = 180.0
STALLING = '''
import time

import numpy as np

import lab


class Stalling(lab.Controller):
    """Zero duty; every 10th step 1.5 ms late, and once 40 ms (the watchdog's is 20 ms)."""

    name = "stalling"

    def reset(self, duty0: np.ndarray) -> None:
        self.k = 0

    def step(self, measured_deg, reference_deg, dt):
        self.k += 1
        if self.k == 1500:
            time.sleep(0.04)
        elif self.k % 10 == 0:
            time.sleep(0.0015)
        return np.zeros(2)
'''


def test_a_run_that_missed_its_deadlines_is_reported_degraded(
    children: Children, tmp_path: Path, free_port: Callable[[str], int], rig: str
) -> None:
    path = tmp_path / "stalling.py"
    path.write_text(STALLING)
    config = tmp_path / "patient.toml"  # its stalls never hand the run to the fallback
    config.write_text("[run]\nstep_budget = 1000.0\n")

    def up(*args: str) -> list[str]:
        endpoint = f"tcp/127.0.0.1:{free_port('127.0.0.1')}"
        argv = [sys.executable, "-m", "lab", "up", "--rig", rig, "--listen", endpoint]
        argv += ["--config", str(config), "-c", f"{path}:Stalling", "--duration", "3"]
        return [*argv, *args]

    child = children.run(up("--no-record", "--json"))
    line = child.expect("{", RUN_TIMEOUT_S)
    assert child.proc.wait(RUN_TIMEOUT_S) == 0, child.stderr_tail()
    out = json.loads(line)
    late, watchdog = out["degraded"][0], out["degraded"][1]
    assert f"of {out['loop']['samples']} commands late" in late
    assert "degraded_late_share 5%" in late
    assert watchdog.startswith("the watchdog zeroed the PWM") and "no command for 20 ms" in watchdog
    assert out["loop"]["late_commands"] / out["loop"]["samples"] > 0.05
    recording = tmp_path / "stalled.mcap"
    text = children.run(up("--record", str(recording)))
    assert text.proc.wait(RUN_TIMEOUT_S) == 0
    tail = text.stderr_tail()
    assert "lab: degraded run, its figures are not representative:" in tail
    assert "Try lab latency" in tail and "--mode lockstep" in tail
    info = children.run([sys.executable, "-m", "lab", "info", str(recording)])
    line = info.expect("watchdog: the device zeroed the PWM after", RUN_TIMEOUT_S)
    assert "ms without a command" in line and info.proc.wait(RUN_TIMEOUT_S) == 0
