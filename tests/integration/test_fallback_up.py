"""A controller that fails mid-run hands over to [run] fallback at that sample: the run goes
on to its end with the fallback's duties, the recording is complete and says why, and
`lab up` exits 1."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import Children
from test_up import RUN_TIMEOUT_S, json_out, read_recording, up_argv

from lab import analysis
from lab.bus import BusConfig
from lab.core import messages as msgs

FAILS_AT = 1500
BREAKS = f'''
import numpy as np
import lab


class Breaks(lab.Controller):
    """Proportional, until it raises at sample {FAILS_AT}."""

    name = "breaks"
    telemetry = (lab.Term("e", "deg"),)

    def reset(self, duty0):
        self.k = 0

    def step(self, measured_deg, reference_deg, dt):
        if self.k == {FAILS_AT}:
            raise ZeroDivisionError("on purpose")
        self.k += 1
        self.terms[:, 0] = reference_deg - measured_deg
        return np.clip(0.2 * self.terms[:, 0], -1, 1)
'''


@pytest.mark.parametrize("fallback", ["hold", "zero", "fpid"])
def test_a_controller_that_raises_hands_over_and_the_run_finishes(
    children: Children, hub: BusConfig, tmp_path: Path, fallback: str
) -> None:
    (tmp_path / "breaks.py").write_text(BREAKS)
    (tmp_path / "run.toml").write_text(f'[run]\nfallback = "{fallback}"\n')
    path = tmp_path / "run.mcap"
    args = (
        "--controller",
        f"{tmp_path / 'breaks.py'}:Breaks",
        "--config",
        str(tmp_path / "run.toml"),
    )
    up = children.run(
        up_argv(
            hub.rig,
            hub.listen[0],
            *args,
            "--mode",
            "lockstep",
            "--duration",
            "3",
            "--record",
            str(path),
            "--json",
        )
    )
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 1, up.stderr_tail()
    out = json_out(up)
    assert out["samples"] == 3001 and out["loop"]["missing_commands"] == 0
    (fault,) = out["faults"]
    assert fault == (
        f"controller breaks raised ZeroDivisionError: on purpose at sample {FAILS_AT}:"
        f" {fallback} ran from then on"
    )
    recorded = read_recording(path)
    events = [msgs.decode(msgs.Event, p) for p in recorded.payloads[msgs.key(msgs.Event, hub.rig)]]
    (said,) = [e for e in events if e.kind == msgs.EventKind.FALLBACK]
    assert said.sample == FAILS_AT and said.detail["controller"] == "breaks"
    df = analysis.load(path)
    assert len(df) == 3001 and df["boom_duty"].notna().all()  # complete: a command each sample
    duty = df[["boom_duty", "arm_duty"]].to_numpy()
    after = duty[FAILS_AT:]
    if fallback == "hold":
        np.testing.assert_array_equal(after, np.broadcast_to(duty[FAILS_AT - 1], after.shape))
    elif fallback == "zero":
        np.testing.assert_array_equal(after, 0.0)
    else:  # a controller: bumpless, then it tracks
        assert np.abs(after[0] - duty[FAILS_AT - 1]).max() < 0.05
    assert list(df["controller"].iloc[[FAILS_AT - 1, FAILS_AT]]) == ["breaks", fallback]


SLOW = '''
import time
import numpy as np
import lab


class Slow(lab.Controller):
    """Proportional, and from its 1000th step on 3 ms late every sample."""

    name = "slow"

    def reset(self, duty0):
        self.k = 0

    def step(self, measured_deg, reference_deg, dt):
        self.k += 1
        if self.k > 1000:
            time.sleep(0.003)
        return np.clip(0.2 * (reference_deg - measured_deg), -1, 1)
'''


def test_a_controller_over_its_budget_samples_in_a_row_hands_over_in_realtime(
    children: Children, hub: BusConfig, tmp_path: Path
) -> None:
    (tmp_path / "slow.py").write_text(SLOW)
    path = tmp_path / "run.mcap"
    up = children.run(
        up_argv(
            hub.rig,
            hub.listen[0],
            *("--controller", f"{tmp_path / 'slow.py'}:Slow", "--mode", "realtime"),
            *("--duration", "4", "--record", str(path), "--json"),
        )
    )
    assert up.proc.wait(timeout=RUN_TIMEOUT_S) == 1, up.stderr_tail()
    (fault,) = json_out(up)["faults"]
    assert "controller slow overran its 0.5 ms step budget 5 samples in a row" in fault, fault
    assert fault.endswith("hold ran from then on")
    df = analysis.load(path)
    assert len(df) == 4001 and (df["controller"].dropna().iloc[-100:] == "hold").all()
