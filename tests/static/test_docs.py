"""The docs name tests that exist: each ``test_x.py::test_name`` in the README and
BENCHMARKS.md is a test function of that file (``...`` stands for a shared prefix)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[2]
CITED = re.compile(r"`(?:tests/\w+/)?(test_\w+\.py)::(\w+)`")
ELIDED = re.compile(r"`\.\.\.(\w+)`")  # a test named after the one before it, prefix elided


def functions_of(name: str) -> set[str]:
    files = list((ROOT / "tests").rglob(name))
    assert len(files) == 1, f"{name}: {len(files)} files"
    tree = ast.parse(files[0].read_text())
    return {
        n.name for n in tree.body if isinstance(n, ast.FunctionDef) and n.name.startswith("test")
    }


@pytest.mark.parametrize("doc", ["README.md", "BENCHMARKS.md"])
def test_every_test_the_docs_cite_exists(doc: str) -> None:
    missing = []
    for line in (ROOT / doc).read_text().splitlines():
        for file, name in CITED.findall(line):
            known = functions_of(file)
            if name not in known:
                missing.append(f"{file}::{name}")
            for tail in ELIDED.findall(line):
                if not any(t.endswith(tail) for t in known):
                    missing.append(f"{file}::...{tail}")
    assert not missing, missing
