"""Option types the commands share; every choice is derived from where lab defines it."""

from __future__ import annotations

import enum
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, get_args, get_type_hints

import typer

from lab.core.messages import DAEMONS
from lab.core.rig import RigParams
from lab.recording.writer import COMPRESSIONS
from lab.runplan import MODES, RunOptions


def _choices(name: str, values: Iterable[str]) -> type[enum.StrEnum]:
    """A StrEnum whose members are ``values`` (a member's name is its value)."""
    return enum.StrEnum(name, [(v, v) for v in values])


ModelName = _choices("ModelName", get_args(get_type_hints(RigParams)["model"]))
ModeName = _choices("ModeName", MODES)
DaemonName = _choices("DaemonName", DAEMONS)
CompareMode = _choices("CompareMode", ("sim", ModeName.lockstep.value))  # sim: in process

ControllerOpt = Annotated[
    str,
    typer.Option(
        "--controller",
        "-c",
        help="Joint controller: a name (lab controllers lists them), FILE.py:Class or "
        "package.module:Class.",
    ),
]
TrajectoryOpt = Annotated[
    str,
    typer.Option(
        "--trajectory",
        "-t",
        help="steps (Table 3), circle (Case 2), prbs, chirp, a CSV file, or a recording (.mcap: "
        "its reference).",
    ),
]
ModelOpt = Annotated[
    ModelName | None,
    typer.Option(
        "--model", help="Simulated excavator's model (default [rig] model).", show_default=False
    ),
]
PlantOpt = Annotated[
    str | None,
    typer.Option(
        "--plant",
        help="What the device drives: a name (lab plants lists them), FILE.py:Class or "
        "package.module:Class (default [rig] plant: excavator).",
        show_default=False,
    ),
]
DurationOpt = Annotated[
    float | None,
    typer.Option(
        "--duration", help="Run length, s (default: the trajectory's).", show_default=False
    ),
]
SampleTimeOpt = Annotated[
    float | None,
    typer.Option(
        "--sample-time",
        help="Sample time T, s (default [run] sample_time_s: 0.001).",
        show_default=False,
    ),
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option("--config", help="TOML file merged over the defaults.", show_default=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
ModeOpt = Annotated[
    ModeName, typer.Option("--mode", help="realtime: 1 kHz wall clock; lockstep: deterministic.")
]
RigOpt = Annotated[
    str | None, typer.Option("--rig", help="Rig name: keys are lab/<rig>/...", show_default=False)
]
ListenOpt = Annotated[
    list[str] | None,
    typer.Option("--listen", help="Zenoh endpoint to listen on (repeatable).", show_default=False),
]
ConnectOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--connect", help="Zenoh endpoint to connect to (repeatable).", show_default=False
    ),
]
Compression = _choices("Compression", COMPRESSIONS)
CompressionOpt = Annotated[
    Compression | None,
    typer.Option(
        "--compression",
        help="Chunk compression (default [record] compression: zstd).",
        show_default=False,
    ),
]
SplitSizeOpt = Annotated[
    float | None,
    typer.Option(
        "--split-size",
        help="A new numbered segment every this many MB (0: one file).",
        show_default=False,
    ),
]
SplitDurationOpt = Annotated[
    float | None,
    typer.Option(
        "--split-duration",
        help="A new numbered segment every this many s (0: no limit).",
        show_default=False,
    ),
]
TriggerOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--trigger",
        help="Record only windows around the samples where this holds (repeatable): an event "
        "kind (limit, watchdog, fault, estopped, switched, params) or a condition on lab.load's "
        "columns, e.g. 'abs(arm_err_deg) > 0.5' (default [record.triggers] when).",
        show_default=False,
    ),
]
PreOpt = Annotated[
    float | None,
    typer.Option(
        "--pre",
        help="Seconds kept before each trigger (default [record.triggers] pre_s: 1).",
        show_default=False,
    ),
]
PostOpt = Annotated[
    float | None,
    typer.Option(
        "--post",
        help="Seconds kept after each trigger (default [record.triggers] post_s: 1).",
        show_default=False,
    ),
]
RecordingArg = Annotated[
    list[Path],
    typer.Argument(
        help="An MCAP recording of lab up, or its segments (files, a glob, or the name they "
        "share): joined in sample order.",
        show_default=False,
    ),
]


def run_options(
    controller: str,
    trajectory: str,
    mode: enum.StrEnum,
    model: enum.StrEnum | None,
    duration: float | None,
    config: Path | None,
    rig: str | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    sample_time: float | None = None,
    plant: str | None = None,
) -> RunOptions:
    """The options of a `lab up` run, from the command line's."""
    return RunOptions(
        controller,
        trajectory,
        mode.value,  # type: ignore[arg-type]  # a ModeName, so one of MODES
        model.value if model else None,
        duration,
        config,
        rig,
        tuple(listen or ()),
        tuple(connect or ()),
        sample_time,
        plant,
    )


WorkersOpt = Annotated[
    int,
    typer.Option(
        "--workers",
        help="Processes on this machine that run the loop (0: one per CPU; 1: this one).",
    ),
]
ClusterOpt = Annotated[
    str | None,
    typer.Option(
        "--cluster",
        help="A Dask scheduler (tcp://HOST:8786) whose workers run the loop instead.",
        show_default=False,
    ),
]
