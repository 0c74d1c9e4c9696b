"""The `lab` command line (typer), one module per verb group.

``run`` (sim, up, daemon, latency), ``view`` (echo, status, switch, stop, estop, snapshot,
view),
``recordings`` (info, report, compare, recover, replay), ``model`` (identify, tune),
``campaign`` (campaign),
``security`` (certificates); ``options`` holds the option types they share and ``tables``
the metrics table. Every error a user can cause ends in one line on stderr naming the
problem and exit code 2; a run that fails ends with exit code 1, an e-stopped run with 3
(``lab.outcome.ESTOP_EXIT``), Ctrl-C with 130, SIGTERM with 143. Commands import what
they need when they run, so that `lab sim` never loads zenoh.
"""

from __future__ import annotations

import sys
import warnings
from typing import Any

import typer
from typer.core import TyperGroup

from lab.cli import campaign, fieldbus, helptext, model, plugins, recordings, run, security, view
from lab.errors import LabError

__all__ = ["INTERRUPTED", "app", "main"]

INTERRUPTED = 130  # exit status after Ctrl-C


class _Group(TyperGroup):
    """Maps usage errors and LabErrors to one line and exit code 2, never a traceback."""

    def main(
        self, args: list[str] | None = None, *rest: Any, standalone_mode: bool = True, **kwargs: Any
    ) -> Any:
        args = _optional_values(sys.argv[1:] if args is None else list(args))
        helptext.tidy(self)
        try:
            rv = super().main(args, *rest, standalone_mode=False, **kwargs)
        except typer.TyperException as exc:  # usage errors: bad option, value or command
            message = exc.format_message().replace("Value error, ", "")  # typer's pydantic
            typer.echo(f"lab: {message}", err=True)
            sys.exit(getattr(exc, "exit_code", 2))
        except LabError as exc:
            typer.echo(f"lab: {exc}", err=True)
            sys.exit(exc.exit_code)
        except (typer.Abort, KeyboardInterrupt):
            rv = INTERRUPTED
        if rv == INTERRUPTED:  # typer turns KeyboardInterrupt into Exit(130)
            typer.echo("lab: interrupted", err=True)
        sys.exit(rv if isinstance(rv, int) else 0)


OPTIONAL_VALUES = {"--view": str(view.VIEW_PORT)}
"""Options whose value may be left out (``lab up --view``): then they take this one."""


def _optional_values(args: list[str]) -> list[str]:
    """``args`` with the default value after each bare option of :data:`OPTIONAL_VALUES`."""
    out = []
    for i, arg in enumerate(args):
        out.append(arg)
        following = args[i + 1] if i + 1 < len(args) else "-"
        if arg in OPTIONAL_VALUES and following.startswith("-"):
            out.append(OPTIONAL_VALUES[arg])
    return out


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


for command in (
    run.sim,
    run.up,
    run.daemon,
    run.latency,
    view.echo,
    view.status,
    view.switch,
    view.stop,
    view.estop,
    view.snapshot,
    view.view,
    security.certificates,
    recordings.info,
    recordings.report,
    recordings.compare,
    recordings.recover,
    recordings.replay,
    model.identify,
    model.tune,
    campaign.campaign,
    plugins.controllers,
    plugins.plants,
):
    app.command()(command)
app.command("set")(view.set_)
app.add_typer(view.params, name="params")
app.add_typer(fieldbus.emulate, name="emulate")


def _plain_warning(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
    """A recording's warning as one line (``lab: warning: ...``), without Python's file and
    source line; any other warning as Python shows it."""
    from lab.recording import TruncatedRecordingWarning

    if issubclass(category, TruncatedRecordingWarning):
        typer.echo(f"lab: warning: {message}", err=True)
    else:
        _show_warning(message, category, *args, **kwargs)


_show_warning = warnings.showwarning


def main() -> None:
    """Console entry point."""
    warnings.showwarning = _plain_warning
    app()
