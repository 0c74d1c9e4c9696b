"""The `lab` command line (typer).

Every error a user can cause ends in one line on stderr naming the problem and exit code 2;
a run that fails ends with exit code 1, Ctrl-C with 130.
"""

from __future__ import annotations

import enum
import importlib
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from typer.core import TyperGroup

from lab.errors import LabError

if TYPE_CHECKING:
    from lab.runplan import RunOptions


INTERRUPTED = 130  # exit status after Ctrl-C


class _Group(TyperGroup):
    """Maps usage errors and LabErrors to one line and exit code 2, never a traceback."""

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except typer.TyperException as exc:  # usage errors: bad option, value or command
            typer.echo(f"lab: {exc.format_message()}", err=True)
            sys.exit(getattr(exc, "exit_code", 2))
        except LabError as exc:
            typer.echo(f"lab: {exc}", err=True)
            sys.exit(exc.exit_code)
        except (typer.Abort, KeyboardInterrupt):
            rv = INTERRUPTED
        if rv == INTERRUPTED:  # typer turns KeyboardInterrupt into Exit(130)
            typer.echo("lab: interrupted", err=True)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    cls=_Group,
    help="A zenoh-distributed control laboratory for the MMP mini excavator.",
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback(invoke_without_command=True)
def _root(ctx: typer.Context) -> None:
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())


class ControllerName(str, enum.Enum):
    pid = "pid"
    fpid = "fpid"
    fn = "fn"


class ModelName(str, enum.Enum):
    full = "full"
    reduced = "reduced"


