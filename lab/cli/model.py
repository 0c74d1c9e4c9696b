"""From a recording to a model to gains: `lab identify` and `lab tune`."""

from __future__ import annotations

import enum
import json
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from lab.cli.options import (
    ClusterOpt,
    ConfigOpt,
    ControllerOpt,
    JsonOpt,
    ModelName,
    ModelOpt,
    RecordingArg,
    TrajectoryOpt,
    WorkersOpt,
)

OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out", help="Write the result as a TOML override for --config.", show_default=False
    ),
]
BoundOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--bound",
        help="NAME=LOW,HIGH: the bounds of one parameter (repeatable).",
        show_default=False,
    ),
]
Objective = enum.StrEnum("Objective", [(k, k) for k in ("max", "rms", "iae")])
VALIDATION = {"circle": "steps"}  # the other paper trajectory; any other tunes against the circle


def _bounds(items: list[str] | None) -> dict[str, tuple[float, float]]:
    out = {}
    for item in items or ():
        name, _, rest = item.partition("=")
        try:
            low, high = (float(v) for v in rest.split(","))
        except ValueError:
            raise typer.BadParameter(f"--bound {item!r}: expected NAME=LOW,HIGH") from None
        out[name.strip()] = (low, high)
    return out


def _write(path: Path, table: dict[str, Any], header: str) -> None:
    from lab.config import dumps

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(table, header))
    typer.echo(f"wrote {path}", err=True)


