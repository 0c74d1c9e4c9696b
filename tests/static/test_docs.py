"""The docs name what exists: each ``test_x.py::test_name`` in the README and BENCHMARKS.md
is a test function of that file (``...`` stands for a shared prefix); each document a
docstring, comment, configuration or doc cites by a path ending in .md is in the repository,
and the model notes the code cites are docs/MODEL.md, with the sections cited."""

from __future__ import annotations

import ast
import io
import re
import tokenize
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.static

ROOT = Path(__file__).resolve().parents[2]
CITED = re.compile(r"`(?:tests/\w+/)?(test_\w+\.py)::(\w+)`")
ELIDED = re.compile(r"`\.\.\.(\w+)`")  # a test named after the one before it, prefix elided
DOCUMENT = re.compile(r"(?<![\w./-])((?:[\w.-]+/)*[\w-]+\.md)\b")  # a relative path to a .md
OUTPUTS = {"report.md", "compare.md"}  # what lab report, compare and campaign write, not docs
MODEL = "docs/MODEL.md"
SECTION = re.compile(
    r'docs/MODEL\.md(?:\'s)?\s+(?:sections?\s+)?(?:(\d+[a-z]?)(?:-(\d+))?\b|"([^"]+)")'
)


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


def prose(path: Path) -> str:
    """The text of a file where it may cite documents: a Python file's docstrings and
    comments, all of a TOML or Markdown file."""
    text = path.read_text()
    if path.suffix != ".py":
        return text
    parts = [t.string for t in tokenize.generate_tokens(io.StringIO(text).readline)]
    parts = [p for p in parts if p.startswith("#")]
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            parts.append(ast.get_docstring(node, clean=False) or "")
    return "\n".join(parts)


def citing_files() -> Iterator[Path]:
    """The files whose prose is checked: code, tests, benchmarks, examples, configurations
    and the docs."""
    for folder in ("lab", "tests", "bench", "examples"):
        yield from sorted((ROOT / folder).rglob("*.py"))
    yield from sorted((ROOT / "lab" / "configs").glob("*.toml"))
    yield from sorted((ROOT / "configs").glob("*.toml"))
    yield from (ROOT / "README.md", ROOT / "BENCHMARKS.md")
    yield from sorted((ROOT / "docs").glob("*.md"))


def missing_documents(text: str, where: Path) -> list[str]:
    """The .md paths ``text`` cites that are neither in the repository (from its root, or
    from ``where``'s folder) nor a command's output."""
    return [
        name
        for name in DOCUMENT.findall(text)
        if name not in OUTPUTS
        and not (ROOT / name).is_file()
        and not (where.parent / name).is_file()
    ]


def foreign_models(text: str) -> list[str]:
    """The citations in ``text`` of a model note by any path but docs/MODEL.md."""
    return [n for n in DOCUMENT.findall(text) if Path(n).name == "MODEL.md" and n != MODEL]


def test_the_checks_find_a_missing_document() -> None:
    here = ROOT / "lab" / "core" / "mmp.py"
    text = "see docs/MODEL.md section 1, BENCHMARKS.md, report.md and shared/design/MODEL.md"
    assert missing_documents(text, here) == ["shared/design/MODEL.md"]
    assert missing_documents("(docs/NOT_THERE.md's table)", here) == ["docs/NOT_THERE.md"]
    assert missing_documents("https://example.org/x/NOT_THERE.md", here) == []
    assert foreign_models("MODEL.md section 4c; docs/MODEL.md") == ["MODEL.md"]
    assert foreign_models("(shared/design/MODEL.md sections 1-3)") == ["shared/design/MODEL.md"]


def test_every_document_cited_exists() -> None:
    missing = {
        (str(path.relative_to(ROOT)), name)
        for path in citing_files()
        for name in missing_documents(prose(path), path)
    }
    assert not missing, sorted(missing)


def test_the_model_notes_cited_are_docs_model_md() -> None:
    assert (ROOT / MODEL).is_file()
    files = [p for p in sorted((ROOT / "lab").rglob("*")) if p.is_file() and p.suffix != ".pyc"]
    foreign = [
        f"{path.relative_to(ROOT)}: {name}"
        for path in [*files, ROOT / "README.md"]
        for name in foreign_models(path.read_text(errors="replace"))
    ]
    assert not foreign, foreign


def missing_sections(text: str) -> list[str]:
    """The sections of docs/MODEL.md that ``text`` cites (by number, or by title in quotes)
    and that it does not have."""
    headings = re.findall(r"^#{2,3} (.+)$", (ROOT / MODEL).read_text(), flags=re.MULTILINE)
    numbers = {h.split(".")[0] for h in headings if re.match(r"\d+[a-z]?\. ", h)}
    titles = {re.sub(r"^\d+[a-z]?\. ", "", h) for h in headings}
    missing = []
    for first, last, title in SECTION.findall(text):
        if title:
            missing += [title] if title not in titles else []
        else:
            missing += [n for n in (first, last) if n and n not in numbers]
    return missing


def test_the_checks_find_a_missing_section() -> None:
    assert missing_sections('docs/MODEL.md sections 1-3, 4c and "Reduced-order default"') == []
    assert missing_sections("(docs/MODEL.md section 9; docs/MODEL.md 4z)") == ["9", "4z"]
    assert missing_sections('docs/MODEL.md "No such section"') == ["No such section"]


def test_the_sections_cited_exist() -> None:
    missing = [
        f"{path.relative_to(ROOT)}: {section}"
        for path in citing_files()
        if path != Path(__file__).resolve()  # its checks cite missing sections on purpose
        for section in missing_sections(path.read_text())
    ]
    assert not missing, missing


def rig_keys(table: dict[str, object]) -> Iterator[str]:
    for key, value in table.items():
        yield from rig_keys(value) if isinstance(value, dict) else (key,)


def test_every_rig_value_is_in_docs_model_md() -> None:
    """Each [rig] key of the default configuration has its row (unit, source) there."""
    doc = (ROOT / MODEL).read_text()
    rig = tomllib.loads((ROOT / "lab" / "configs" / "default.toml").read_text())["rig"]
    absent = [k for k in rig_keys(rig) if not re.search(rf"`(?:\w+\.)?{k}`", doc)]
    assert not absent, absent
