"""`lab up --view [PORT]` and `lab view` options through typer's CliRunner (no processes)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from lab.cli import app

runner = CliRunner()


@pytest.mark.parametrize(
    "args", [["--view"], ["--view", "9000"], ["--view=9000"], ["--only", "nobody", "--view"]]
)
def test_up_takes_view_with_or_without_a_port(args: list[str]) -> None:
    result = runner.invoke(app, ["up", *args, "--only", "nobody", "--no-record"])
    assert result.exit_code == 2
    assert "--only: nobody is not a daemon of this run" in result.output  # parsed past --view


@pytest.mark.parametrize(
    ("args", "needle"),
    [(["up", "--view", "70000"], "--view"), (["view", "--port", "-1"], "--port")],
)
def test_a_port_out_of_range_is_a_usage_error(args: list[str], needle: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert result.output.startswith(f"lab: Invalid value for '{needle}'"), result.output
    assert result.output.count("\n") == 1
