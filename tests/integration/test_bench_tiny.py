"""bench/pingpong.py runs on a tiny size: two zenoh processes on loopback exchange round trips.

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


def test_loop_realtime_measures_lab_and_its_baselines(children: Children) -> None:
    script = str(ROOT / "bench" / "loop_realtime.py")
    child = children.run(
        [sys.executable, script, "--duration", "1", "--baseline-s", "0.5", "--json"]
    )
    assert child.proc.wait(timeout=140) == 0, child.stderr_tail()
    summary = json.loads(child.expect("{", 10.0))["summary"]
    assert summary["lab.loop.samples"] == 1001
    assert summary["pingpong.round_trips"] > 0
    assert {"device", "controller", "recorder"} <= {
        k.rsplit(".", 1)[1] for k in summary if k.startswith("lab.cpu_share.")
    }
