"""Operator events replayed: switches and sets taken at their samples by the in-process loop
give what the controller daemon's sample-by-sample steps give, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from lab.analysis.compare import simulated
from lab.core import rig
from lab.core.loop import Run
from lab.core.messages import EventKind
from lab.core.operator import Operation, OperationError, operations, replay
from lab.core.units import DEG_PER_RAD
from lab.runplan import RunPlan, plan

OPS = [
    Operation(300, sets={"pid": {"kp_v_per_deg": 3.0}}),
    Operation(700, switch="fpid", sets={"fpid": {"beta": 4.0}, "fn": {"w0_3": 0.5}}),
    Operation(1100, switch="fn"),
    Operation(1400, switch="pid", sets={"pid": {"ti_s": 0.5}}),
]


def _daemon_like(p: RunPlan, ops: list[Operation]) -> tuple[np.ndarray, np.ndarray]:
    """Counts and duties as the controller daemon steps them: a Switchable taking each
    request before its sample, one sample at a time against the stepwise rig."""
    active, at = p.switchable(), {op.sample: op for op in ops}
    plant = rig.Rig(p.config.rig, tuple(p.reference.angle[0]))
    n = len(p.reference)
    counts, duty = np.zeros((n, 2), np.int64), np.zeros((n, 2))
    for k in range(n):
        if k in at:
            assert at[k].switch is None or active.request(at[k].switch) is None
            assert not at[k].sets or active.request_set(at[k].sets) is None
            active.apply(k)
            active.apply_sets(k)
        counts[k] = plant.counts()
        measured = plant.angles() * DEG_PER_RAD
        duty[k] = active.step(measured, p.reference.angle[k] * DEG_PER_RAD, p.dt)
        plant.step(duty[k], p.dt)
    return counts, duty


def test_switches_and_sets_replayed_equal_the_daemon_s_steps() -> None:
    p = plan("pid", "circle", "full", duration_s=2.0)
    result, df = simulated(p, ops=OPS)
    counts, duty = _daemon_like(p, OPS)
    np.testing.assert_array_equal(result.counts, counts)
    np.testing.assert_array_equal(result.duty, duty)
    ran = df["controller"].astype(str)
    assert ran[ran != ran.shift()].tolist() == ["pid", "fpid", "fn", "pid"]
    stepped = {t.controller: int(t.stepped.sum()) for t in result.telemetry}
    assert stepped == {"pid": 700 + len(df) - 1400, "fpid": 400, "fn": 300}


@pytest.mark.parametrize(
    ("name", "values"),
    [("pid", {"kp_v_per_deg": 2.5, "td_s": 0.01}), ("fpid", {"alpha": 5.0}), ("fn", {"eta": 0.2})],
)
def test_a_set_at_sample_0_equals_the_values_configured(name: str, values: dict) -> None:
    p = plan(name, "steps", "full", duration_s=1.5)
    set_at_0, _ = simulated(p, ops=[Operation(0, sets={name: values})])
    configured = p.controllers[name].found.cls(values)
    from_start, _ = simulated(p, configured)
    np.testing.assert_array_equal(set_at_0.duty, from_start.duty)
    np.testing.assert_array_equal(set_at_0.telemetry[0].values, from_start.telemetry[0].values)


def test_operations_gather_the_controller_s_switches_and_sets_by_sample() -> None:
    changed = {"pid": {"kp_v_per_deg": {"old": 1.0, "new": 2.0}}, "fpid": {}}
    events = [
        (900, EventKind.SWITCHED, {"controller": "fpid"}),
        (500, EventKind.PARAMS, {"changed": changed}),
        (900, EventKind.PARAMS, {"changed": {"fpid": {"beta": {"old": 5.4, "new": 1.0}}}}),
        (950, EventKind.PARAMS, {"values": {}, "active": "fpid"}),  # a lab params reply
        (10, EventKind.READY, {}),
    ]
    assert operations(events) == [
        Operation(500, sets={"pid": {"kp_v_per_deg": 2.0}}),
        Operation(900, switch="fpid", sets={"fpid": {"beta": 1.0}}),
    ]
    with pytest.raises(OperationError, match="sample 3: a switched event names no controller"):
        operations([(3, EventKind.SWITCHED, {})])
    with pytest.raises(OperationError, match="sample 4: params of pid without new values"):
        operations([(4, EventKind.PARAMS, {"changed": {"pid": {"kp_v_per_deg": 2.0}}})])


@pytest.mark.parametrize(
    ("op", "error"),
    [
        (Operation(20, switch="nope"), "sample 20: unknown controller 'nope'"),
        (
            Operation(30, sets={"pid": {"kp_v_per_deg": 5000.0}}),
            "sample 30: pid.kp_v_per_deg = 5000 is outside",
        ),
    ],
)
def test_a_switch_or_set_the_run_cannot_take_names_its_sample(op: Operation, error: str) -> None:
    p = plan("pid", "steps", "full", duration_s=0.1)
    active = p.switchable()
    with pytest.raises(OperationError, match=error):
        replay(Run(p.config.rig, active.controller, p.reference, p.dt), active, [op])


def test_operations_past_the_end_are_left() -> None:
    p = plan("pid", "steps", "full", duration_s=0.1)
    whole, _ = simulated(p)
    later, _ = simulated(p, ops=[Operation(len(p.reference), switch="fpid")])
    np.testing.assert_array_equal(later.duty, whole.duty)
