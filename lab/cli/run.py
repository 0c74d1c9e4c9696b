"""Running the loop: `lab sim` (one process), `lab up` (the daemons), `lab daemon` (one of them)."""

from __future__ import annotations

import dataclasses
import importlib
import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from lab.cli.options import (
    CompressionOpt,
    ConfigOpt,
    ConnectOpt,
    ControllerOpt,
    DaemonName,
    DurationOpt,
    JsonOpt,
    ListenOpt,
    ModelOpt,
    ModeName,
    ModeOpt,
    PlantOpt,
    PostOpt,
    PreOpt,
    RigOpt,
    SampleTimeOpt,
    SplitDurationOpt,
    SplitSizeOpt,
    TrajectoryOpt,
    TriggerOpt,
    run_options,
)
from lab.core.messages import DAEMONS
from lab.outcome import Replayed


def sim(
    controller: ControllerOpt = "fpid",
    trajectory: TrajectoryOpt = "circle",
    model: ModelOpt = None,
    plant: PlantOpt = None,
    duration: DurationOpt = None,
    sample_time: SampleTimeOpt = None,
    config: ConfigOpt = None,
    events: Annotated[
        Path | None,
        typer.Option(
            "--events",
            help="A recording whose switches and parameter sets the run takes at their samples"
            " (give the recorded run's options: lab info prints its command line).",
            show_default=False,
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """Run the closed loop at T (1 ms) in one process (no zenoh) and print the metrics."""
    from lab.core.loop import Run, warm_up
    from lab.core.metrics import tracking
    from lab.core.operator import replay
    from lab.runplan import plan, summary

    mdl = model.value if model else None
    p = plan(controller, trajectory, mdl, duration, config, sample_time_s=sample_time, plant=plant)
    p.require_simulated("lab sim")
    ops = []
    if events is not None:
        from lab.recording.operations import recorded_operations

        ops = recorded_operations(events, p.dt)
    active = p.switchable()
    for c in [active.controller, *(active.make(n) for n in p.controllers if ops)]:
        warm_up(p.config.rig, c)
    t0 = time.perf_counter()
    run = Run(p.make_plant(), active.controller, p.reference, p.dt)
    replay(run, active, ops)
    wall = time.perf_counter() - t0
    out = summary(p, "sim", tracking(run.result.error_deg, p.dt), wall)
    if events is not None:
        taken = [op for op in ops if op.sample < len(p.reference)]
        switches = sum(op.switch is not None for op in taken)
        replayed = Replayed(str(events), switches, sum(len(op.sets) > 0 for op in taken))
        out = dataclasses.replace(out, events=replayed)
    if json_out:
        sys.stdout.write(json.dumps(out.as_dict()) + "\n")
    else:
        from lab.cli.tables import print_run

        print_run(out)


def up(
    controller: ControllerOpt = "fpid",
    trajectory: TrajectoryOpt = "circle",
    mode: ModeOpt = ModeName.realtime,
    model: ModelOpt = None,
    plant: PlantOpt = None,
    duration: DurationOpt = None,
    sample_time: SampleTimeOpt = None,
    record: Annotated[
        Path | None,
        typer.Option(
            "--record",
            help="MCAP file (default: a new file in recordings/, named by time, controller and "
            "trajectory).",
        ),
    ] = None,
    no_record: Annotated[bool, typer.Option("--no-record", help="Run without a recorder.")] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace a recording already at --record.")
    ] = False,
    compression: CompressionOpt = None,
    split_size: SplitSizeOpt = None,
    split_duration: SplitDurationOpt = None,
    trigger: TriggerOpt = None,
    pre: PreOpt = None,
    post: PostOpt = None,
    restart: Annotated[
        list[DaemonName] | None,
        typer.Option(
            "--restart",
            metavar="DAEMON",
            help="Restart this daemon if it dies; only recorder can be, into the next segment.",
            show_default=False,
        ),
    ] = None,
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
    view: Annotated[
        int | None,
        typer.Option(
            "--view",
            min=0,
            max=65535,
            metavar="[PORT]",
            help="Serve the run to Foxglove on 127.0.0.1:PORT (lab view; PORT default 8765).",
            show_default=False,
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> int:
    """Start the rig, controller, trajectory and recorder as zenoh processes; run the trajectory.

    Exit code 0 when it ran to the end, 1 if a daemon failed, 3 after an e-stop (`lab estop`),
    130 on Ctrl-C and 143 on SIGTERM (both stop the daemons and finish the recording first).
    """
    from lab.recording.options import RecordOptions
    from lab.runtime.up import default_record_path
    from lab.runtime.up import up as run_up

    opts = run_options(
        controller,
        trajectory,
        mode,
        model,
        duration,
        config,
        rig,
        listen,
        connect,
        sample_time,
        plant,
    )
    if record is not None and no_record:
        raise typer.BadParameter("--record and --no-record exclude each other")
    if set(restart or ()) - {DaemonName.recorder}:
        raise typer.BadParameter("--restart: only the recorder can be restarted")
    if no_record and (trigger or pre is not None or post is not None):
        raise typer.BadParameter("--trigger, --pre and --post choose what a recorder keeps: "
                                 "not with --no-record")  # fmt: skip
    plan = opts.plan()
    path = None if no_record else record or default_record_path(plan)
    recording = None
    if path is not None:
        recording = RecordOptions.resolve(
            path,
            plan.config.record,
            compression=compression.value if compression else None,
            split_mb=split_size,
            split_s=split_duration,
            restart=bool(restart),
            triggers=tuple(trigger or ()),
            pre_s=pre,
            post_s=post,
        )
        recording.check(plan)
    names = None if only is None else tuple(n.strip() for n in only.split(",") if n.strip())
    progress = not json_out and sys.stderr.isatty()
    out = run_up(opts, recording, names, progress=progress, view_port=view, overwrite=overwrite)
    if json_out:
        sys.stdout.write(json.dumps(out.as_dict()) + "\n")
        return out.exit_code
    from lab.cli.tables import loop_lines, print_run, recorded_line

    print_run(out.run)
    for line in loop_lines(out.loop):
        typer.echo(line)
    if out.record:
        typer.echo(recorded_line(out.record, out.segments, sum(out.drops.values()), out.windows))
    for fault in out.faults:
        typer.echo(f"lab: {fault}", err=True)
    if out.degraded:
        typer.echo(
            f"lab: degraded run, its figures are not representative: {'; '.join(out.degraded)}."
            " Try lab latency (what this host holds at 1 kHz), or --mode lockstep",
            err=True,
        )
    if out.estop is not None:
        estop = out.estop
        typer.echo(f"lab: e-stop at sample {estop['sample']} (by {estop['by']})", err=True)
    return out.exit_code


def daemon(
    name: Annotated[DaemonName, typer.Argument(help="Which daemon to run.")],
    controller: ControllerOpt = "fpid",
    trajectory: TrajectoryOpt = "circle",
    mode: ModeOpt = ModeName.realtime,
    model: ModelOpt = None,
    plant: PlantOpt = None,
    duration: DurationOpt = None,
    sample_time: SampleTimeOpt = None,
    record: Annotated[
        Path | None, typer.Option("--record", help="recorder: the MCAP file to write.")
    ] = None,
    compression: CompressionOpt = None,
    split_size: SplitSizeOpt = None,
    split_duration: SplitDurationOpt = None,
    trigger: TriggerOpt = None,
    pre: PreOpt = None,
    post: PostOpt = None,
    segmented: Annotated[
        bool, typer.Option("--segmented", help="recorder: numbered segments, even unsplit.")
    ] = False,
    standby: Annotated[
        bool, typer.Option("--standby", help="recorder: wait for 'go' on stdin (lab up --restart).")
    ] = False,
    rig: RigOpt = None,
    config: ConfigOpt = None,
    listen: ListenOpt = None,
    connect: ConnectOpt = None,
    expect: Annotated[
        str,
        typer.Option(
            "--expect",
            help=f"The daemons of the run, comma-separated (default: {', '.join(DAEMONS)}).",
            show_default=False,
        ),
    ] = ",".join(DAEMONS),
) -> None:
    """Run one daemon alone (lab up starts these); it joins the configured hub or --connect."""
    from lab.bus.config import joiner
    from lab.runtime.daemon import Run, leave, serve

    opts = run_options(
        controller,
        trajectory,
        mode,
        model,
        duration,
        config,
        rig,
        listen,
        connect,
        sample_time,
        plant,
    )
    plan = opts.plan()
    joined = joiner(opts.bus(plan.config))
    run = Run(plan, joined, mode.value, tuple(n.strip() for n in expect.split(",") if n.strip()))
    if name is DaemonName.recorder:
        from lab import recorder

        path = record or Path("recordings") / "recording.mcap"
        options = recorder.RecordOptions.resolve(
            path,
            plan.config.record,
            compression=compression.value if compression else None,
            split_mb=split_size,
            split_s=split_duration,
            restart=segmented,
            triggers=tuple(trigger or ()),
            pre_s=pre,
            post_s=post,
        )
        options.check(plan)
        leave(serve(name.value, run, lambda d: recorder.run(d, options, standby=standby)))
    module = importlib.import_module(f"lab.{name.value}_daemon")
    leave(serve(name.value, run, module.run))


def _tried(placed: dict) -> str:
    """One placement `lab latency` tried, as its text shows it."""
    name = f"cpus {json.dumps(placed['cpus'])}, priority {placed['realtime_priority']}"
    if not placed["priority_applied"]:
        return f"{name}: not permitted"
    if placed["over_deadline"] is None:
        return f"{name}: no round trip"
    return f"{name}: {placed['over_deadline']:.2%} / {placed['p99_us']:.0f} us"


def latency(
    duration: Annotated[
        float, typer.Option("--duration", min=0.1, help="Seconds of each measurement.")
    ] = 5.0,
    sample_time: SampleTimeOpt = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> int:
    """Can this host hold the loop? The bare tick and zenoh ping-pong at T on the loop's CPUs.

    Exit code 0 when it holds T with margin, 1 when it does not (the reasons printed).
    """
    from lab import config as lab_config
    from lab.runtime.latency import host_check

    out = host_check(lab_config.with_sample_time(lab_config.load(config), sample_time), duration)
    if json_out:
        sys.stdout.write(json.dumps(out) + "\n")
        return 0 if out["holds"] else 1
    t_ms, tk, pp = out["sample_time_s"] * 1e3, out["tick"], out["pingpong"]
    where = f"CPUs {out['loop_cpus']}" if out["loop_cpus"] else "unplaced"
    typer.echo(
        f"tick every {t_ms:g} ms ({where}): {tk['wakes']} wakes, late p50 {tk['p50_us']:.0f} us,"
        f" p99 {tk['p99_us']:.0f} us, max {tk['max_us']:.0f} us"
    )
    if pp["round_trips"]:
        typer.echo(
            f"zenoh ping-pong every {t_ms:g} ms ({where}): {pp['round_trips']} round trips, "
            f"p50 {pp['p50_us']:.0f} us, p99 {pp['p99_us']:.0f} us, max {pp['max_us']:.0f} us, "
            f"{pp['over_deadline']:.2%} over the {out['deadline_us']:.0f} us deadline"
        )
    tried = "; ".join(_tried(t) for t in out["placements"])
    typer.echo(f"ping-pong by placement, over the deadline / p99: {tried}")
    best = out["suggested"]
    if best is not None:
        own = out["placements"][0]
        mine = (best["cpus"], best["realtime_priority"]) == (own["cpus"], own["realtime_priority"])
        where = "the config's" if mine else "set it in the config"
        typer.echo(
            f"measured best: [run] cpus = {json.dumps(best['cpus'])}, realtime_priority = "
            f"{best['realtime_priority']} ({where})"
        )
    if out["host_steal"] is not None:
        typer.echo(f"host steal {out['host_steal']:.1%} of the CPUs' time")
    if out["holds"]:
        typer.echo(f"this host holds T = {t_ms:g} ms with margin")
        return 0
    typer.echo(f"this host does not hold T = {t_ms:g} ms with margin: {'; '.join(out['reasons'])}")
    return 1
