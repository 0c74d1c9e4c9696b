"""Viewing a running rig from anywhere, with no credentials: `lab echo`, `lab status`, `lab view`;
operating it, with the rig's: `lab switch`, `lab set`, `lab params`, `lab stop`, `lab estop`,
`lab snapshot`."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from lab.cli.options import ConfigOpt, ConnectOpt, JsonOpt, RigOpt

VIEW_PORT = 8765  # Foxglove's default WebSocket port


ECHO_WAIT_S = 10.0  # lab echo: how long it waits for its first sample without --follow


def echo(
    key: Annotated[
        str,
        typer.Argument(
            help="Key expression: lab/<rig>/..., or a topic under lab/<rig>/ "
            "(rig/state, controller/*, '**')."
        ),
    ],
    connect: ConnectOpt = None,
    rig: RigOpt = None,
    config: ConfigOpt = None,
    csv_out: Annotated[
        bool, typer.Option("--csv", help="CSV rows under a header (one topic only).")
    ] = False,
    count: Annotated[
        int | None,
        typer.Option("--count", "-n", min=1, help="Exit after N samples.", show_default=False),
    ] = None,
    wait: Annotated[
        float,
        typer.Option("--wait", help="Seconds to wait for the first sample, then exit 1."),
    ] = ECHO_WAIT_S,
    follow: Annotated[
        bool, typer.Option("--follow", help="Wait for the first sample as long as it takes.")
    ] = False,
) -> None:
    """Print decoded samples of KEY as they arrive (read-only viewer; Ctrl-C ends it)."""
    import math

    from lab.runtime import viewer

    if not wait > 0:
        raise typer.BadParameter(f"--wait must be > 0 s, got {wait}")
    cfg = viewer.joining_bus(rig, connect or (), config, viewer=True)
    viewer.echo(cfg, key, as_csv=csv_out, count=count, wait_s=math.inf if follow else wait)


def status(
    rig: RigOpt = None,
    connect: ConnectOpt = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Which daemons of the rig are alive, the rate of each topic over about a second, and
    the realtime loop so far (late commands, state->command p99)."""
    from lab.cli.tables import loop_so_far
    from lab.runtime import viewer

    report = viewer.status(viewer.joining_bus(rig, connect or (), config, viewer=True))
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
    if report["topics"]:
        from lab.cli.tables import print_whole

        print_whole(console, table)
    else:
        console.print("no samples on any topic", highlight=False)
    if report["loop"] is not None:
        console.print(loop_so_far(report["loop"]), highlight=False, soft_wrap=True)
    for daemon, topics in report["malformed"].items():
        for key, publishers in topics.items():
            counts = ", ".join(f"{n} from {p}" for p, n in publishers.items())
            console.print(f"{daemon} refused malformed {key}: {counts}", highlight=False)