def identify(
    recording: RecordingArg,
    model: ModelOpt = ModelName.reduced,
    config: ConfigOpt = None,
    params: Annotated[
        str | None,
        typer.Option(
            "--params",
            help="Comma-separated keys to fit ([rig.reduced] per joint, [rig.mmp] for full).",
            show_default=False,
        ),
    ] = None,
    bound: BoundOpt = None,
    fit_fraction: Annotated[
        float,
        typer.Option("--fit-fraction", help="Share of the record that fits; the rest is held out."),
    ] = 0.5,
    horizon: Annotated[
        float,
        typer.Option(
            "--horizon", help="Put the model back at the measured angle every S s (0: never)."
        ),
    ] = 5.0,
    max_evaluations: Annotated[
        int, typer.Option("--max-evaluations", help="Budget of the least-squares fit.")
    ] = 200,
    out: OutOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Fit the rig model to a recording (duty -> encoder angle) and print the fit per joint."""
    from lab import config as lab_config
    from lab.analysis.identification import duty_and_angle
    from lab.core import identify as ident

    chosen = model.value if model else "reduced"
    start = lab_config.load(config).rig
    names = tuple(n.strip() for n in params.split(",") if n.strip()) if params else None
    fitted = ident.parameters(start, chosen, names, _bounds(bound))  # type: ignore[arg-type]
    duty, angle, dt = duty_and_angle(recording)
    t0 = time.perf_counter()
    result = ident.identify(
        start,
        chosen,
        duty,
        angle,
        dt,
        fitted,
        fit_fraction,
        horizon,
        max_evaluations,  # type: ignore[arg-type]
    )
    wall = time.perf_counter() - t0
    summary = {
        "recording": str(recording),
        "model": chosen,
        "samples": len(duty),
        "fit_samples": result.fit_samples,
        "held_out_samples": result.held_out_samples,
        "horizon_s": horizon,
        "evaluations": result.evaluations,
        "wall_s": wall,
        "parameters": [
            {
                "name": f.parameter.name,
                "joint": f.parameter.label.split(" ")[0] if f.parameter.joint is not None else None,
                "start": f.start,
                "value": f.value,
                "sigma": f.sigma,
                "at_bound": f.at_bound,
            }
            for f in result.fitted
        ],
        "nrmse_fit": result.nrmse_fit,
        "nrmse_held_out": result.nrmse_held_out,
    }
    if json_out:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        _print_identified(summary)
    if out is not None:
        _write(
            out,
            result.override(),
            f"lab identify {recording} --model {chosen}: fitted on {result.fit_samples} samples\n"
            f"Run: lab sim --config {out}",
        )


def _print_identified(s: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(
        f"{s['model']} model fitted to {s['recording']}: {s['fit_samples']} samples fit,"
        f" {s['held_out_samples']} held out; {s['evaluations']} model runs in {s['wall_s']:.2f} s"
        f" ({s['evaluations'] / max(s['wall_s'], 1e-9):.0f} runs/s)",
        highlight=False,
        soft_wrap=True,
    )
    table = Table("parameter", "start", "fitted", "+-95 %", "")
    for p in s["parameters"]:
        label = p["name"] if p["joint"] is None else f"{p['joint']} {p['name']}"
        ci = 1.96 * p["sigma"]
        rel = f" ({100 * ci / abs(p['value']):.1f} %)" if p["value"] else ""
        table.add_row(
            label,
            f"{p['start']:.4g}",
            f"{p['value']:.4g}",
            f"{ci:.2g}{rel}",
            "at bound" if p["at_bound"] else "",
        )
    console.print(table)
    nrmse = Table("joint", "NRMSE fit (%)", "NRMSE held out (%)")
    for joint, fit in s["nrmse_fit"].items():
        nrmse.add_row(joint, f"{100 * fit:.2f}", f"{100 * s['nrmse_held_out'][joint]:.2f}")
    console.print(nrmse)
    how = (
        "free run"
        if s["horizon_s"] <= 0
        else f"put back at the measured angle every {s['horizon_s']:g} s"
    )
    console.print(f"NRMSE: RMS angle error / std of the angle, model {how}", highlight=False)


def tune(
    controller: ControllerOpt = "pid",
    trajectory: TrajectoryOpt = "circle",
    model: ModelOpt = None,
    config: ConfigOpt = None,
    objective: Annotated[
        Objective, typer.Option("--objective", help="Metric to lower on both joints.")
    ] = Objective.max,
    evaluations: Annotated[
        int, typer.Option("--evaluations", help="Budget: runs of the loop the search may take.")
    ] = 100,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of the search (same seed, same gains).")
    ] = 0,
    workers: WorkersOpt = 0,
    cluster: ClusterOpt = None,
    bound: BoundOpt = None,
    out: OutOpt = None,
    json_out: JsonOpt = False,
) -> int:
    """Tune a controller's gains on the in-process loop, not worse on the other paper trajectory."""
    from lab.campaign import executor
    from lab.core import scoring, tuning
    from lab.runplan import plan

    mdl = model.value if model else None
    tuned_on = plan(controller, trajectory, mdl, None, config)
    checked_on = plan(controller, VALIDATION.get(trajectory, "circle"), mdl, None, config)
    if evaluations < 1:
        raise typer.BadParameter(f"--evaluations must be >= 1, got {evaluations}")
    cfg, chosen = tuned_on.config, tuned_on.controller
    cls, name = chosen.found.cls, chosen.name
    names = tuning.gains(cls, chosen.values, _bounds(bound))

    def scores(values: Any) -> dict[str, scoring.Score]:
        return {
            p.trajectory: scoring.score(cfg.rig, cls(values), p.reference, p.dt)
            for p in (tuned_on, checked_on)
        }

    before = scores(chosen.values)
    problem = tuning.Problem(
        cfg.rig,
        cls,
        chosen.values,
        tuned_on.reference,
        tuned_on.dt,
        tuple(names),
        objective.value,  # type: ignore[arg-type]
        before[tuned_on.trajectory],
        checked_on.reference,
        before[checked_on.trajectory],
    )
    t0 = time.perf_counter()

    def progress(generation: int, generations: int, best: float) -> None:
        typer.echo(
            f"generation {generation}/{generations}: best objective {best:.4f}"
            f" (the configured gains: 2), {time.perf_counter() - t0:.1f} s",
            err=True,
        )

    with executor.executor(workers, cluster) as ex:
        result = tuning.tune(problem, evaluations, seed, ex.map, progress)
    wall = time.perf_counter() - t0
    after = scores(result.config)
    refused = [
        f"{name}: {why}"
        for name in before
        if (why := tuning.verdict(cfg.rig, before[name], after[name]))
    ]
    if not result.improved:
        refused.append(
            f"no gains of {result.evaluations} tried beat the configured ones on"
            f" {tuned_on.trajectory} without being worse on {checked_on.trajectory}"
            f" (max |e|, RMS e or IAE of a joint)"
        )
    summary = {
        "controller": name,
        "tuned_on": tuned_on.trajectory,
        "validated_on": checked_on.trajectory,
        "model": tuned_on.model,
        "objective": objective.value,
        "seed": seed,
        "workers": None if cluster else executor.workers(workers),
        "cluster": cluster,
        "evaluations": result.evaluations,
        "wall_s": wall,
        "configured": {g.name: float(chosen.values[g.name]) for g in names},  # type: ignore[arg-type]
        "tuned": result.values,
        "at_bound": [g.name for g in names if g.at_bound(result.values[g.name])],
        "before": {t: {j: m.as_dict() for j, m in s.metrics.items()} for t, s in before.items()},
        "after": {t: {j: m.as_dict() for j, m in s.metrics.items()} for t, s in after.items()},
        "refused": refused,
    }
    if json_out:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        _print_tuned(summary)
    if refused:
        for why in refused:
            typer.echo(f"lab: refused: {why}", err=True)
        return 1
    if out is not None:
        _write(
            out,
            {"controllers": {name: result.values}},
            f"lab tune -c {controller} -t {trajectory} --objective {objective.value}"
            f" --seed {seed} ({tuned_on.model} model, {result.evaluations} gain sets)\n"
            f"Run: lab sim -c {controller} --config {out}",
        )
    return 0


def _print_tuned(s: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    from lab.core.metrics import LABELS

    console = Console()
    console.print(
        f"{s['controller']} tuned on {s['tuned_on']} ({s['model']} model,"
        f" objective {s['objective']}, seed {s['seed']}): {s['evaluations']} gain sets"
        f" in {s['wall_s']:.1f} s on "
        + (f"cluster {s['cluster']}" if s["cluster"] else f"{s['workers']} processes")
        + f" ({s['evaluations'] / max(s['wall_s'], 1e-9):.2f}/s)",
        highlight=False,
        soft_wrap=True,
    )
    gains = Table("gain", "configured", "tuned", "")
    for name, value in s["tuned"].items():
        gains.add_row(
            name,
            f"{s['configured'][name]:.4g}",
            f"{value:.4g}",
            "at bound" if name in s["at_bound"] else "",
        )
    console.print(gains)
    table = Table("trajectory", "joint", "metric", "configured", "tuned", "change")
    for traj, joints in s["before"].items():
        for joint, metrics in joints.items():
            for key in ("max_abs_error_deg", "rms_error_deg", "iae_deg_s"):
                b, a = metrics[key], s["after"][traj][joint][key]
                table.add_row(
                    traj,
                    joint,
                    LABELS[key],
                    f"{b:.3f}",
                    f"{a:.3f}",
                    f"{100 * (a / b - 1):+.1f} %" if b else "",
                )
    console.print(table)
