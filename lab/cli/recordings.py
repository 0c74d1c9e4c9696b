"""Reading recordings: `lab info`, `lab report`, `lab compare`, `lab recover`, `lab replay`."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from lab.cli.options import (
    CompareMode,
    ConnectOpt,
    DurationOpt,
    JsonOpt,
    ListenOpt,
    ModelName,
    ModelOpt,
    ModeName,
    RecordingArg,
    TrajectoryOpt,
    run_options,
)


def info(path: RecordingArg, json_out: JsonOpt = False) -> None:
    """Topics, counts, rates and gaps, the run metadata and the metrics of a recording."""
    from lab.analysis import info as describe

    out = describe(path)
    if json_out:
        sys.stdout.write(json.dumps(out) + "\n")
        return
    for i, one in enumerate(out.get("runs", [out])):
        if "runs" in out:
            typer.echo(f"{'' if i == 0 else chr(10)}run {i + 1} of {len(out['runs'])}:")
        _print_info(one)


def _print_info(out: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    from lab.cli.tables import loop_lines, metrics_table, print_whole

    console = Console()
    run = out.get("run", {})
    state = "complete" if out["complete"] else "damaged: " + "; ".join(out["problems"])
    ends = {k: t["last_sample"] for k, t in out["topics"].items() if "last_sample" in t}
    if not out["complete"] and len(set(ends.values())) > 1:
        state += "; the topics end at sample " + ", ".join(
            f"{k.split('/', 2)[-1]} {v}" for k, v in ends.items()
        )
    parts = len(out["segments"])
    name = out["path"] + (f" and {parts - 1} more segments" if parts > 1 else "")
    console.print(
        f"{name}: {out['samples']} samples, {out['duration_s']:.3f} s sim, "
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
            "" if t.get("rate_hz") is None else f"{t['rate_hz']:.1f}",
            str(t.get("gaps", "")),
            str(t.get("missing", "")),
        )
    print_whole(console, topics)
    for line in _window_lines(out.get("windows", []), out["sample_time_s"]):
        console.print(line, highlight=False, soft_wrap=True)
    for daemon, refused in out.get("malformed", {}).items():
        for key, publishers in refused.items():
            counts = ", ".join(f"{n} from {p}" for p, n in publishers.items())
            console.print(f"  {daemon} refused malformed {key}: {counts}", highlight=False)
    for line in loop_lines(out["loop"]) if out.get("loop") else ():
        console.print(line, highlight=False, soft_wrap=True)
    for line in _operator_lines(out.get("events", [])):
        console.print(line, highlight=False, soft_wrap=True)
    if out.get("metrics"):
        console.print(metrics_table(out["metrics"]))


def _window_lines(windows: list[dict[str, Any]], dt: float) -> list[str]:
    """The trigger windows of a recording made with lab up --trigger, a line each."""
    if not windows:
        return []
    w0 = windows[0]
    lines = [f"  {len(windows)} trigger windows, {w0['pre_s']:g} s before to {w0['post_s']:g} s "
             "after (the samples between them were left out):"]  # fmt: skip
    for w in windows:
        lines.append(
            f"    samples {w['first_sample']}..{w['last_sample']} "
            f"({w['first_sample'] * dt:.3f}-{w['last_sample'] * dt:.3f} s): "
            f"{' and '.join(w['triggers'])} from {w['trigger_sample'] * dt:.3f} s"
        )
    return lines


def _operator_lines(events: list[dict[str, Any]]) -> list[str]:
    """A line per switch, set of parameters, fallback and watchdog trip of the run, at its sim
    time."""
    lines = []
    for e in events:
        d, at = e["detail"], f"  at {e['t_s']:.3f} s"
        if e["kind"] == "switched":
            lines.append(f"{at}: switched to {d.get('controller')}")
        elif e["kind"] == "params" and "changed" in d:
            moves = "; ".join(
                f"{c} " + ", ".join(f"{p} {v['old']!r} -> {v['new']!r}" for p, v in ps.items())
                for c, ps in d["changed"].items()
            )
            lines.append(f"{at}: params {moves}")
        elif e["kind"] == "fallback":
            lines.append(f"{at}: {d.get('controller')} {d.get('reason')}: {d.get('fallback')}")
        elif e["kind"] == "watchdog":
            silent = d.get("silent_ms")
            after = "" if silent is None else f" after {silent:.0f} ms without a command"
            lines.append(f"{at}: watchdog: the device zeroed the PWM{after}")
        elif e["kind"] == "watchdog_cleared":
            lines.append(f"{at}: watchdog cleared: commands came back")
    return lines


def report(
    path: RecordingArg,
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder (default FILE_report beside it).")
    ] = None,
) -> None:
    """PNG figures (joints, errors, x-y path, duty, pressures, loop timing) and report.md."""
    from lab.analysis.report import report_file

    for written in report_file(path, out):
        typer.echo(str(written))


def compare(
    trajectory: TrajectoryOpt = "circle",
    mode: Annotated[
        CompareMode,
        typer.Option("--mode", help="sim: in process; lockstep: lab up per controller."),
    ] = CompareMode.sim,
    model: ModelOpt = None,
    duration: DurationOpt = None,
    config: Annotated[
        list[Path] | None,
        typer.Option(
            "--config",
            help="TOML file merged over the defaults (repeatable): one that sets controller"
            " gains (lab tune --out) adds a column for each controller it tunes.",
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for compare.md and the figures.")
    ] = Path("compare"),
    controller: Annotated[
        list[str] | None,
        typer.Option(
            "--controller",
            "-c",
            help="Another controller to compare beside the paper's three: a name or "
            "FILE.py:Class (repeatable).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """PID vs FPID vs FN on one trajectory and rig, beside the paper's figures (compare.md)."""
    from lab.analysis.compare import compare as run_compare
    from lab.analysis.compare import tuned_controllers

    tuned = [p for p in config or () if tuned_controllers(p)]
    bases = [p for p in config or () if p not in tuned]
    if len(bases) > 1:
        raise typer.BadParameter("--config: at most one file that sets no controller gains")
    base = bases[0] if bases else None
    runner = tuned_runner = None
    if mode is CompareMode.lockstep:
        runner = _lockstep_runner(trajectory, model, duration, base, out)
        tuned_runner = lambda p: _lockstep_runner(trajectory, model, duration, p, out)  # noqa: E731
    result = run_compare(
        trajectory,
        mode.value,
        out,
        base,
        model.value if model else None,
        duration,
        runner,
        tuned,
        tuned_runner,
        controller or (),
    )
    from rich.console import Console

    from lab.cli.tables import comparison_table, print_whole

    print_whole(Console(), comparison_table(result.table))
    for written in result.files:
        typer.echo(str(written))