def switch(
    controller: Annotated[
        str, typer.Argument(help="The controller to switch to (a name the run knows).")
    ],
    rig: RigOpt = None,
    connect: ConnectOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Switch the running controller (bumpless) and wait for its confirmation (exit 1 if none)."""
    from lab.runtime import viewer

    typer.echo(viewer.switch(viewer.joining_bus(rig, connect or (), config), controller))


def stop(rig: RigOpt = None, connect: ConnectOpt = None, config: ConfigOpt = None) -> None:
    """End the running rig's run and wait for the device to confirm (exit 1 if it does not)."""
    from lab.runtime import viewer

    typer.echo(viewer.stop(viewer.joining_bus(rig, connect or (), config)))


def view(
    connect: ConnectOpt = None,
    host: Annotated[
        str, typer.Option("--host", help="Address to serve on (0.0.0.0: every interface).")
    ] = "127.0.0.1",
    port: Annotated[
        int, typer.Option("--port", min=0, max=65535, help="WebSocket port (0: any free one).")
    ] = VIEW_PORT,
    rig: RigOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Serve every topic of the rig to Foxglove over its WebSocket protocol (read-only viewer)."""
    from lab.runtime import bridge, viewer

    counts = bridge.serve(viewer.joining_bus(rig, connect or (), config, viewer=True), host, port)
    for key, c in counts.items():
        held = f", {c.unserved} without a schema" if c.unserved else ""
        typer.echo(f"{key}: {c.forwarded} forwarded, {c.dropped} lost on the way{held}")


def estop(rig: RigOpt = None, connect: ConnectOpt = None, config: ConfigOpt = None) -> None:
    """E-stop the running rig: both joints to 0 V within one sample, for the rest of the run
    (`lab up` then ends it, exit code 3); waits for the device's confirmation (exit 1 if none)."""
    from lab.runtime import viewer

    typer.echo(viewer.estop(viewer.joining_bus(rig, connect or (), config)))


def snapshot(
    seconds: Annotated[
        float, typer.Option("--seconds", help="How many of the newest seconds to write.")
    ] = 5.0,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="MCAP file to write (default: a new file in recordings/, named by time and rig).",
            show_default=False,
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace a file already at --out.")
    ] = False,
    rig: RigOpt = None,
    connect: ConnectOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Write the running rig's newest seconds, as its recorder holds them ([record] ring_s), to
    a file here: what a full recording has of those samples (exit 1 if no recorder answers)."""
    import time

    from lab.runtime import snapshot as snap
    from lab.runtime import viewer

    cfg = viewer.joining_bus(rig, connect or (), config)
    path = out or Path("recordings") / f"{time.strftime('%Y%m%d-%H%M%S')}-{cfg.rig}-snapshot.mcap"
    got = snap.snapshot(cfg, seconds, path, overwrite)
    samples = got.last - got.first + 1
    typer.echo(
        f"wrote {got.path}: samples {got.first}..{got.last} ({samples} samples, "
        f"{got.bytes / 1e6:.1f} MB)"
    )


def _value(text: str) -> bool | float | str:
    """A value as typed: true/false, a number, or else the text (a choice)."""
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text)
    except ValueError:
        return text


def set_(
    assignments: Annotated[
        list[str],
        typer.Argument(
            help="NAME=VALUE of a parameter (lab controllers lists them).", show_default=False
        ),
    ],
    controller: Annotated[
        str | None,
        typer.Option(
            "--controller", "-c", help="Whose (default: the one that runs).", show_default=False
        ),
    ] = None,
    rig: RigOpt = None,
    connect: ConnectOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Set parameters of the running controller, all at one sample; the controller confirms
    with a params event (exit 2, nothing changed, if it refuses a value)."""
    from lab.runtime import viewer

    table = {}
    for text in assignments:
        name, sep, value = text.partition("=")
        if not (sep and name and value):
            raise typer.BadParameter(f"{text!r}: expected NAME=VALUE")
        table[name] = _value(value)
    cfg = viewer.joining_bus(rig, connect or (), config)
    done = viewer.set_params(cfg, {controller or "": table})
    for name, changed in done["changed"].items():
        moves = ", ".join(f"{p} {c['old']!r} -> {c['new']!r}" for p, c in changed.items())
        typer.echo(f"{name} at sample {done['sample']}: {moves or 'no change'}")


params = typer.Typer(
    help="The running controllers' parameter values: print them, save them as a config file, "
    "or load one at one sample.",
    invoke_without_command=True,
    add_completion=False,
)


@params.callback()
def _params(
    ctx: typer.Context,
    rig: RigOpt = None,
    connect: ConnectOpt = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Print the live parameter values of the running controller (and of every controller
    the run may switch to, with --json)."""
    ctx.obj = (rig, connect, config)
    if ctx.invoked_subcommand is not None:
        return
    from lab.runtime import viewer

    live = viewer.live_params(viewer.joining_bus(rig, connect or (), config))
    if json_out:
        sys.stdout.write(json.dumps(live) + "\n")
        return
    typer.echo(f"{live['active']} (sample {live['sample']}):")
    for name, value in live["values"].get(live["active"], {}).items():
        typer.echo(f"  {name} = {value!r}")


def _bus(
    ctx: typer.Context, rig: str | None, connect: list[str] | None, config: Path | None
) -> Any:
    """The operator's bus of a ``params`` command: its own options, else the group's."""
    from lab.runtime import viewer

    group = ctx.obj or (None, None, None)
    return viewer.joining_bus(rig or group[0], connect or group[1] or (), config or group[2])


@params.command("save")
def _save(
    ctx: typer.Context,
    path: Annotated[Path, typer.Argument(help="TOML file to write ([controllers.<name>] tables).")],
    rig: RigOpt = None,
    connect: ConnectOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Write every controller's live values as a config file that --config takes."""
    from lab import config as lab_config
    from lab.runtime import viewer

    live = viewer.live_params(_bus(ctx, rig, connect, config))
    if path.exists():
        raise typer.BadParameter(f"{path} exists: choose another file")
    header = (
        f"lab params save: the live values at sample {live['sample']} ({live['active']} running)"
    )
    path.write_text(lab_config.dumps({"controllers": live["values"]}, header))
    typer.echo(str(path))


@params.command("load")
def _load(
    ctx: typer.Context,
    path: Annotated[Path, typer.Argument(help="TOML file with [controllers.<name>] tables.")],
    rig: RigOpt = None,
    connect: ConnectOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Apply a file's [controllers.<name>] tables to the running controllers at one sample."""
    from lab import config as lab_config
    from lab.runtime import viewer

    tables = lab_config.read_toml(path).get("controllers", {})
    if not isinstance(tables, dict) or not tables:
        raise typer.BadParameter(f"{path}: no [controllers.<name>] table")
    done = viewer.set_params(_bus(ctx, rig, connect, config), tables)
    changed = sum(len(c) for c in done["changed"].values())
    typer.echo(f"loaded {path} at sample {done['sample']}: {changed} values changed")
