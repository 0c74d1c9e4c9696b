"""Reference trajectories: Table 3 steps, the Case 2 circle, CSV files, limit checks."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from lab.config import build as build_config
from lab.config import load_section
from lab.core.kinematics import Singular, Unreachable, fk, ik, jacobian
from lab.core.rig import RigParams
from lab.core.trajectory import (
    CircleConfig,
    StepsConfig,
    Trajectory,
    TrajectoryConfig,
    TrajectoryError,
    build,
    check,
)
from lab.errors import ConfigError

CFG = load_section("trajectory", TrajectoryConfig)
LINKS = load_section("rig", RigParams).links
L1, L2 = LINKS.boom_length_m, LINKS.arm_length_m  # m, the default rig's
DT = 0.001
TABLE_3 = [  # paper Table 3: (t from, t to) s, boom deg, arm deg
    ((0, 15), 12, 16),
    ((15, 30), 21, 30),
    ((30, 45), 30, 45),
    ((45, 60), 45, 60),
    ((60, 75), 30, 36),
    ((75, 100), 15, 24),
    ((100, 120), 0, 0),
]
# End stops of docs/MODEL.md section 2 (the rig module derives them from the cylinder strokes).
LIMITS = ((math.radians(-19.5), math.radians(77.7)), (math.radians(-24.1), math.radians(88.8)))


def _circle(**changes: object) -> TrajectoryConfig:
    return dataclasses.replace(CFG, circle=dataclasses.replace(CFG.circle, **changes))


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "path.csv"
    path.write_text(text)
    return path


def test_config_builds_from_default_toml() -> None:
    assert [(row[0], row[1], row[2]) for row in CFG.steps.rows] == [
        (t0, boom, arm) for (t0, _), boom, arm in TABLE_3
    ]
    assert CFG.steps.duration_s == 120.0
    assert CFG.circle.diameter_m == 0.070
    assert CFG.circle.centre_deg == (20.0, 60.0)
    assert (CFG.circle.period_s, CFG.circle.direction, CFG.circle.laps) == (20.0, "ccw", 2.0)


@pytest.mark.parametrize(
    "table, message",
    [
        ({"rows": [[1.0, 0.0, 0.0]], "duration_s": 5.0}, "start at t = 0"),
        ({"rows": [[0.0, 0.0, 0.0], [0.0, 1.0, 1.0]], "duration_s": 5.0}, "must increase"),
        ({"rows": [[0.0, 0.0, 0.0], [6.0, 1.0, 1.0]], "duration_s": 5.0}, "duration_s"),
        ({"rows": [], "duration_s": 5.0}, "at least one"),
    ],
)
def test_steps_config_is_validated(table: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        build_config(StepsConfig, table, "trajectory.steps")


def test_circle_config_is_validated() -> None:
    with pytest.raises(ValueError, match="diameter_m"):
        dataclasses.replace(CFG.circle, diameter_m=0.0)
    with pytest.raises(ConfigError, match="direction"):
        table = {f.name: getattr(CFG.circle, f.name) for f in dataclasses.fields(CircleConfig)}
        build_config(CircleConfig, {**table, "direction": "up"}, "trajectory.circle")


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.01])
def test_steps_hold_table_3_with_exact_boundaries(dt: float) -> None:
    ref = build("steps", CFG, dt, l1=L1, l2=L2)
    assert len(ref) == round(120 / dt) + 1 and ref.t[-1] == pytest.approx(120.0)
    for (t0, t1), boom, arm in TABLE_3:
        first, last = round(t0 / dt), round(t1 / dt) - 1
        for k in (first, last):
            assert tuple(ref.angle[k]) == (math.radians(boom), math.radians(arm)), k
    assert tuple(ref.angle[-1]) == (0.0, 0.0)
    assert not ref.rate.any()
    x, y = fk(ref.angle[:, 0], ref.angle[:, 1], L1, L2)
    np.testing.assert_array_equal(ref.x, x)
    np.testing.assert_array_equal(ref.y, y)


def test_steps_duration_holds_the_last_row_or_truncates() -> None:
    longer = build("steps", CFG, DT, duration=130.0, l1=L1, l2=L2)
    assert len(longer) == 130001 and tuple(longer.angle[-1]) == (0.0, 0.0)
    shorter = build("steps", CFG, DT, duration=20.0, l1=L1, l2=L2)
    assert len(shorter) == 20001
    np.testing.assert_array_equal(shorter.angle, longer.angle[:20001])


def test_circle_lies_on_the_circle_and_starts_at_xc_plus_r() -> None:
    ref = build("circle", CFG, DT, l1=L1, l2=L2)
    xc, yc = fk(math.radians(20.0), math.radians(60.0), L1, L2)
    assert len(ref) == 40001  # two 20 s laps, both ends included
    np.testing.assert_allclose(np.hypot(ref.x - xc, ref.y - yc), 0.035, atol=1e-12)
    assert (ref.x[0], ref.y[0]) == pytest.approx((xc + 0.035, yc), abs=1e-12)
    x, y = fk(ref.angle[:, 0], ref.angle[:, 1], L1, L2)
    np.testing.assert_allclose(np.stack([x, y]), np.stack([ref.x, ref.y]), atol=1e-12)
    assert np.degrees(ref.angle.min(axis=0)) == pytest.approx([16.33, 48.78], abs=0.01)
    assert np.degrees(ref.angle.max(axis=0)) == pytest.approx([23.98, 69.64], abs=0.01)


def test_circle_period_phase_and_diameter_follow_the_config() -> None:
    ref = build(
        "circle", _circle(period_s=8.0, diameter_m=0.05, start_phase_deg=90.0), DT, l1=L1, l2=L2
    )
    assert len(ref) == 16001
    xc, yc = fk(math.radians(20.0), math.radians(60.0), L1, L2)
    assert (ref.x[0], ref.y[0]) == pytest.approx((xc, yc + 0.025), abs=1e-12)
    for k in (8000, 16000):  # back at the start after each period
        np.testing.assert_allclose(ref.angle[k], ref.angle[0], atol=1e-12)
    assert (ref.x[2000], ref.y[2000]) == pytest.approx((xc - 0.025, yc), abs=1e-12)  # quarter lap
    assert len(build("circle", CFG, DT, duration=50.0, l1=L1, l2=L2)) == 50001  # continues round


@pytest.mark.parametrize("direction, sign", [("ccw", 1.0), ("cw", -1.0)])
def test_circle_direction(direction: str, sign: float) -> None:
    ref = build("circle", _circle(direction=direction), DT, l1=L1, l2=L2)
    xc, yc = fk(math.radians(20.0), math.radians(60.0), L1, L2)
    tip_rate = np.einsum("nij,nj->ni", jacobian(ref.angle[:, 0], ref.angle[:, 1], L1, L2), ref.rate)
    turning = (ref.x - xc) * tip_rate[:, 1] - (ref.y - yc) * tip_rate[:, 0]
    assert np.all(sign * turning > 0)
    assert sign * (ref.y[1] - ref.y[0]) > 0


def test_circle_rates_agree_with_finite_differences_of_the_angles() -> None:
    ref = build("circle", CFG, DT, l1=L1, l2=L2)
    numeric = np.gradient(ref.angle, DT, axis=0)
    np.testing.assert_allclose(ref.rate[1:-1], numeric[1:-1], atol=1e-8)
    speed = np.hypot(
        *np.einsum("nij,nj->in", jacobian(ref.angle[:, 0], ref.angle[:, 1], L1, L2), ref.rate)
    )
    np.testing.assert_allclose(speed, math.pi * 0.070 / 20.0, rtol=1e-12)


def test_circle_outside_the_workspace_names_the_sample() -> None:
    with pytest.raises(Unreachable, match=r"^circle: sample 0 at t = 0\.000 s: point"):
        build("circle", _circle(centre_deg=(0.0, 0.0)), DT, l1=L1, l2=L2)
    # Centre (d, 0) with |p|^2 = d^2 + R^2 + 2 d R cos(phi) = (l1 + l2)^2 at phi = -60 deg:
    # starting at phi = -90 deg it leaves the workspace after 1/12 lap, t = 20/12 s.
    r, r_max = 0.035, L1 + L2
    centre = ik((math.sqrt(4 * r_max**2 - 3 * r**2) - r) / 2, 0.0, L1, L2)
    centre_deg = (math.degrees(centre[0]), math.degrees(centre[1]))
    with pytest.raises(Unreachable, match=r"^circle: sample 1667 at t = 1\.667 s: point"):
        build("circle", _circle(centre_deg=centre_deg, start_phase_deg=-90.0), DT, l1=L1, l2=L2)


def test_circle_through_a_singularity_is_refused() -> None:
    q1, q2 = ik(L1 + L2 - 0.035, 0.0, L1, L2)  # touches the outer edge at its start point
    with pytest.raises(Singular, match=r"^circle: sample 0 at t = 0\.000 s: arm angle"):
        build("circle", _circle(centre_deg=(math.degrees(q1), math.degrees(q2))), DT, l1=L1, l2=L2)


def test_joint_file_is_interpolated_with_exact_slopes(tmp_path: Path) -> None:
    path = _write(tmp_path, "# comment\nt,boom_deg,arm_deg\n0.5,10,20\n\n1.5,20,0\n2.0,20,0\n")
    ref = build(path, CFG, DT, l1=L1, l2=L2)
    assert len(ref) == 2001 and ref.source == str(path)
    expected = {
        0: (10, 20, 0, 0),
        500: (10, 20, 10, -20),
        1000: (15, 10, 10, -20),
        1499: (19.99, 0.02, 10, -20),
        1500: (20, 0, 0, 0),
        2000: (20, 0, 0, 0),
    }
    for k, (boom, arm, boom_rate, arm_rate) in expected.items():
        np.testing.assert_allclose(np.degrees(ref.angle[k]), [boom, arm], atol=1e-9)
        np.testing.assert_allclose(np.degrees(ref.rate[k]), [boom_rate, arm_rate], atol=1e-9)
    longer = build(str(path), CFG, DT, duration=3.0, l1=L1, l2=L2)
    assert len(longer) == 3001
    np.testing.assert_allclose(np.degrees(longer.angle[-1]), [20, 0], atol=1e-12)


def test_xy_file_is_interpolated_in_cartesian_space(tmp_path: Path) -> None:
    path = _write(tmp_path, "t,x,y\n0,0.60,0.50\n1,0.64,0.50\n2,0.64,0.46\n")
    ref = build(path, CFG, DT, l1=L1, l2=L2)
    assert (ref.x[500], ref.y[500]) == pytest.approx((0.62, 0.50), abs=1e-12)
    assert (ref.x[1500], ref.y[1500]) == pytest.approx((0.64, 0.48), abs=1e-12)
    x, y = fk(ref.angle[:, 0], ref.angle[:, 1], L1, L2)
    np.testing.assert_allclose(np.stack([x, y]), np.stack([ref.x, ref.y]), atol=1e-12)
    tip_rate = np.einsum("nij,nj->ni", jacobian(ref.angle[:, 0], ref.angle[:, 1], L1, L2), ref.rate)
    np.testing.assert_allclose(tip_rate[500], [0.04, 0.0], atol=1e-12)
    np.testing.assert_allclose(tip_rate[1500], [0.0, -0.04], atol=1e-12)
    np.testing.assert_allclose(tip_rate[-1], [0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", r"unknown header '' \(expected 't,x,y' or 't,boom_deg,arm_deg'\)"),
        ("time,x,y\n0,0.6,0.5\n1,0.6,0.5\n", "unknown header 'time,x,y'"),
        ("t,x,y\n0,0.6,0.5\n1,abc,0.5\n", r"line 3: 'abc' is not a number"),
        ("t,x,y\n0,0.6,0.5\n1,nan,0.5\n", r"line 3: 'nan' is not a finite number"),
        ("t,x,y\n0,0.6,0.5\n1,0.6\n", "line 3: expected 3 values, got 2"),
        ("t,x,y\n0,0.6,0.5\n", "needs at least 2 data rows, got 1"),
        ("t,x,y\n0,0.6,0.5\n1,0.6,0.5\n1,0.6,0.5\n", r"line 4: t = 1\.0 s does not increase"),
        ("t,x,y\n-1,0.6,0.5\n1,0.6,0.5\n", r"line 2: t = -1\.0 s is negative"),
    ],
)
def test_bad_file_gives_one_line_error_naming_it(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(TrajectoryError, match=message) as info:
        build(path, CFG, DT, l1=L1, l2=L2)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_missing_or_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(TrajectoryError, match=r"nope\.csv: trajectory file not found"):
        build(tmp_path / "nope.csv", CFG, DT, l1=L1, l2=L2)
    names = r"^unknown trajectory 'square': one of steps, circle, prbs, chirp, a CSV file"
    with pytest.raises(TrajectoryError, match=names):
        build("square", CFG, DT, l1=L1, l2=L2)
    with pytest.raises(TrajectoryError, match="cannot read trajectory file"):
        build(tmp_path, CFG, DT, l1=L1, l2=L2)
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00t,x,y")
    with pytest.raises(TrajectoryError, match="cannot read trajectory file"):
        build(tmp_path / "bin.csv", CFG, DT, l1=L1, l2=L2)


def test_unreachable_file_rows_and_segments_are_named(tmp_path: Path) -> None:
    path = _write(tmp_path, "t,x,y\n0,0.6,0.5\n1,1.0,0.5\n")
    with pytest.raises(Unreachable, match=r"path\.csv line 3: point \(x, y\) = \(1\.0000, 0\.5"):
        build(path, CFG, DT, l1=L1, l2=L2)
    # x = 0.5 - t at y = 0.1 enters the hole r < 0.315 m round the pivot after
    # t = 0.5 - sqrt(0.315^2 - 0.1^2) = 0.2013 s, between two reachable rows.
    path = _write(tmp_path, "t,x,y\n0,0.5,0.1\n1,-0.5,0.1\n")
    with pytest.raises(Unreachable, match=r"path\.csv: sample 202 at t = 0\.202 s: point"):
        build(path, CFG, DT, l1=L1, l2=L2)


@pytest.mark.parametrize("name", ["square_xy.csv", "joint_ramps.csv"])
def test_example_files_build_and_pass_the_limits(name: str) -> None:
    ref = build(Path(__file__).resolve().parents[2] / "configs" / name, CFG, DT, l1=L1, l2=L2)
    check(ref, LIMITS, math.radians(CFG.limit_margin_deg))


def test_builtin_trajectories_pass_the_limits() -> None:
    for spec in ("steps", "circle"):
        check(build(spec, CFG, DT, l1=L1, l2=L2), LIMITS, math.radians(CFG.limit_margin_deg))


def test_check_names_the_first_sample_outside_the_limits() -> None:
    ref = build("steps", CFG, DT, l1=L1, l2=L2)
    arm_max_50 = (LIMITS[0], (LIMITS[1][0], math.radians(50.0)))
    with pytest.raises(
        TrajectoryError,
        match=r"^steps: sample 45000 at t = 45\.000 s: joint 2 \(arm\) reference 60\.00 deg "
        r"is outside its limits \[-24\.10, 50\.00\] deg",
    ):
        check(ref, arm_max_50)
    boom_max_46 = ((LIMITS[0][0], math.radians(46.0)), LIMITS[1])
    check(ref, boom_max_46, margin_rad=math.radians(0.5))  # 45 deg is inside 46 - 0.5
    with pytest.raises(TrajectoryError, match=r"sample 45000 at t = 45\.000 s: joint 1 \(boom\)"):
        check(ref, boom_max_46, margin_rad=math.radians(1.5))
    boom_min_1 = ((math.radians(1.0), LIMITS[0][1]), LIMITS[1])
    with pytest.raises(TrajectoryError, match=r"sample 100000 at t = 100\.000 s: joint 1 .* 0\.00"):
        check(ref, boom_min_1)


def test_reference_is_read_only_and_checks_shapes() -> None:
    ref = build("circle", CFG, DT, duration=1.0, l1=L1, l2=L2)
    with pytest.raises(ValueError):
        ref.angle[0, 0] = 1.0
    with pytest.raises(ValueError, match="angle must have shape"):
        Trajectory(np.zeros(3), np.zeros((3, 3)), np.zeros((3, 2)), np.zeros(3), np.zeros(3), "x")


@pytest.mark.parametrize("dt, duration", [(0.0, None), (-1e-3, None), (DT, -1.0), (DT, math.inf)])
def test_bad_sample_time_or_duration(dt: float, duration: float | None) -> None:
    with pytest.raises(TrajectoryError, match="must be a finite number"):
        build("steps", CFG, dt, duration, l1=L1, l2=L2)
