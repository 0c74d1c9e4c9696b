"""`lab emulate canopen`: emulated drives for a bench without hardware (``lab.fieldbus``)."""

from __future__ import annotations

import signal
import sys
import threading

import typer

from lab.cli.options import ConfigOpt, ModelOpt, SampleTimeOpt, TrajectoryOpt

emulate = typer.Typer(help="Emulated hardware, for a bench without it.", no_args_is_help=True)


@emulate.command("canopen")
def canopen(
    trajectory: TrajectoryOpt = "circle",
    model: ModelOpt = None,
    sample_time: SampleTimeOpt = None,
    config: ConfigOpt = None,
) -> None:
    """The simulated excavator behind two CANopen drives ([plants.canopen]: node ids, EDS,
    python-can interface and channel), at rest at the trajectory's start after each reset;
    `lab up --plant canopen` drives them. Runs until Ctrl-C or SIGTERM."""
    from lab.fieldbus import drives
    from lab.fieldbus.emulator import Emulator
    from lab.runplan import plan
    from lab.runtime import placement

    p = plan(
        "pid",
        trajectory,
        model.value if model else None,
        config_path=config,
        sample_time_s=sample_time,
        plant="canopen",
    )
    v = p.plant.values
    nodes = (int(v["boom_node"]), int(v["arm_node"]))
    # hardware beside the host: the drives keep off the loop's CPU, with the run's other processes
    placement.place("emulator", p.config.run, placement.allowed())
    network = drives.open_network(str(v["interface"]), str(v["channel"]))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    q0 = (float(p.reference.angle[0, 0]), float(p.reference.angle[0, 1]))
    emulator = Emulator(network, p.config.rig, q0, p.dt, str(v["eds"]), nodes)
    try:
        hop = ", hop limit 0" if v["interface"] == drives.UDP_MULTICAST else ""
        typer.echo(
            f"lab emulate canopen: boom drive node {nodes[0]} and arm drive node {nodes[1]} on "
            f"{v['interface']} {v['channel']}{hop}; the {p.model} model at rest at the start of "
            f"{p.trajectory} after each reset; Ctrl-C stops"
        )
        sys.stdout.flush()
        stop.wait()
    finally:
        emulator.close()
    typer.echo(f"lab emulate canopen: {emulator.syncs} SYNCs answered")
