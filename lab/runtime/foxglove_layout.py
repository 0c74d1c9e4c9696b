"""The Foxglove layout of a rig (docs/foxglove-layout.json is the default rig's).

Panels: boom and arm angle against the reference, both joints' tracking error, both PWM
duties, the arm tip's x-y path against the reference path, and the events as a log. Plots
are against the sample index (the reference is published up to a second ahead of the rig,
so receive times do not line up). Three user scripts derive what no topic carries: the
tracking error (reference minus encoder angle, deg, joined by sample, whichever controller
runs), the measured tip position (forward kinematics with the configured link lengths, m)
and the events as ``foxglove.Log`` messages (their ``{sec, nsec}`` stamps as log times).
Each controller's own telemetry is its topic ``controller/telemetry/<name>``, whose schema
names its terms. Written in the layout file format that Foxglove exports and imports; panel configs
are built with foxglove-sdk's ``foxglove.layouts`` types.

    python -m lab.runtime.foxglove_layout [--rig NAME] [--config FILE] > layout.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import foxglove.layouts as fl

from lab import config
from lab.core import JOINTS
from lab.core import messages as msgs

SCRIPT_PREFIX = "/foxglove_script/"  # where Foxglove puts the topics of user scripts
LOG_LEVELS = {
    msgs.EventKind.FAULT: 4,
    msgs.EventKind.WATCHDOG: 3,
    msgs.EventKind.SWITCH_REFUSED: 3,
    msgs.EventKind.PROGRESS: 1,  # twice a second: the log's filter can hide it
}
"""foxglove.Log levels of the events that are not INFO (2): 1 DEBUG, 3 WARNING, 4 ERROR."""

TIP_SCRIPT = """\
// The measured arm tip (paper eq. 5) from the encoder angles of {state}.
import {{ Input }} from "./types.ts";

export const inputs = ["{state}"];
export const output = "{output}";

const L1 = {l1!r}; // m, boom
const L2 = {l2!r}; // m, arm

type Tip = {{ sample: number; x: number; y: number }};

export default function script(event: Input<"{state}">): Tip {{
  const [q1, q2] = event.message.angle;
  return {{
    sample: Number(event.message.sample),
    x: L1 * Math.cos(q1) + L2 * Math.cos(q1 + q2),
    y: L1 * Math.sin(q1) + L2 * Math.sin(q1 + q2),
  }};
}}
"""

ERROR_SCRIPT = """\
// The tracking error (deg): reference minus encoder angle, {reference} and {state} by sample.
import {{ Input }} from "./types.ts";

export const inputs = ["{state}", "{reference}"];
export const output = "{output}";

const DEG = 180 / Math.PI;
const references = new Map<number, number[]>(); // published ahead of the state

type Error = {{ sample: number; boom: number; arm: number }};

export default function script(
  event: Input<"{state}"> | Input<"{reference}">,
): Error | undefined {{
  const sample = Number(event.message.sample);
  if (event.topic === "{reference}") {{
    references.set(sample, event.message.angle);
    return undefined;
  }}
  const r = references.get(sample);
  if (r === undefined) return undefined;
  references.delete(sample);
  const q = event.message.angle;
  return {{ sample, boom: (r[0] - q[0]) * DEG, arm: (r[1] - q[1]) * DEG }};
}}
"""

LOG_SCRIPT = """\
// The events of {events} as foxglove.Log messages, for the Log panel.
import {{ Input }} from "./types.ts";
import {{ Log }} from "@foxglove/schemas";

export const inputs = ["{events}"];
export const output = "{output}";

const LEVELS: Record<string, number> = {levels};

