"""`lab up --view [PORT]` and `lab view` options through typer's CliRunner (no processes)."""

from __future__ import annotations

from pathlib import Path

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


def test_status_prints_the_loop_so_far_from_the_device_s_progress() -> None:
    from lab.cli.tables import loop_so_far

    shown = {"samples": 12000, "late_commands": 30, "latency_p99_us": 410.0}
    assert loop_so_far(shown) == (
        "loop so far: 12000 samples, 30 late commands (0.2%), state->command p99 410 us"
    )
    assert loop_so_far({"samples": 0, "late_commands": 0, "latency_p99_us": None}) == (
        "loop so far: 0 samples, 0 late commands"
    )


def test_viewers_with_no_run_going_exit_1_as_operators_do(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import socket

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    with socket.socket() as s:  # a port nothing listens on once closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result = CliRunner().invoke(app, ["status", "--connect", f"tcp/127.0.0.1:{port}"])
    assert result.exit_code == 1
    assert f"no lab hub for viewers at tcp/127.0.0.1:{port} (is a run going?" in result.output
