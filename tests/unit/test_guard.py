"""A failing controller hands over to the fallback: at the sample it raised or returned no
duty, after the samples it overran, bumpless to a controller, and said in one event."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lab.core.control import Controller
from lab.core.fallback import Guarded
from lab.core.messages import EventKind
from lab.core.switch import Switchable
from lab.plugins import available

DT = 1e-3
REF = np.array([2.0, -1.0])


class Breaks(Controller):
    """Proportional until sample ``at`` of its own count, then ``how``."""

    name = "breaks"
    at, how = 50, "raise"

    def reset(self, duty0: np.ndarray) -> None:
        self.k = 0

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        self.k += 1
        if self.k > self.at:
            if self.how == "raise":
                raise ZeroDivisionError("on purpose")
            return np.array([math.nan, 0.0]) if self.how == "nan" else np.zeros(3)
        return 0.1 * (reference_deg - measured_deg)


def guarded(fallback: str, how: str = "raise", **kw: float) -> Guarded:
    makers = {name: f.cls for name, f in available().items()}
    breaks = type("B", (Breaks,), {"how": how})
    return Guarded(Switchable({**makers, "breaks": breaks}, "breaks"), fallback, **kw)


@pytest.mark.parametrize("how", ["raise", "nan", "shape"])
@pytest.mark.parametrize("fallback", ["hold", "zero"])
def test_a_failing_step_hands_over_at_that_sample(how: str, fallback: str) -> None:
    g = guarded(fallback, how)
    for k in range(50):
        duty, notice = g.step(k, np.zeros(2), REF, DT)
        assert notice is None
    last = duty.copy()
    duty, notice = g.step(50, np.zeros(2), REF, DT)
    assert notice is not None and notice.kind == EventKind.FALLBACK and notice.sample == 50
    assert notice.detail["controller"] == "breaks" and notice.detail["fallback"] == fallback
    why = {"raise": "raised ZeroDivisionError: on purpose", "nan": "not two finite", "shape": "not"}
    assert why[how] in notice.detail["reason"]
    expected = last if fallback == "hold" else np.zeros(2)
    for k in range(51, 60):
        np.testing.assert_array_equal(duty, expected)
        duty, notice = g.step(k, np.zeros(2), REF, DT)
        assert notice is None
    assert g.failed == "breaks" and g.active.name == fallback


def test_a_controller_as_fallback_starts_bumpless_from_the_last_duty() -> None:
    g = guarded("fpid")
    for k in range(50):
        last, _ = g.step(k, np.zeros(2), REF, DT)
    duty, notice = g.step(50, np.zeros(2), REF, DT)
    assert notice is not None and g.active.name == "fpid"
    np.testing.assert_allclose(duty, last, atol=1e-12)


def test_overruns_in_a_row_hand_over_at_the_next_sample() -> None:
    g = guarded("zero", budget_s=0.5e-3, overruns=3)
    for k, spent in enumerate([0.6e-3, 0.6e-3, 0.1e-3, 0.6e-3, 0.6e-3]):  # never 3 in a row
        g.step(k, np.zeros(2), REF, DT)
        assert g.timed(k, spent) is None
    g.step(5, np.zeros(2), REF, DT)
    notice = g.timed(5, 0.7e-3)
    assert (
        notice is not None
        and notice.sample == 5
        and "3 samples in a row" in notice.detail["reason"]
    )
    duty, _ = g.step(6, np.zeros(2), REF, DT)
    np.testing.assert_array_equal(duty, np.zeros(2))
    assert g.timed(6, 1.0) is None  # the fallback itself is not timed out


def test_an_unknown_fallback_is_refused() -> None:
    with pytest.raises(ValueError, match="fallback 'nope' is not one of hold, zero, fn"):
        guarded("nope")


def test_lab_sim_names_a_controller_that_raises_in_one_line(tmp_path) -> None:
    from typer.testing import CliRunner

    from lab.cli import app

    (tmp_path / "bad.py").write_text(
        "import lab\n\n\nclass Bad(lab.Controller):\n    name = 'bad'\n\n"
        "    def reset(self, duty0):\n        pass\n\n"
        "    def step(self, measured_deg, reference_deg, dt):\n        return 1 / 0\n"
    )
    result = CliRunner().invoke(app, ["sim", "-c", f"{tmp_path / 'bad.py'}:Bad", "--duration", "1"])
    assert result.exit_code == 1
    assert result.stderr.strip() == (
        "lab: controller bad failed at sample 0: ZeroDivisionError: division by zero"
        " (lab up runs on with [run] fallback)"
    )
