"""Reference trajectories, precomputed on the sample grid t = k dt, k = 0..n-1.

Three sources (``build``):

- ``"steps"``: the Case 1 step table (paper Table 3), each row's joint angles held from its
  start time until the next row's; rates 0. A step starts at the sample nearest to its start
  time (k = round(t_start / dt)), so the boundaries are exactly the table's for any dt that
  divides them.
- ``"circle"``: the Case 2 circle (paper: 70 mm diameter; centre, period, start and direction
  assumed, docs/MODEL.md section 5), x = xc + R cos(phi), y = yc + R sin(phi),
  phi = phi0 +/- 2 pi t / period; joint angles by IK, rates by the inverse Jacobian of the
  analytic tip velocity. "ccw" is counter-clockwise in the x-y plane (x forward, y up).
- ``"prbs"``, ``"chirp"``: excitation for identification runs (:mod:`lab.core.excitation`).
- a CSV file with header ``t,x,y`` (s, m) or ``t,boom_deg,arm_deg`` (s, deg), ``#`` comment
  and blank lines allowed, linearly interpolated onto the grid (np.interp). Rates are the exact
  derivative of that interpolant: the slope of the segment starting at or before t, 0 where
  the table is held (before its first and from its last time). Tip paths are straight lines
  in x-y between rows; their joint rates come from the inverse Jacobian.

The grid runs to the given duration (the trajectory's own length by default): n =
floor(duration / dt) + 1 samples, so the last sample is t = duration when dt divides it.
A longer duration holds the last point (steps, files) or keeps going round (circle).
Every tip point is checked for reachability as the reference is built; ``check`` then checks
the joint angles against the joint limits before a run.
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from lab.core import excitation
from lab.core.excitation import ExciteConfig
from lab.core.kinematics import (
    Singular,
    Unreachable,
    first_singular,
    first_unreachable,
    fk,
    ik,
    joint_rates,
)
from lab.errors import LabError

Array = npt.NDArray[np.float64]
JOINT_NAMES = ("joint 1 (boom)", "joint 2 (arm)")
AT_LIMIT_RAD = 1e-12  # a reference this close to its limit is on it (degrees to rad round off)
_HEADERS: dict[tuple[str, ...], Literal["xy", "deg"]] = {
    ("t", "x", "y"): "xy",
    ("t", "boom_deg", "arm_deg"): "deg",
}


class TrajectoryError(LabError, ValueError):
    """A trajectory that cannot be built or run: bad file, option or limit violation."""


@dataclass(frozen=True, slots=True)
class StepsConfig:
    """Case 1 step table: rows of (t_start in s, boom angle in deg, arm angle in deg).

    Row i holds from its t_start to the next row's (the last row to ``duration_s``, s).
    """

    rows: tuple[tuple[float, float, float], ...]
    duration_s: float

    def __post_init__(self) -> None:
        if not self.rows:
            raise ValueError("rows must hold at least one [t_start_s, boom_deg, arm_deg] row")
        if not all(math.isfinite(v) for row in self.rows for v in row):
            raise ValueError("rows must hold finite numbers")
        starts = [row[0] for row in self.rows]
        if starts[0] != 0.0:
            raise ValueError(f"rows must start at t = 0 s, got {starts[0]}")
        for before, after in itertools.pairwise(starts):
            if not after > before:
                raise ValueError(f"row start times must increase, got {after} after {before}")
        if not self.duration_s > starts[-1]:
            raise ValueError(
                f"duration_s must exceed the last row's start {starts[-1]}, got {self.duration_s}"
            )


@dataclass(frozen=True, slots=True)
class CircleConfig:
    """Case 2 circle of the arm tip.

    ``centre_deg`` are the (boom, arm) joint angles in deg whose FK is the centre;
    ``start_phase_deg`` is the start point's angle about the centre from the +x axis
    (0: the point (xc + R, yc)); ``laps`` sets the default duration, laps * period_s.
    """

    diameter_m: float
    centre_deg: tuple[float, float]
    period_s: float
    direction: Literal["ccw", "cw"]
    start_phase_deg: float
    laps: float

    def __post_init__(self) -> None:
        for name in ("diameter_m", "period_s", "laps"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")
        if not all(math.isfinite(v) for v in (*self.centre_deg, self.start_phase_deg)):
            raise ValueError("centre_deg and start_phase_deg must be finite")


@dataclass(frozen=True, slots=True)
class TrajectoryConfig:
    """The ``[trajectory]`` table: the built-in trajectories and the joint-limit margin (deg)."""

    steps: StepsConfig
    circle: CircleConfig
    excite: ExciteConfig
    limit_margin_deg: float

    def __post_init__(self) -> None:
        if not (self.limit_margin_deg >= 0 and math.isfinite(self.limit_margin_deg)):
            raise ValueError(f"limit_margin_deg must be >= 0, got {self.limit_margin_deg}")


@dataclass(frozen=True, slots=True)
class Trajectory:
    """The reference of every sample k = 0..n-1 of a run (arrays are made read-only); one
    sample of it travels as ``messages.Reference``.

    t (n,) s; angle (n, 2) rad and rate (n, 2) rad/s, columns boom, arm; x, y (n,) m, the
    arm tip; source names the trajectory in messages ("steps", "circle" or the file path).
    """

    t: Array
    angle: Array
    rate: Array
    x: Array
    y: Array
    source: str

    def __post_init__(self) -> None:
        n = self.t.shape[0] if self.t.ndim == 1 else -1
        shapes = {"t": (n,), "angle": (n, 2), "rate": (n, 2), "x": (n,), "y": (n,)}
        for name, shape in shapes.items():
            value: Array = getattr(self, name)
            if n < 1 or value.shape != shape:
                raise ValueError(f"Trajectory.{name} must have shape {shape} with n >= 1")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"Trajectory.{name} must be finite")
            value.flags.writeable = False

    def __len__(self) -> int:
        return int(self.t.shape[0])


def build(
    spec: str | Path,
    cfg: TrajectoryConfig,
    dt: float,
    duration: float | None = None,
    *,
    l1: float,
    l2: float,
) -> Trajectory:
    """The reference of ``spec`` on the grid of step dt (s).

    ``spec`` is "steps", "circle", "prbs", "chirp" or a CSV path (a Path is always a file);
    ``duration`` (s) None means the trajectory's own length; l1, l2 are the link lengths (m). Raises
    TrajectoryError for a bad file or option, Unreachable for a tip point outside the
    workspace and Singular for a tip path through a kinematic singularity.
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise TrajectoryError(f"sample time must be a finite number > 0 s, got {dt}")
    if spec == "steps":
        return _steps(cfg.steps, dt, duration, l1, l2)
    if spec == "circle":
        return _circle(cfg.circle, dt, duration, l1, l2)
    if spec in excitation.KINDS:
        t = _grid(dt, cfg.excite.duration_s if duration is None else duration)
        return _from_angles(str(spec), t, *excitation.angles(str(spec), cfg.excite, t), l1, l2)
    return _from_file(Path(spec), dt, duration, l1, l2)