def _lockstep_runner(
    trajectory: str,
    model: ModelName | None,
    duration: float | None,
    config: Path | None,
    out: Path,
) -> Any:
    """Runs `lab up --mode lockstep` for a controller and loads its recording."""
    from lab import analysis
    from lab.recording.options import RecordOptions
    from lab.runtime.up import RunFailed
    from lab.runtime.up import up as run_up

    def run(controller: str) -> Any:
        opts = run_options(controller, trajectory, ModeName.lockstep, model, duration, config)
        tag = f"-{config.stem}" if config is not None else ""
        record = out / f"{controller}-{Path(trajectory).stem}{tag}.mcap"
        options = RecordOptions.resolve(record, opts.plan().config.record)
        outcome = run_up(opts, options, None, progress=False, overwrite=True)  # its own files
        if outcome.exit_code != 0:
            raise RunFailed(f"lab up --controller {controller} failed: {'; '.join(outcome.faults)}")
        df = analysis.load(record)
        df.attrs["model"] = opts.plan().model  # as the in-process frames carry it
        return df

    return run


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


def replay(
    path: Annotated[Path, typer.Argument(help="An MCAP recording (one file).")],
    rate: Annotated[
        float, typer.Option("--rate", help="Speed: 2 plays twice as fast as recorded.")
    ] = 1.0,
    as_fast: Annotated[
        bool, typer.Option("--max", help="As fast as the bus takes them (no timing).")
    ] = False,
    loop: Annotated[
        bool, typer.Option("--loop", help="Play again from the start, until Ctrl-C.")
    ] = False,
    rig: Annotated[
        str | None,
        typer.Option("--rig", help="Rig to play into (default replay-<rig>).", show_default=False),
    ] = None,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
) -> None:
    """Publish a recording back onto the bus with its timing, for lab echo, status and view."""
    from lab import bus
    from lab.bus.config import BusConfig
    from lab.config import load_section
    from lab.runtime.replay import replay as play

    if as_fast and rate != 1.0:
        raise typer.BadParameter("--rate and --max exclude each other")
    cfg = bus.override(load_section("bus", BusConfig), listen, connect)
    done = play(path, cfg, rig, None if as_fast else rate, loop)
    typer.echo(
        f"replayed {done.messages} messages of {path} on rig {done.rig} in {done.wall_s:.2f} s "
        f"({done.passes} x {done.recorded_s:.2f} s recorded)"
    )
