"""The tree passes its own tools: ruff (lint and format) and import-linter's contracts.

Each tool runs from the environment the tests run in, over this checkout (its ``lab``
first on the path, so that an installed copy is not what gets checked).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def run_tool(*argv: str) -> subprocess.CompletedProcess[str]:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    return subprocess.run(
        [str(BIN / argv[0]), *argv[1:]], cwd=ROOT, env=env, capture_output=True, text=True
    )


def test_ruff_finds_nothing() -> None:
    result = run_tool("ruff", "check", "--no-cache", ".")
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_format_changes_nothing() -> None:
    result = run_tool("ruff", "format", "--no-cache", "--check", ".")
    assert result.returncode == 0, result.stdout + result.stderr


def test_import_contracts_are_kept() -> None:
    result = run_tool("lint-imports", "--no-cache")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


def test_test_modules_have_names_of_their_own() -> None:
    """pytest imports each test folder's modules by their bare name (no packages): two of one
    name stop the whole suite at collection, which a run of one folder does not show."""
    names: dict[str, list[str]] = {}
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        names.setdefault(path.name, []).append(str(path.relative_to(ROOT)))
    twice = {n: p for n, p in names.items() if len(p) > 1}
    assert not twice, twice