def check(
    ref: Trajectory,
    limits: tuple[tuple[float, float], tuple[float, float]],
    margin_rad: float = 0.0,
) -> None:
    """Check a reference's joint angles against the joint limits before a run.

    ``limits`` are ((lo1, hi1), (lo2, hi2)) in rad (the soft limits), narrowed by margin_rad on
    each side; an angle on a limit is inside. Raises TrajectoryError naming the first
    offending sample, its time, the joint and the angle in degrees. (Reachability needs no
    check here: ``build`` refuses any tip point outside the workspace, and joint angles always
    give a reachable tip.)
    """
    lo = np.array([limits[0][0], limits[1][0]]) + margin_rad
    hi = np.array([limits[0][1], limits[1][1]]) - margin_rad
    if not np.all(lo < hi):
        raise ValueError(f"joint limits {limits} rad leave no range with margin {margin_rad} rad")
    outside = (ref.angle < lo - AT_LIMIT_RAD) | (ref.angle > hi + AT_LIMIT_RAD)
    if outside.any():
        k = int(np.argmax(outside.any(axis=1)))
        j = int(np.argmax(outside[k]))
        lo_deg, hi_deg = np.degrees(lo[j]), np.degrees(hi[j])
        raise TrajectoryError(
            f"{_at(ref.source, ref.t, k)}: {JOINT_NAMES[j]} reference "
            f"{np.degrees(ref.angle[k, j]):.2f} deg is outside its limits "
            f"[{lo_deg:.2f}, {hi_deg:.2f}] deg (soft limits less {np.degrees(margin_rad):.2f} deg)"
        )


def _at(source: str, t: Array, k: int) -> str:
    return f"{source}: sample {k} at t = {t[k]:.3f} s"


def _grid(dt: float, duration: float) -> Array:
    if not (duration >= 0 and math.isfinite(duration)):
        raise TrajectoryError(f"duration must be a finite number >= 0 s, got {duration}")
    return np.arange(math.floor(duration / dt + 1e-9) + 1) * dt


def _steps(cfg: StepsConfig, dt: float, duration: float | None, l1: float, l2: float) -> Trajectory:
    rows = np.array(cfg.rows)
    t = _grid(dt, cfg.duration_s if duration is None else duration)
    row = np.searchsorted(np.rint(rows[:, 0] / dt), np.arange(len(t)), side="right") - 1
    angle = np.radians(rows[row, 1:])
    return _from_angles("steps", t, angle, np.zeros_like(angle), l1, l2)


