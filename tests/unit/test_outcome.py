"""A run's typed outcome: its --json object and its exit code."""

from __future__ import annotations

import json

from lab.core.metrics import JointMetrics
from lab.outcome import ESTOP_EXIT, Replayed, RunSummary, UpOutcome

METRICS = {"boom": JointMetrics(0.5, 0.2, 4.9, 0.8), "arm": JointMetrics(0.6, 0.3, 9.6, 1.1)}


def run(**extra: object) -> RunSummary:
    return RunSummary("fpid", "circle", "full", "realtime", 1001, 1.001, 1.05, METRICS, **extra)


def outcome(**extra: object) -> UpOutcome:
    loop = {"samples": 1001, "late_commands": 2}
    return UpOutcome(run(), "run.mcap", ["run.mcap"], {}, loop, {"device": 0}, {}, **extra)


def test_the_summary_is_the_json_contract_sim_and_up_share() -> None:
    out = run().as_dict()
    assert list(out) == [
        *("controller", "trajectory", "model", "plant", "mode", "samples", "sim_time_s"),
        *("wall_s", "realtime_factor", "metrics"),
    ]
    assert out["realtime_factor"] == 1.001 / 1.05
    assert out["metrics"]["arm"] == METRICS["arm"].as_dict()
    assert json.loads(json.dumps(out)) == out
    replayed = run(events=Replayed("r.mcap", 2, 1)).as_dict()["events"]
    assert replayed == {"path": "r.mcap", "switches": 2, "sets": 1}
    assert RunSummary("p", "t", "m", "sim", 0, 0.0, 0.0, {}).realtime_factor == float("inf")


def test_up_adds_its_keys_and_only_the_faults_and_estop_it_had() -> None:
    out = outcome().as_dict()
    assert list(out)[10:] == [
        *("record", "segments", "restarts", "drops", "loop", "daemons", "placement"),
        "degraded",
    ]
    failed = outcome(faults=["device exited with 1"], estop={"sample": 5, "by": "estop"})
    assert failed.as_dict()["faults"] == ["device exited with 1"]
    assert failed.as_dict()["estop"] == {"sample": 5, "by": "estop"}
    assert outcome(view={"port": 8765, "exit": 0}).as_dict()["view"] == {"port": 8765, "exit": 0}


def test_a_degraded_run_says_why_and_still_exits_0() -> None:
    from lab import config
    from lab.outcome import degraded

    run = config.load().run
    loop = {"samples": 1000, "late_commands": 60, "host_steal": 0.2}
    why = degraded("realtime", loop, 2, run)
    assert why == [
        "60 of 1000 commands late (6.0%, more than [run] degraded_late_share 5%)",
        "the watchdog zeroed the PWM 2 times (no command for 20 ms)",
        "the host machine stole 20.0% of the CPUs' time",
    ]
    assert degraded("realtime", {"samples": 1000, "late_commands": 50}, 0, run) == []
    assert degraded("lockstep", loop, 2, run) == []
    assert degraded("realtime", loop, 1, run)[1].startswith("the watchdog zeroed the PWM once")
    assert outcome(degraded=why).exit_code == 0 and outcome(degraded=why).as_dict()["degraded"]


def test_the_exit_code_says_failed_before_estopped() -> None:
    assert outcome().exit_code == 0
    assert outcome(estop={"sample": 5, "by": "estop"}).exit_code == ESTOP_EXIT
    assert outcome(faults=["x"], estop={"sample": 5, "by": "estop"}).exit_code == 1