export default function script(event: Input<"{events}">): Log {{
  const e = event.message;
  return {{
    timestamp: e.stamp,
    level: LEVELS[e.kind] ?? 2,
    message: `${{e.kind}} at sample ${{e.sample}} ${{JSON.stringify(e.detail)}}`,
    name: e.daemon,
    file: "",
    line: 0,
  }};
}}
"""


def path(topic: str, field: str) -> str:
    """A Foxglove message path: the topic quoted (lab topics have no leading slash)."""
    return f"{json.dumps(topic)}.{field}"


def _series(topic: str, value: str, label: str, x: str = "sample") -> fl.PlotSeries:
    return fl.PlotSeries(
        value=path(topic, value), x_value_path=path(topic, x), label=label, show_line=True
    )


def _plot(title: str, y_label: str, x_label: str, *series: fl.PlotSeries, **kw: Any) -> Any:
    config = fl.PlotConfig(
        paths=list(series),
        x_axis_val="custom",
        time_range="all",
        x_axis_label=x_label,
        y_axis_label=y_label,
        show_legend=True,
        legend_display="top",
        **kw,
    )
    return fl.PlotPanel(title=title, config=config)


def panels(rig: str, l1: float, l2: float) -> tuple[dict[str, Any], dict[str, fl.UserScript]]:
    """The panels (by id, in layout order) and user scripts of the layout of ``rig``."""
    state, ref = msgs.key(msgs.RigState, rig), msgs.key(msgs.Reference, rig)
    command, events = msgs.key(msgs.Command, rig), msgs.key(msgs.Event, rig)
    tip, log = f"{SCRIPT_PREFIX}{rig}/tip", f"{SCRIPT_PREFIX}{rig}/log"
    error = f"{SCRIPT_PREFIX}{rig}/error"
    sample = "sample (1 per sample time)"
    out: dict[str, Any] = {}
    for j, joint in enumerate(JOINTS):
        out[f"Plot!{joint}"] = _plot(
            f"{joint} angle against reference",
            "rad",
            sample,
            _series(state, f"angle[{j}]", f"{joint} measured"),
            _series(ref, f"angle[{j}]", f"{joint} reference"),
        )
    out["Plot!errors"] = _plot(
        "tracking error", "deg", sample, *(_series(error, joint, joint) for joint in JOINTS)
    )
    out["Plot!duties"] = _plot(
        "PWM duty",
        "-1..1",
        sample,
        *(_series(command, f"duty[{j}]", joint) for j, joint in enumerate(JOINTS)),
    )
    out["Plot!path"] = _plot(
        "arm tip x-y path",
        "y, m",
        "x, m",
        _series(tip, "y", "measured", x="x"),
        _series(ref, "y", "reference", x="x"),
        axis_scales_mode="lockedScales",
    )
    out["Log!events"] = fl.LogPanel(
        title="events", config=fl.LogConfig(topic_to_render=log, show_name=True, show_time=True)
    )
    levels = json.dumps({str(k): v for k, v in LOG_LEVELS.items()})
    scripts = {
        "error": fl.UserScript(
            name="tracking error",
            source_code=ERROR_SCRIPT.format(state=state, reference=ref, output=error),
        ),
        "tip": fl.UserScript(
            name="arm tip", source_code=TIP_SCRIPT.format(state=state, output=tip, l1=l1, l2=l2)
        ),
        "events-log": fl.UserScript(
            name="events log",
            source_code=LOG_SCRIPT.format(events=events, output=log, levels=levels),
        ),
    }
    return out, scripts


def _split(first: Any, second: Any, direction: str, percent: float) -> dict[str, Any]:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": percent}


def layout(rig: str, l1: float, l2: float) -> dict[str, Any]:
    """The layout of ``rig`` as Foxglove's layout file (``configById``, ``layout``, ...)."""
    by_id, scripts = panels(rig, l1, l2)
    configs = {}
    for panel_id, panel in by_id.items():
        body = json.loads(panel.to_json())
        configs[panel_id] = {**body["config"], "title": body.get("title")}
    left = _split(
        _split("Plot!boom", "Plot!arm", "column", 50),
        _split("Plot!errors", "Plot!duties", "column", 50),
        "column",
        50,
    )
    right = _split("Plot!path", "Log!events", "column", 60)
    return {
        "configById": configs,
        "globalVariables": {},
        "userNodes": {
            script_id: json.loads(script.to_json()) for script_id, script in scripts.items()
        },
        "playbackConfig": {"speed": 1},
        "layout": _split(left, right, "row", 60),
    }


def text(rig: str, config_path: Path | None = None) -> str:
    """The layout file of ``rig`` (link lengths from the configuration), as written to disk."""
    links = config.load(config_path).rig.links
    body = layout(rig, links.boom_length_m, links.arm_length_m)
    return json.dumps(body, indent=2) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", default=config.load().bus.rig, help="rig name")
    parser.add_argument("--config", type=Path, help="TOML file merged over the defaults")
    args = parser.parse_args()
    print(text(args.rig, args.config), end="")


if __name__ == "__main__":
    main()
