"""examples/plugin: a pip-installed package adds a controller through the entry-point group
lab.controllers, found by name as the built-ins are, with no file path given."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PIP_S = 300.0


def test_an_installed_plugin_is_found_by_name(tmp_path: Path) -> None:
    target = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps"]  # its build backend too
    subprocess.run(
        [*pip, "--target", str(target), str(ROOT / "examples" / "plugin")],
        check=True,
        timeout=PIP_S,
        cwd=tmp_path,
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), str(ROOT)]))
    lab = [sys.executable, "-m", "lab"]

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [*lab, *args], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=PIP_S
        )

    listed = run("controllers", "--json")
    assert listed.returncode == 0, listed.stderr
    found = {c["name"]: c for c in json.loads(listed.stdout)}
    assert found["bang_bang"]["origin"].startswith("entry point of lab-example-plugin")
    assert {"pid", "fpid", "fn"} <= set(found)
    sim = run("sim", "--controller", "bang_bang", "--duration", "2", "--json")
    assert sim.returncode == 0, sim.stderr
    assert json.loads(sim.stdout)["controller"] == "bang_bang"
    without = subprocess.run(
        [*lab, "sim", "--controller", "bang_bang", "--duration", "1"],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=PIP_S,
    )
    assert without.returncode == 2 and "unknown controller 'bang_bang'" in without.stderr