def _circle(
    cfg: CircleConfig, dt: float, duration: float | None, l1: float, l2: float
) -> Trajectory:
    t = _grid(dt, cfg.laps * cfg.period_s if duration is None else duration)
    xc, yc = fk(math.radians(cfg.centre_deg[0]), math.radians(cfg.centre_deg[1]), l1, l2)
    r = cfg.diameter_m / 2.0
    omega = (2.0 * math.pi / cfg.period_s) * (1.0 if cfg.direction == "ccw" else -1.0)
    phi = math.radians(cfg.start_phase_deg) + omega * t
    cos, sin = np.cos(phi), np.sin(phi)
    return _from_path(
        "circle", t, xc + r * cos, yc + r * sin, -r * omega * sin, r * omega * cos, l1, l2
    )


def _from_angles(
    source: str, t: Array, angle: Array, rate: Array, l1: float, l2: float
) -> Trajectory:
    x, y = fk(angle[:, 0], angle[:, 1], l1, l2)
    return Trajectory(t, angle, rate, x, y, source)


def _from_path(
    source: str, t: Array, x: Array, y: Array, xd: Array, yd: Array, l1: float, l2: float
) -> Trajectory:
    bad = first_unreachable(x, y, l1, l2)
    if bad is not None:
        k = bad[0]
        raise Unreachable(_at(source, t, k), float(x[k]), float(y[k]), l1, l2)
    q1, q2 = ik(x, y, l1, l2)
    bad = first_singular(q2)
    if bad is not None:
        raise Singular(_at(source, t, bad[0]), float(q2[bad[0]]))
    q1d, q2d = joint_rates(q1, q2, xd, yd, l1, l2)
    return Trajectory(t, np.stack([q1, q2], axis=1), np.stack([q1d, q2d], axis=1), x, y, source)


def _from_file(path: Path, dt: float, duration: float | None, l1: float, l2: float) -> Trajectory:
    kind, lines, table = _read_csv(path)
    tf = table[:, 0]
    if kind == "xy":
        bad = first_unreachable(table[:, 1], table[:, 2], l1, l2)
        if bad is not None:
            i = bad[0]
            raise Unreachable(f"{path} line {lines[i]}", table[i, 1], table[i, 2], l1, l2)
    t = _grid(dt, tf[-1] if duration is None else duration)
    inside = (t >= tf[0]) & (t < tf[-1])
    segment = np.clip(np.searchsorted(tf, t, side="right") - 1, 0, len(tf) - 2)
    slopes = np.diff(table[:, 1:], axis=0) / np.diff(tf)[:, None]
    value = np.stack([np.interp(t, tf, table[:, 1]), np.interp(t, tf, table[:, 2])], axis=1)
    slope = np.where(inside[:, None], slopes[segment], 0.0)
    if kind == "xy":
        return _from_path(str(path), t, value[:, 0], value[:, 1], slope[:, 0], slope[:, 1], l1, l2)
    return _from_angles(str(path), t, np.radians(value), np.radians(slope), l1, l2)


def _read_csv(path: Path) -> tuple[Literal["xy", "deg"], list[int], Array]:
    """Header kind, file line number of each data row, and the (m, 3) table of a CSV file."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        if path.suffix == "":  # a name, not a file's: list the names
            names = ", ".join(["steps", "circle", *excitation.KINDS])
            raise TrajectoryError(
                f"unknown trajectory {str(path)!r}: one of {names}, a CSV file or a recording"
            ) from None
        raise TrajectoryError(f"{path}: trajectory file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else exc.reason
        raise TrajectoryError(f"{path}: cannot read trajectory file: {reason}") from None
    rows = [
        (number, [cell.strip() for cell in next(csv.reader([line]))])
        for number, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    header = tuple(rows[0][1]) if rows else ()
    if header not in _HEADERS:
        expected = " or ".join(repr(",".join(h)) for h in _HEADERS)
        raise TrajectoryError(f"{path}: unknown header {','.join(header)!r} (expected {expected})")
    data = rows[1:]
    if len(data) < 2:
        raise TrajectoryError(f"{path}: needs at least 2 data rows, got {len(data)}")
    table = np.array([_numbers(path, number, cells) for number, cells in data])
    lines = [number for number, _ in data]
    if table[0, 0] < 0:
        raise TrajectoryError(f"{path} line {lines[0]}: t = {table[0, 0]} s is negative")
    steps = np.diff(table[:, 0])
    if not np.all(steps > 0):
        i = int(np.argmax(steps <= 0)) + 1
        raise TrajectoryError(
            f"{path} line {lines[i]}: t = {table[i, 0]} s does not increase "
            f"(previous row: {table[i - 1, 0]} s)"
        )
    return _HEADERS[header], lines, table


def _numbers(path: Path, number: int, cells: list[str]) -> list[float]:
    if len(cells) != 3:
        raise TrajectoryError(f"{path} line {number}: expected 3 values, got {len(cells)}")
    values = []
    for cell in cells:
        try:
            value = float(cell)
        except ValueError:
            raise TrajectoryError(f"{path} line {number}: {cell!r} is not a number") from None
        if not math.isfinite(value):
            raise TrajectoryError(f"{path} line {number}: {cell!r} is not a finite number")
        values.append(value)
    return values
