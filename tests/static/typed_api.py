"""lab's public API as a user's typed module or notebook uses it: two controllers of one's
own (plain Python, and a numba kernel), runs and a comparison, a recording read back.

tests/static/test_types.py type-checks this file (mypy --strict) and never runs it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

import lab

F64 = npt.NDArray[np.float64]


class Proportional(lab.Controller):
    """u = kp e, saturated at u_max; duty = u / u_max."""

    name = "proportional"
    parameters = (
        lab.Parameter("kp_v_per_deg", "V/deg", 2.0, (0.0, 100.0), tune=(0.1, 20.0)),
        lab.Parameter("u_max_v", "V", 12.0, (0.1, 100.0)),
    )
    telemetry = (lab.Term("p", "V"), lab.Term("u", "V"))

    @classmethod
    def check(cls, params: Mapping[str, float | bool | str]) -> None:
        if params["kp_v_per_deg"] == 0:
            raise ValueError("kp_v_per_deg must be non-zero")

    def prepare(self) -> None:
        self.kp = float(self.params["kp_v_per_deg"])
        self.u_max = float(self.params["u_max_v"])

    def reset(self, duty0: np.ndarray) -> None:
        self.start = np.clip(duty0, -1.0, 1.0)

    def step(self, measured_deg: np.ndarray, reference_deg: np.ndarray, dt: float) -> np.ndarray:
        p = self.kp * (reference_deg - measured_deg)
        u = np.clip(p, -self.u_max, self.u_max)
        self.terms[:, 0], self.terms[:, 1] = p, u
        return np.asarray(u / self.u_max, dtype=np.float64)


@lab.kernel
def _pd(
    p: F64, s: F64, measured_deg: F64, reference_deg: F64, dt: float, duty: F64, t: F64
) -> None:
    for j in range(2):
        e = reference_deg[j] - measured_deg[j]
        u = min(max(p[0] * e + p[1] * (e - s[j, 0]) / dt, -12.0), 12.0)
        s[j, 0], t[j, 0], duty[j] = e, u, u / 12.0


class Pd(lab.KernelController):
    """PD as a numba kernel."""

    name = "pd"
    parameters = (
        lab.Parameter("kp_v_per_deg", "V/deg", 2.0, (0.0, 100.0)),
        lab.Parameter("kd_v_s_per_deg", "V s/deg", 0.01, (0.0, 10.0)),
    )
    telemetry = (lab.Term("u", "V"),)
    kernel = _pd
    state_size = 1

    def reset(self, duty0: np.ndarray) -> None:
        self.state[:] = 0.0


def notebook() -> None:
    run = lab.sim("fpid", trajectory="circle", model="reduced", duration=1.0, k1_per_deg=0.6)
    name: str = run.controller
    boom_max: float = float(run.metrics.loc["boom", "max_abs_error_deg"])
    print(name, boom_max, run.frame["arm_err_deg"].abs().max(), run.result.error_deg.shape)
    mine = lab.sim(Proportional, trajectory="steps", kp_v_per_deg=3.0, config="mine.toml")
    print(mine.parameters["kp_v_per_deg"], mine.model, mine.trajectory)
    print(lab.sim(Pd({"kd_v_s_per_deg": 0.02}), duration=2.0).metrics)
    table = lab.compare(["pid", "fn", Proportional, Pd()], duration=1.0, model="full")
    print(table.loc[("boom", "max_abs_error_deg")], lab.compare().columns)
    recorded = lab.load("recordings/run.mcap")
    print(lab.metrics(recorded))
