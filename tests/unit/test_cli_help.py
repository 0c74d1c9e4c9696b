"""The help texts read as written on an 80-column terminal, as a user's has them: every
description whole (no word cut, nothing elided, brackets kept), flags without a value,
values named as click names them, usage lines naming arguments as their descriptions do."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from lab.cli import app

runner = CliRunner()
WIDTH = 80
_BOX = "│╭╮╰╯─"


def _commands(command: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    yield path, command
    for name, sub in getattr(command, "commands", {}).items():
        yield from _commands(sub, (*path, name))


COMMANDS = dict(_commands(typer.main.get_command(app)))


def _help(path: tuple[str, ...]) -> str:
    result = runner.invoke(app, [*path, "--help"], terminal_width=WIDTH, env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    return result.output


def _words(text: str | None) -> list[str]:
    return (text or "").split()


def _row(output: str, key: str, first_word: str) -> tuple[str, list[str]]:
    """The panel row of ``key`` (an option, argument or command) whose description starts
    with ``first_word``: the text left of the description, and the description's words
    over its wrapped lines."""
    lines = output.splitlines()
    pattern = re.compile(rf"^│\s*\*?\s*(\S+\s+)*?{re.escape(key)}\b.*?\s{re.escape(first_word)}")
    at = next(i for i, line in enumerate(lines) if pattern.search(line))
    column = lines[at].index(f" {first_word}", lines[at].index(key) + len(key)) + 1
    left, words = lines[at][:column].strip(_BOX + " "), lines[at][column:].rstrip(_BOX).split()
    for line in lines[at + 1 :]:
        if not line.startswith("│") or line[:column].strip(_BOX + " "):
            break
        words.extend(line[column:].rstrip(_BOX).split())
    return left, words


@pytest.mark.parametrize("path", list(COMMANDS), ids=lambda p: " ".join(p) or "lab")
def test_help_reads_whole_at_80_columns(path: tuple[str, ...]) -> None:
    command = COMMANDS[path]
    out = _help(path)
    assert len(max(out.splitlines(), key=len)) <= WIDTH
    assert "…" not in out, out  # rich elides what does not fit
    assert not re.search(r"<(bool|str|int|float|path|list)\b|\brange>", out), out
    usage = next(line for line in out.splitlines() if "Usage:" in line)
    assert "{" not in usage, usage
    # the description under the usage line: every paragraph, joined as written
    body = " ".join(_words(out.split("╭")[0].split("Usage:")[1]))
    for paragraph in re.split(r"\n\s*\n", command.help or ""):
        assert " ".join(_words(paragraph)) in body, out
    for param in command.params:
        written = _words(getattr(param, "help", None))
        if not written:
            continue
        longs = [o for o in param.opts if o.startswith("--")]
        left, shown = _row(out, longs[0] if longs else param.name.upper(), written[0])
        assert shown[: len(written)] == written, (left, shown)
        if getattr(param, "is_flag", False):
            assert left.split()[-1].startswith("-"), left  # a flag shows no value
    for name, sub in getattr(command, "commands", {}).items():
        written = _words(re.split(r"\n\s*\n", sub.help or "")[0])
        left, shown = _row(out, name, written[0])
        assert shown[: len(written)] == written, (left, shown)


def test_a_bad_value_is_named_without_the_validator_s_prefix() -> None:
    result = runner.invoke(app, ["up", "--mode", "fast"])
    assert result.exit_code == 2
    assert "Value error" not in result.output
    assert "'fast' is not one of 'lockstep', 'realtime'" in result.output
