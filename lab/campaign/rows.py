"""One campaign run, in process, as one row of the campaign's table.

A row's columns: ``run`` (its index), the axis values (``controller``, ``trajectory``,
``model``, ``plant`` and any configuration key, named as the key), ``draw`` (-1: no draws)
and ``repetition``, the drawn values (named as their keys, in the keys' units), then per
joint ``{j}_max_abs_error_deg``, ``{j}_rms_error_deg``, ``{j}_iae_deg_s``,
``{j}_p2p_error_deg``, ``{j}_saturated_share`` (of samples at |duty| = 1, 0..1) and
``{j}_tail_rms_deg`` (RMS error over the run's last tenth), ``settled`` and ``failed``.

``settled``: every error finite, and each joint's RMS error over the last tenth at most
``UNSTABLE_FACTOR`` (3, the factor of `lab tune`'s stability check) times its RMS error over
the whole run plus one encoder count: the error does not grow at the end. (A tracked
circle's last tenth is a fifth of a lap, whose RMS error is 0.2 to 1.5 times the run's.)
``failed``: "" or why the run stopped (a controller that raised, a plant's fault); its
metrics are then NaN.
"""

from __future__ import annotations

import math
from typing import Any

from lab.campaign.spec import OPTIONS, Run
from lab.core import JOINTS, scoring
from lab.core.metrics import JointMetrics
from lab.core.rig import rad_per_count
from lab.core.tuning import UNSTABLE_FACTOR
from lab.core.units import DEG_PER_RAD
from lab.errors import LabError

METRICS = ("max_abs_error_deg", "rms_error_deg", "iae_deg_s", "p2p_error_deg")
PER_JOINT = (*METRICS, "saturated_share", "tail_rms_deg")


def row(run: Run) -> dict[str, Any]:
    """Run ``run`` on the in-process loop (``lab sim``'s) and return its row."""
    p = run.plan()
    out: dict[str, Any] = {"run": run.index, "controller": run.labels["controller"]}
    out |= {"trajectory": run.trajectory, "model": p.model, "plant": p.plant.name}
    out |= {k: v for k, v in run.labels.items() if k not in OPTIONS}
    out |= {"draw": run.draw, "repetition": run.repetition, **run.drawn}
    try:
        s = scoring.score(p.make_plant(), p.controller.make(), p.reference, p.dt)
    except LabError as exc:
        for j in JOINTS:
            out |= {f"{j}_{m}": math.nan for m in PER_JOINT}
        return out | {"settled": False, "failed": str(exc)}
    count_deg = rad_per_count(p.config.rig) * DEG_PER_RAD
    settled = s.finite
    for i, j in enumerate(JOINTS):
        m: JointMetrics = s.metrics[j]
        out |= {f"{j}_{k}": float(v) for k, v in m.as_dict().items()}
        out[f"{j}_saturated_share"] = s.saturated[i]
        out[f"{j}_tail_rms_deg"] = s.tail_rms_deg[i]
        bound = UNSTABLE_FACTOR * m.rms_error_deg + count_deg
        settled = settled and s.tail_rms_deg[i] <= bound
    return out | {"settled": bool(settled), "failed": ""}
