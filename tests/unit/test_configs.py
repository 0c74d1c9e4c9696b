"""Every run configuration in configs/ runs as its header says, through `lab sim` in process;
every campaign there loads (each of its runs planned) as its header says.

Each file's header has a ``# Run: lab ...`` line naming the file; its options are given to
`lab sim` with ``--duration 1 --json`` (every verb that takes a config takes sim's options).
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lab.cli import app

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
CAMPAIGNS = sorted(p for p in CONFIGS.glob("*.toml") if "[campaign]" in p.read_text())
FILES = sorted(p for p in CONFIGS.iterdir() if p.suffix in (".toml", ".csv") and p not in CAMPAIGNS)
SIM_OPTIONS = {"--controller", "-c", "--trajectory", "-t", "--model", "--config"}


def documented_options(path: Path) -> list[str]:
    """The options of the ``# Run: lab VERB ...`` line of ``path``'s header that `lab sim` takes."""
    runs = [line for line in path.read_text().splitlines() if line.startswith("# Run: lab ")]
    assert runs, f"{path.name}: no '# Run: lab ...' line in its header"
    args = shlex.split(runs[0].removeprefix("# Run: lab "))[1:]
    option = "--config" if path.suffix == ".toml" else "--trajectory"
    named = [args[i + 1] for i, word in enumerate(args[:-1]) if word == option]
    assert named == [f"configs/{path.name}"], f"{path.name}: its command misses {option}"
    return [w for i, word in enumerate(args[:-1]) if word in SIM_OPTIONS for w in args[i : i + 2]]


def test_configs_holds_at_least_four_run_configurations_and_the_example_paths() -> None:
    assert len([p for p in FILES if p.suffix == ".toml"]) >= 4
    assert {"joint_ramps.csv", "square_xy.csv"} <= {p.name for p in FILES}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_each_file_runs_as_documented(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # the headers name their files relative to the checkout
    args = ["sim", *documented_options(path), "--duration", "1", "--json"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, f"lab {shlex.join(args)}: {result.output}"
    out = json.loads(result.stdout)
    assert set(out["metrics"]) == {"boom", "arm"}
    assert all(v >= 0 for m in out["metrics"].values() for v in m.values())


@pytest.mark.parametrize("path", CAMPAIGNS, ids=lambda p: p.name)
def test_each_campaign_loads_as_documented(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lab.campaign import spec

    monkeypatch.chdir(ROOT)
    assert f"# Run: lab campaign configs/{path.name}" in path.read_text()
    c = spec.load(path.relative_to(ROOT))
    grid = 1
    for values in c.axes.values():
        grid *= len(values)
    assert len(c.runs) == grid * max(c.count, 1) * c.repetitions
