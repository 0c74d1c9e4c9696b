"""`lab controllers` and `lab plants`: every controller and plant lab can find, with what each
declares."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from typing import Annotated, Any

import typer

from lab.cli.options import JsonOpt


def _bounds(low: float, high: float) -> str:
    if not (math.isfinite(low) or math.isfinite(high)):
        return ""
    return f"[{low:g}, {high:g}]"


def declaration(found: Any) -> dict[str, Any]:
    """What a controller declares, as JSON: its parameters and telemetry terms."""
    cls = found.cls
    return {
        **_declared(found),
        "kernel": hasattr(cls, "kernel"),
        "telemetry": [{"name": t.name, "unit": t.unit} for t in cls.telemetry],
    }


def _declared(found: Any) -> dict[str, Any]:
    """What a controller or a plant declares: name, origin, doc line, parameters."""
    cls = found.cls
    return {
        "name": cls.name,
        "origin": found.origin,
        "doc": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else "",  # first line
        "parameters": [
            {
                "name": p.name,
                "unit": p.unit,
                "default": p.default,
                "bounds": list(p.bounds) if p.kind in (float, int) else None,
                "choices": list(p.choices) or None,
                "tune": list(r) if (r := p.range()) is not None else None,
                "doc": p.doc,
            }
            for p in cls.parameters
        ],
    }


def _parameters(console: Any, parameters: list[dict[str, Any]]) -> None:
    from rich.table import Table

    table = Table()
    table.add_column("parameter", no_wrap=True)
    for head in ("unit", "default", "bounds", "tuned within", "where from"):
        table.add_column(head)
    for p in parameters:
        bounds = "|".join(p["choices"]) if p["choices"] else _bounds(*p["bounds"] or (0, 0))
        tune = _bounds(*p["tune"]) if p["tune"] else ""
        table.add_row(p["name"], p["unit"], str(p["default"]), bounds, tune, p["doc"])
    console.print(table)


SpecsArg = Annotated[
    list[str] | None,
    typer.Argument(
        help="Only these: names, FILE.py:Class or package.module:Class (default: all found "
        "by name).",
        show_default=False,
    ),
]


def _listing(
    kind: Any,
    specs: list[str] | None,
    json_out: bool,
    declare: Callable[[Any], dict[str, Any]],
    kind_of: Callable[[dict[str, Any]], str],
    tail: Callable[[Any, dict[str, Any]], None],
) -> None:
    """Every plugin of ``kind`` found (or those ``specs`` name), as JSON (``declare``'s) or
    as text: a line each (``kind_of`` says what it is), then ``tail``'s lines."""
    from lab.plugins import available, resolve

    found = [resolve(s, kind) for s in specs] if specs else list(available(kind).values())
    out = [declare(f) for f in found]
    if json_out:
        sys.stdout.write(json.dumps(out) + "\n")
        return
    from rich.console import Console
    from rich.markup import escape

    console = Console()
    for c in out:
        console.print(
            f"[bold]{c['name']}[/bold]: {escape(c['doc'])} ({kind_of(c)}; {c['origin']})",
            soft_wrap=True,
        )
        tail(console, c)
        console.print()


def _telemetry(console: Any, c: dict[str, Any]) -> None:
    _parameters(console, c["parameters"])
    terms = ", ".join(t["name"] + (f" ({t['unit']})" if t["unit"] else "") for t in c["telemetry"])
    console.print(f"telemetry: {terms or 'none'}", highlight=False)


def _plant_parameters(console: Any, c: dict[str, Any]) -> None:
    if c["parameters"]:
        _parameters(console, c["parameters"])
    else:
        console.print("parameters: none", highlight=False)


def controllers(controller: SpecsArg = None, json_out: JsonOpt = False) -> None:
    """List the controllers lab finds (built-in, entry points, files), each with its parameters
    (unit, default, bounds, tuned range) and telemetry terms."""
    from lab.plugins import CONTROLLERS

    def kind_of(c: dict[str, Any]) -> str:
        return "numba kernel" if c["kernel"] else "Python"

    _listing(CONTROLLERS, controller, json_out, declaration, kind_of, _telemetry)


def plants(plant: SpecsArg = None, json_out: JsonOpt = False) -> None:
    """List the plants lab finds (built-in, entry points, files): whether each is simulated
    (lockstep and lab sim can run it) and has truth, and its parameters ([plants.<name>])."""
    from lab.plugins import PLANTS

    def declare(f: Any) -> dict[str, Any]:
        return {**_declared(f), "simulated": f.cls.simulated, "truth": f.cls.has_truth}

    def kind_of(c: dict[str, Any]) -> str:
        return ("simulated" if c["simulated"] else "wall clock") + (
            ", with truth" if c["truth"] else ""
        )

    _listing(PLANTS, plant, json_out, declare, kind_of, _plant_parameters)