ControllerOpt = Annotated[
    ControllerName, typer.Option("--controller", "-c", help="Joint controller.")
]
TrajectoryOpt = Annotated[
    str, typer.Option("--trajectory", "-t", help="steps (Table 3), circle (Case 2) or a CSV file.")
]
ModelOpt = Annotated[
    ModelName | None,
    typer.Option("--model", help="Rig model (default from the config).", show_default=False),
]
DurationOpt = Annotated[
    float | None,
    typer.Option(
        "--duration", help="Run length, s (default: the trajectory's).", show_default=False
    ),
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option("--config", help="TOML file merged over the defaults.", show_default=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]


class ModeName(str, enum.Enum):
    lockstep = "lockstep"
    realtime = "realtime"


class DaemonName(str, enum.Enum):
    device = "device"
    controller = "controller"
    trajectory = "trajectory"
    recorder = "recorder"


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


def _options(
    controller: ControllerName,
    trajectory: str,
    mode: ModeName,
    model: ModelName | None,
    duration: float | None,
    config: Path | None,
    rig: str | None,
    listen: list[str] | None,
    connect: list[str] | None,
) -> RunOptions:
    from lab.runplan import RunOptions

    return RunOptions(
        controller.value,
        trajectory,
        mode.value,
        model.value if model else None,
        duration,
        config,
        rig,
        tuple(listen or ()),
        tuple(connect or ()),
    )


def _factor(x: float) -> str:
    return f"{x:.0f}x" if x >= 10 else f"{x:.2f}x"


def _print_metrics(summary: dict[str, Any]) -> None:
    from rich.console import Console

    title = (
        f"{summary['controller']} on {summary['trajectory']} ({summary['model']} model, {summary['mode']}): "
        f"{summary['samples']} samples, {summary['sim_time_s']:.1f} s sim in {summary['wall_s']:.2f} s wall "
        f"({_factor(summary['realtime_factor'])} real time)"
    )
    console = Console()
    console.print(title, highlight=False, soft_wrap=True)
    console.print(_metrics_table(summary["metrics"]))


METRIC_COLUMNS = {
    "max_abs_error_deg": "max |e| deg",
    "rms_error_deg": "RMS e deg",
    "iae_deg_s": "IAE deg s",
    "p2p_error_deg": "p-p e deg",
}


def _metrics_table(metrics: dict[str, dict[str, float]]) -> Any:
    """The per-joint tracking metrics as a rich table, as every command prints them."""
    from rich.table import Table

    table = Table("joint")
    for heading in METRIC_COLUMNS.values():
        table.add_column(heading, justify="right")
    for joint, m in metrics.items():
        table.add_row(joint, *(f"{m[k]:.3f}" for k in METRIC_COLUMNS))
    return table


@app.command()
def sim(
    controller: ControllerOpt = ControllerName.fpid,
    trajectory: TrajectoryOpt = "circle",
    model: ModelOpt = None,
    duration: DurationOpt = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Run the closed loop at T = 1 ms in one process (no zenoh) and print the metrics."""
    from lab.core.loop import simulate, warm_up
    from lab.core.metrics import tracking
    from lab.runplan import plan, summary

    p = plan(controller.value, trajectory, model.value if model else None, duration, config)
    warm_up(p.config.rig, p.config.controllers)
    t0 = time.perf_counter()
    result = simulate(p.config.rig, p.config.controllers, p.kind, p.reference, p.dt)
    wall = time.perf_counter() - t0
    out = summary(p, "sim", tracking(result.error_deg, p.dt), wall)
    if json_out:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        _print_metrics(out)


@app.command()
def up(
    controller: ControllerOpt = ControllerName.fpid,
    trajectory: TrajectoryOpt = "circle",
    mode: ModeOpt = ModeName.realtime,
    model: ModelOpt = None,
    duration: DurationOpt = None,
    record: Annotated[
        Path | None,
        typer.Option(
            "--record", help="MCAP file (default recordings/<time>-<controller>-<trajectory>.mcap)."
        ),
    ] = None,
    no_record: Annotated[bool, typer.Option("--no-record", help="Run without a recorder.")] = False,
    rig: RigOpt = None,
    config: ConfigOpt = None,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    only: Annotated[
        str | None,
        typer.Option(
            "--only",
            help="Start only these daemons here (comma-separated); the rest join from elsewhere.",
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> int:
    """Start the rig, controller, trajectory and recorder as zenoh processes and run the trajectory."""
    from lab.runtime.up import default_record_path
    from lab.runtime.up import up as run_up

    opts = _options(controller, trajectory, mode, model, duration, config, rig, listen, connect)
    if record is not None and no_record:
        raise typer.BadParameter("--record and --no-record exclude each other")
    path = None if no_record else record or default_record_path(opts.plan())
    names = None if only is None else tuple(n.strip() for n in only.split(",") if n.strip())
    out, code = run_up(opts, path, names, progress=not json_out and sys.stderr.isatty())
    if json_out:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        _print_metrics(out)
        loop = out["loop"]
        typer.echo(
            f"loop: {loop['samples']} samples, {loop['late_commands']} late and {loop['missing_commands']} missing "
            f"commands, state->command latency p50 {_us(loop['latency_p50_us'])} p99 {_us(loop['latency_p99_us'])}"
        )
        if out["record"]:
            drops = sum(out["drops"].values())
            typer.echo(f"recorded {out['record']} ({drops} samples missing across topics)")
        for fault in out.get("faults", []):
            typer.echo(f"lab: {fault}", err=True)
    return code


def _us(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.0f} us"


@app.command()
def daemon(
    name: Annotated[DaemonName, typer.Argument(help="Which daemon to run.")],
    controller: ControllerOpt = ControllerName.fpid,
    trajectory: TrajectoryOpt = "circle",
    mode: ModeOpt = ModeName.realtime,
    model: ModelOpt = None,
    duration: DurationOpt = None,
    record: Annotated[
        Path | None, typer.Option("--record", help="recorder: the MCAP file to write.")
    ] = None,
    rig: RigOpt = None,
    config: ConfigOpt = None,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    expect: Annotated[
        str, typer.Option("--expect", help="The daemons of the run, comma-separated.")
    ] = "device,controller,trajectory,recorder",
) -> int:
    """Run one daemon alone (lab up starts these); it joins the hub at [bus] listen or --connect."""
    from lab import bus
    from lab.runtime.daemon import Run, serve

    opts = _options(controller, trajectory, mode, model, duration, config, rig, listen, connect)
    plan = opts.plan()
    joined = bus.joiner(opts.bus(plan.config))
    run = Run(plan, joined, mode.value, tuple(n.strip() for n in expect.split(",") if n.strip()))
    if name is DaemonName.recorder:
        from lab import recorder

        path = record or Path("recordings") / "recording.mcap"
        return serve(name.value, run, lambda d: recorder.run(d, path))
    module = importlib.import_module(f"lab.{name.value}_daemon")
    return serve(name.value, run, module.run)


@app.command()
def echo(
    key: Annotated[
        str,
        typer.Argument(
            help="Key expression: lab/<rig>/..., or a topic under lab/<rig>/ (rig/state, controller/*, '**')."
        ),
    ],
    connect: ConnectOpt = None,
    rig: RigOpt = None,
    csv_out: Annotated[
        bool, typer.Option("--csv", help="CSV rows under a header (one topic only).")
    ] = False,
    count: Annotated[
        int | None,
        typer.Option("--count", "-n", min=1, help="Exit after N samples.", show_default=False),
    ] = None,
) -> None:
    """Print decoded samples of KEY as they arrive (read-only viewer; Ctrl-C ends it)."""
    from lab.runtime import viewer

    viewer.echo(viewer.joining_bus(rig, connect or ()), key, as_csv=csv_out, count=count)


@app.command()
def status(rig: RigOpt = None, connect: ConnectOpt = None, json_out: JsonOpt = False) -> None:
    """Which daemons of the rig are alive, and the rate of each topic over about a second."""
    from lab.runtime import viewer

    report = viewer.status(viewer.joining_bus(rig, connect or ()))
    if json_out:
        sys.stdout.write(json.dumps(report) + "\n")
        return
    from rich.console import Console
    from rich.table import Table

    alive = ", ".join(report["alive"]) or "none"
    console = Console()
    console.print(f"rig {report['rig']}: daemons alive: {alive}", highlight=False, soft_wrap=True)
    table = Table(title=f"topics over {report['window_s']:g} s")
    table.add_column("key")
    for col in ("rate Hz", "samples", "gaps"):
        table.add_column(col, justify="right")
    for key, topic in report["topics"].items():
        table.add_row(key, f"{topic['rate_hz']:.1f}", str(topic["samples"]), str(topic["gaps"]))
    console.print(table if report["topics"] else "no samples on any topic", highlight=False)


@app.command()
def switch(
    controller: Annotated[ControllerName, typer.Argument(help="The controller to switch to.")],
    rig: RigOpt = None,
    connect: ConnectOpt = None,
) -> None:
    """Switch the running controller (bumpless) and wait for its confirmation (exit 1 if none)."""
    from lab.runtime import viewer

    typer.echo(viewer.switch(viewer.joining_bus(rig, connect or ()), controller.value))


class CompareMode(str, enum.Enum):
    sim = "sim"
    lockstep = "lockstep"


RecordingArg = Annotated[Path, typer.Argument(help="An MCAP recording of lab up.")]


@app.command()
def info(path: RecordingArg, json_out: JsonOpt = False) -> None:
    """Topics, counts, rates and gaps, the run metadata and the metrics of a recording."""
    from lab.analysis import info as describe

    out = describe(path)
    if json_out:
        sys.stdout.write(json.dumps(out) + "\n")
        return
    _print_info(out)


def _print_info(out: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    run = out.get("run", {})
    state = "complete" if out["complete"] else "damaged: " + "; ".join(out["problems"])
    console.print(
        f"{out['path']}: {out['samples']} samples, {out['duration_s']:.3f} s sim, "
        f"{out['wall_duration_s']:.1f} s wall, {out['size_bytes'] / 1e6:.1f} MB, {state}",
        highlight=False,
        soft_wrap=True,
    )
    for key in ("controller", "trajectory", "model", "mode", "rig", "command_line", "versions"):
        if key in run:
            console.print(f"  {key}: {run[key]}", highlight=False, soft_wrap=True)
    topics = Table("topic", "type", "messages", "rate Hz", "gaps", "missing")
    for name, t in out["topics"].items():
        topics.add_row(
            name,
            t["type"],
            str(t["count"]),
            f"{t['rate_hz']:.1f}",
            str(t.get("gaps", "")),
            str(t.get("missing", "")),
        )
    console.print(topics)
    if out.get("metrics"):
        console.print(_metrics_table(out["metrics"]))


@app.command()
def report(
    path: RecordingArg,
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder (default FILE_report beside it).")
    ] = None,
) -> None:
    """PNG figures (joints, errors, x-y path, duty, pressures) and report.md of a recording."""
    from lab.analysis.report import report_file

    for written in report_file(path, out):
        typer.echo(str(written))


@app.command()
def compare(
    trajectory: TrajectoryOpt = "circle",
    mode: Annotated[
        CompareMode,
        typer.Option("--mode", help="sim: in process; lockstep: lab up per controller."),
    ] = CompareMode.sim,
    model: ModelOpt = None,
    duration: DurationOpt = None,
    config: ConfigOpt = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for compare.md and the figures.")
    ] = Path("compare"),
) -> None:
    """PID vs FPID vs FN on one trajectory and rig, beside the paper's figures (compare.md)."""
    from lab.analysis.compare import compare as run_compare

    runner = None
    if mode is CompareMode.lockstep:
        runner = _lockstep_runner(trajectory, model, duration, config, out)
    result = run_compare(
        trajectory, mode.value, out, config, model.value if model else None, duration, runner
    )
    for written in result.files:
        typer.echo(str(written))


def _lockstep_runner(
    trajectory: str, model: ModelName | None, duration: float | None, config: Path | None, out: Path
) -> Any:
    """Runs `lab up --mode lockstep` for a controller and loads its recording."""
    from lab import analysis
    from lab.runtime.up import RunFailed
    from lab.runtime.up import up as run_up

    def run(controller: str) -> Any:
        opts = _options(
            ControllerName(controller),
            trajectory,
            ModeName.lockstep,
            model,
            duration,
            config,
            None,
            None,
            None,
        )
        record = out / f"{controller}-{Path(trajectory).stem}.mcap"
        summary, code = run_up(opts, record, None, progress=False)
        if code != 0:
            raise RunFailed(
                f"lab up --controller {controller} failed: {'; '.join(summary.get('faults', []))}"
            )
        return analysis.load(record)

    return run


@app.command()
def recover(
    path: Annotated[Path, typer.Argument(help="A truncated MCAP recording.")],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Where to write (default FILE.recovered.mcap).", show_default=False
        ),
    ] = None,
) -> None:
    """Rebuild an indexed, readable MCAP file from a truncated one (a killed recorder's)."""
    from lab.recording import recover as rebuild

    report = rebuild(path, out or path.with_suffix(".recovered.mcap"))
    state = "complete" if report.complete else "truncated"
    typer.echo(
        f"{report.destination}: {report.messages} messages on {report.channels} channels, "
        f"{report.metadata} metadata, {report.attachments} attachments (source {state})"
    )
    for problem in report.problems:
        typer.echo(f"  {problem}")


def main() -> None:
    """Console entry point."""
    app()
