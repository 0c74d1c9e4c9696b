"""The README's worked example is what `lab up` prints today: each of its lines has the shape
(the words, with any number in its place) of the line the printers make now."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lab.cli.tables import loop_lines, print_run, recorded_line
from lab.core.metrics import JointMetrics
from lab.outcome import RunSummary

README = Path(__file__).resolve().parents[2] / "README.md"
NUMBER = re.compile(r"\d+(\.\d+)?")


def shape(line: str) -> str:
    """``line`` with every number as N and runs of spaces as one: its words and layout."""
    return re.sub(r" +", " ", NUMBER.sub("N", line)).strip()


def example() -> list[str]:
    """The lines `lab up --controller fpid` prints in the README's worked example."""
    text = README.read_text()
    start = text.index("$ lab up --controller fpid\n")
    block = text[start : text.index("```", start)].splitlines()[1:]
    return [line for line in block if line.strip()]


def printed(capsys: pytest.CaptureFixture[str]) -> list[str]:
    """What the printers of `lab up` give for a realtime run with every loop figure."""
    metrics = {j: JointMetrics(0.479, 0.154, 4.839, 0.801) for j in ("boom", "arm")}
    print_run(RunSummary("fpid", "circle", "full", "realtime", 40001, 40.0, 41.03, metrics))
    stages = ("state_transport", "controller", "command_transport")
    loop = {
        "samples": 40001,
        "late_commands": 49,
        "missing_commands": 16,
        "latency_p50_us": 274.0,
        "latency_p99_us": 429.0,
        "host_steal": 0.0,
        "path": {f"{s}_{q}_us": 100.0 for s in stages for q in ("p50", "p99")},
        "cycle": {
            f"{n}_{q}_us": 50.0 for n in ("wake", "period", "step") for q in ("p50", "p99", "max")
        },
    }
    lines = capsys.readouterr().out.splitlines() + loop_lines(loop)
    path = "recordings/20261222-121651-fpid-circle.mcap"  # the default name: stamp, run
    lines.append(recorded_line(path, [path], 24, None))
    return [line for line in lines if line.strip()]


def test_the_worked_example_has_the_shape_of_what_lab_up_prints(
    capsys: pytest.CaptureFixture[str],
) -> None:
    readme = [shape(line) for line in example()]
    now = [shape(line) for line in printed(capsys)]
    assert readme == now
