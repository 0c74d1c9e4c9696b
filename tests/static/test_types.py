"""The public API type-checks as users write against it, and stays light to import.

mypy (--strict, errors reported only in the files named) checks ``typed_api.py`` (a user's
controllers, ``lab.sim``, ``lab.compare``, ``lab.load``), ``lab/api.py``,
``lab/core/control.py`` and ``lab/__init__.py``, and must find nothing there; in the same
run it must find each misuse of :data:`MISUSE` at its line, so the API's types are not Any.
pandas has no stubs here: its values are Any to the checker.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[2]
CHECKED = ["tests/static/typed_api.py", "lab/api.py", "lab/core/control.py", "lab/__init__.py"]
CONFIG = """\
[mypy]
strict = True
follow_imports = silent
[mypy-pandas.*]
ignore_missing_imports = True
"""
MISUSE = """\
import lab

run = lab.sim("fpid", duration="1.0")  # E: arg-type
run.frames  # E: attr-defined
count: int = run.controller  # E: assignment
lab.compare(["pid"], trajectory=3)  # E: arg-type
lab.Parameter("kp", "V/deg", default=[1.0])  # E: arg-type


class Bad(lab.Controller):
    def step(self, measured_deg: float) -> float:  # E: override
        return measured_deg
"""
ERROR = re.compile(r"^(?P<file>[^:\n]+):(?P<line>\d+): error: .*\[(?P<code>[a-z-]+)\]$", re.M)


@pytest.fixture(scope="module")
def mypy(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess[str], Path]:
    """One mypy run over CHECKED and the misuse file; the run, and the misuse file."""
    tmp = tmp_path_factory.mktemp("mypy")
    (tmp / "mypy.ini").write_text(CONFIG)
    wrong = tmp / "wrong_api.py"
    wrong.write_text(MISUSE)
    env = {**os.environ, "MYPYPATH": str(ROOT)}  # this checkout's lab, not an installed one
    argv = ["--config-file", str(tmp / "mypy.ini"), "--cache-dir", str(tmp / "cache")]
    result = subprocess.run(
        [sys.executable, "-m", "mypy", *argv, *CHECKED, str(wrong)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
    )
    return result, wrong


def test_the_public_api_and_its_use_type_check(
    mypy: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    result, wrong = mypy
    assert result.returncode == 1 and not result.stderr, result.stdout + result.stderr  # 2: crash
    ours = [m.group(0) for m in ERROR.finditer(result.stdout) if m["file"] != str(wrong)]
    assert not ours, "\n".join(ours)


def test_the_checker_finds_each_misuse_of_the_api(
    mypy: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    result, wrong = mypy
    expected = {
        (n, line.split("# E: ")[1])
        for n, line in enumerate(MISUSE.splitlines(), 1)
        if "# E: " in line
    }
    found = {
        (int(m["line"]), m["code"])
        for m in ERROR.finditer(result.stdout)
        if m["file"] == str(wrong)
    }
    assert found == expected, result.stdout


def test_import_lab_loads_neither_numba_nor_pandas() -> None:
    child = (
        "import sys, lab\n"
        "missing = [n for n in lab.__all__ if n not in dir(lab)]\n"
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'numba', 'pandas'})\n"
        "print(missing, heavy)\n"
    )
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    out = subprocess.run(
        [sys.executable, "-c", child], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[] []"
