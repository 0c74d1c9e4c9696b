"""The help texts say what they were written to say: typer's rich markup would take
``[record]`` for a style and drop it, so such brackets are escaped."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from lab.cli import app

runner = CliRunner()


@pytest.mark.parametrize(
    ("args", "shown"),
    [
        (["--help"], "[bus.tls] table"),
        (["identify", "--help"], "[rig.reduced] per joint"),
        (["up", "--help"], "[record]"),
    ],
)
def test_bracketed_config_names_survive_in_the_help(args: list[str], shown: str) -> None:
    result = runner.invoke(app, args, terminal_width=200)
    assert result.exit_code == 0, result.output
    assert shown in " ".join(result.output.replace("│", " ").split())
