"""What must work without loading zenoh: configuration, run plans, and all of `lab sim`.

A fresh interpreter runs the typer app in process, then reports whether zenoh was loaded.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[2]
CHILD = """
import json, sys
import lab.bus, lab.bus.config, lab.config, lab.runplan
from typer.testing import CliRunner
from lab.cli import app
result = CliRunner().invoke(app, ["sim", "--duration", "0.01", "--json"])
print(json.dumps({
    "exit_code": result.exit_code,
    "metrics": sorted(json.loads(result.stdout)["metrics"]) if result.exit_code == 0 else None,
    "zenoh": sorted(m for m in sys.modules if m.split(".")[0] == "zenoh"),
}))
"""


def test_lab_sim_in_process_never_loads_zenoh() -> None:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    child = subprocess.run(
        [sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert child.returncode == 0, child.stderr
    report = json.loads(child.stdout)
    assert report["exit_code"] == 0 and report["metrics"] == ["arm", "boom"]
    assert report["zenoh"] == []
