"""lab.analysis: recordings of a real simulate() run into pandas, metrics and info."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.writer import Writer

from lab import analysis as la
from lab import runplan
from lab.analysis.frames import in_frame
from lab.core import loop
from lab.core import messages as m
from lab.core.fuzzy_neural import FuzzyNeural
from lab.core.loop import SimResult
from lab.recording import RecordingError, RecordingWriter, TruncatedRecordingWarning

RIG = "excavator"
T0 = 1_700_000_000_000_000_000  # ns, wall clock of sample 0
DT_NS = 1_000_000
N = 600  # samples: 0.6 s of the circle
T = {t.name: i for i, t in enumerate(FuzzyNeural.telemetry)}  # the run's terms by name
TEL = m.telemetry_of(FuzzyNeural)


@pytest.fixture(scope="module")
def result() -> SimResult:
    p = runplan.plan("fn", "circle", duration_s=(N - 1) * 1e-3)
    return loop.simulate(p.config.rig, p.controller.make(), p.reference, p.dt)


def messages_of(r: SimResult, k: int) -> list[m.Message]:
    """Sample k of a run as the daemons publish it, field by field."""
    stamp, terms, truth = m.stamp_from_ns(T0 + k * DT_NS), r.telemetry[0].values[k], r.truth[k]
    pair = lambda a: (float(a[0]), float(a[1]))  # noqa: E731
    fields = {name: pair(truth[at]) for name, at in m.TRUTH_VALUES.items()}
    ref = r.reference
    telemetry = m.telemetry_type(
        r.controller, tuple((t.name, t.unit) for t in r.telemetry[0].terms)
    )
    named = {t.name: pair(terms[:, i]) for i, t in enumerate(r.telemetry[0].terms)}
    return [
        m.RigState(
            stamp,
            k,
            float(ref.t[k]),
            pair(r.measured[k]),
            (int(r.counts[k, 0]), int(r.counts[k, 1])),
        ),
        m.Reference(
            stamp, k, pair(ref.angle[k]), pair(ref.rate[k]), float(ref.x[k]), float(ref.y[k])
        ),
        m.RigTruth(stamp, k, **fields),
        m.Command(stamp, k, pair(r.duty[k])),
        telemetry(stamp, k, pair(ref.angle[k] - r.measured[k]), **named),
    ]


def record(
    path: Path,
    r: SimResult,
    *,
    skip: dict[str, range] | None = None,
    compression: str = "zstd",
    copy_at: tuple[int, Path] | None = None,
    rig_name: str = RIG,
) -> None:
    """Record run r as the recorder would (log time = stamp + 100 us); ``skip`` drops the
    given samples of topics (by suffix); ``copy_at`` copies the open file mid-run (a kill)."""
    run = {
        "controller": "fn",
        "trajectory": "circle",
        "mode": "lockstep",
        "rig": rig_name,
        "sample_time_s": repr(r.dt),
        "command_line": "pytest",
    }
    with RecordingWriter(path, compression=compression, flush_interval_ns=50 * DT_NS) as w:
        w.start(run, time_ns=T0)
        for k in range(len(r.measured)):
            for msg in messages_of(r, k):
                if k not in (skip or {}).get(type(msg).SUFFIX, ()):
                    w.write(m.key(type(msg), rig_name), m.encode(msg), T0 + k * DT_NS + 100_000)
            if k in (0, len(r.measured) - 1):
                event = m.Event(
                    m.stamp_from_ns(T0 + k * DT_NS),
                    k,
                    "device",
                    "started" if k == 0 else "finished",
                    {},
                )
                w.write(m.key(m.Event, rig_name), m.encode(event), T0 + k * DT_NS + 50_000)
            if copy_at and k == copy_at[0]:
                shutil.copy(path, copy_at[1])


@pytest.fixture(scope="module")
def recording(result: SimResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    record(path, result)
    return path


COLUMNS = {
    "sample",
    "ref_x_m",
    "ref_y_m",
    "x_m",
    "y_m",
    "controller",
    *(
        f"{j}_{c}"
        for j in ("boom", "arm")
        for c in (
            "deg",
            "counts",
            "ref_deg",
            "ref_rate_deg_s",
            "err_deg",
            "true_deg",
            "rate_deg_s",
            "stroke_mm",
            "pressure_a_mpa",
            "pressure_b_mpa",
            "motor_rpm",
            "current_a",
            "voltage_v",
            "duty",
            "p_v",
            "i_v",
            "d_v",
            "fuzzy",
            "w1",
            "w2",
            "w3",
            "u_v",
        )
    ),
}


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_load_gives_the_published_values_in_named_units(
    result: SimResult, tmp_path: Path, compression: str
) -> None:
    path = tmp_path / "run.mcap"
    record(path, result, compression=compression)
    df = la.load(path)
    assert set(df.columns) == COLUMNS and len(df) == N
    assert df.index.name == "t_s" and df.attrs["sample_time_s"] == result.dt
    np.testing.assert_allclose(df.index, np.arange(N) * 1e-3, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(df["sample"], np.arange(N))
    rad, ok = 180.0 / math.pi, dict(rtol=1e-14, atol=0)
    np.testing.assert_allclose(df[["boom_deg", "arm_deg"]], result.measured * rad, **ok)
    np.testing.assert_array_equal(df[["boom_counts", "arm_counts"]], result.counts)
    np.testing.assert_allclose(
        df[["boom_ref_deg", "arm_ref_deg"]], result.reference.angle * rad, **ok
    )
    np.testing.assert_allclose(
        df[["boom_err_deg", "arm_err_deg"]], result.error_deg, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_array_equal(df[["boom_duty", "arm_duty"]], result.duty)
    np.testing.assert_allclose(
        df[["boom_pressure_a_mpa", "arm_pressure_a_mpa"]], result.truth[:, 6:8] / 1e6, **ok
    )
    np.testing.assert_allclose(df["arm_motor_rpm"], result.truth[:, 11] * 60 / (2 * math.pi), **ok)
    np.testing.assert_array_equal(df["arm_w2"], result.telemetry[0].values[:, 1, T["w2"]])
    np.testing.assert_array_equal(df["boom_u_v"], result.telemetry[0].values[:, 0, T["u"]])
    np.testing.assert_array_equal(df["ref_x_m"], result.reference.x)
    assert (df["controller"] == "fn").all() and isinstance(
        df["controller"].dtype, pd.CategoricalDtype
    )
    x, y = df.loc[0.0, ["x_m", "y_m"]]
    assert (
        math.hypot(x - df["ref_x_m"].iloc[0], y - df["ref_y_m"].iloc[0]) < 2e-3
    )  # within the encoder counts


def test_load_and_frame_from_sim_agree(result: SimResult, recording: Path) -> None:
    pd.testing.assert_frame_equal(la.load(recording), la.frame_from_sim(result, la.default_links()))


def test_the_scan_of_any_file_gives_the_same_frame(recording: Path) -> None:
    scan = la.scan_file(recording)  # the path of truncated and unindexed files
    tables = {d.cls.SUFFIX: d.rows for d in scan.topics.values() if in_frame(d.cls.SUFFIX)}
    pd.testing.assert_frame_equal(la.frame(tables, 1e-3, la.default_links()), la.load(recording))


def test_load_topics_keeps_times_and_fields_apart(result: SimResult, recording: Path) -> None:
    topics = la.load_topics(recording)
    assert set(topics) == {m.key(c, RIG) for c in (*m.TYPES, TEL)}
    state = topics[m.key(m.RigState, RIG)]
    np.testing.assert_array_equal(state["log_time"], T0 + np.arange(N) * DT_NS + 100_000)
    np.testing.assert_array_equal(state["publish_time"], T0 + np.arange(N) * DT_NS)
    np.testing.assert_array_equal(state["sequence"], np.arange(N))
    np.testing.assert_array_equal(state["angle_arm_rad"], result.measured[:, 1])
    tel = topics[m.key(TEL, RIG)]
    np.testing.assert_array_equal(tel["w3_arm"], result.telemetry[0].values[:, 1, T["w3"]])
    assert {"p_boom_v", "error_arm_rad", "u_arm_v"} <= set(tel.columns)
    events = topics[m.key(m.Event, RIG)]
    assert list(events["kind"]) == ["started", "finished"] and list(events["sample"]) == [0, N - 1]


def test_a_truncated_copy_loads_every_intact_sample_with_a_warning(
    result: SimResult, tmp_path: Path
) -> None:
    cut = tmp_path / "cut.mcap"
    record(tmp_path / "run.mcap", result, copy_at=(N // 2, cut))
    with pytest.warns(TruncatedRecordingWarning, match="intact messages"):
        df = la.load(cut)
    assert 0 < len(df) <= N // 2 + 1
    np.testing.assert_array_equal(df["boom_counts"], result.counts[: len(df), 0])
    with pytest.warns(TruncatedRecordingWarning):
        assert la.info(cut)["complete"] is False


def test_samples_a_topic_lacks_are_nan_and_counted_as_gaps(
    result: SimResult, tmp_path: Path
) -> None:
    path = tmp_path / "gaps.mcap"
    record(path, result, skip={TEL.SUFFIX: range(100, 110), m.RigState.SUFFIX: range(N - 5, N)})
    df = la.load(path)
    assert len(df) == N
    assert df["boom_p_v"].iloc[100:110].isna().all() and df["boom_p_v"].notna().sum() == N - 10
    assert df["controller"].iloc[100:110].isna().all()  # no telemetry: no controller known
    assert (df["controller"].iloc[:100] == "fn").all()
    assert df["arm_deg"].iloc[-5:].isna().all() and df["arm_err_deg"].iloc[-5:].isna().all()
    np.testing.assert_array_equal(df["arm_duty"], result.duty[:, 1])
    topics = la.info(path)["topics"]
    tel = topics[m.key(TEL, RIG)]
    assert (tel["count"], tel["gaps"], tel["missing"], tel["backwards"]) == (N - 10, 1, 10, 0)
    assert topics[m.key(m.RigState, RIG)]["last_sample"] == N - 6


def test_topics_narrow_the_frame(recording: Path) -> None:
    df = la.load(recording, topics=["rig/state", m.key(m.Command, RIG)])
    assert set(df.columns) == {
        "sample",
        "boom_deg",
        "arm_deg",
        "boom_counts",
        "arm_counts",
        "x_m",
        "y_m",
        "boom_duty",
        "arm_duty",
    }


def test_an_unchunked_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "flat.mcap"
    schema = m.schema(m.Command)
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start("lab", "test")
        channel = w.register_channel(
            m.key(m.Command, RIG),
            "cdr",
            w.register_schema(schema.name, schema.encoding, schema.data),
        )
        for k in range(5):
            msg = m.Command(m.stamp_from_ns(k), k, (0.1 * k, -0.1 * k))
            w.add_message(channel, k, m.encode(msg), k, k)
        w.finish()
    df = la.load(path)
    np.testing.assert_allclose(df["arm_duty"], -0.1 * np.arange(5))
    assert "controller" not in df  # no telemetry, no controller known


def test_a_file_of_two_rigs_needs_a_choice(tmp_path: Path) -> None:
    path = tmp_path / "two.mcap"
    with RecordingWriter(path) as w:
        w.start({"sample_time_s": "0.001"}, time_ns=0)
        for k in range(3):
            for rig_name, angle in (("left", 0.1), ("right", 0.2)):
                msg = m.RigState(m.Time(0, k), k, k * 1e-3, (angle, angle), (1, 1))
                w.write(m.key(m.RigState, rig_name), m.encode(msg), k)
    with pytest.raises(RecordingError, match="several rigs"):
        la.load(path)
    np.testing.assert_allclose(la.load(path, rig="right")["boom_deg"], math.degrees(0.2))


def test_not_an_mcap_file_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"hello world, not mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        la.load(path)


def test_info_describes_the_run(recording: Path) -> None:
    out = la.info(recording)
    assert out["complete"] and not out["problems"] and out["samples"] == N
    assert out["duration_s"] == pytest.approx((N - 1) * 1e-3)
    assert out["run"]["controller"] == "fn" and out["rig"] == RIG
    state = out["topics"][m.key(m.RigState, RIG)]
    assert state["count"] == N and state["rate_hz"] == pytest.approx(1000.0) and state["gaps"] == 0
    assert [e["kind"] for e in out["events"]] == ["started", "finished"]
    assert out["metrics"] == la.metrics(la.load(recording)).to_dict("index")
    assert out["steps"] is None


# ---- metrics on hand-made frames ----


def frame(t: np.ndarray, **cols: np.ndarray) -> pd.DataFrame:
    df = pd.DataFrame(cols, index=pd.Index(t, name="t_s"))
    df.attrs["sample_time_s"] = float(t[1] - t[0])
    return df


def test_metrics_match_hand_computed_values() -> None:
    df = frame(
        np.arange(4) * 0.1,
        boom_err_deg=np.array([1.0, -1.0, 2.0, 0.0]),
        arm_err_deg=np.array([0.5, 0.5, -0.5, np.nan]),
    )
    out = la.metrics(df)  # the NaN row is left out of both joints
    assert list(out.index) == ["boom", "arm"]
    assert out.loc["boom"].to_dict() == pytest.approx(
        {
            "max_abs_error_deg": 2.0,
            "rms_error_deg": math.sqrt(2.0),
            "iae_deg_s": 0.4,
            "p2p_error_deg": 3.0,
        }
    )
    assert out.loc["arm"].to_dict() == pytest.approx(
        {"max_abs_error_deg": 0.5, "rms_error_deg": 0.5, "iae_deg_s": 0.15, "p2p_error_deg": 1.0}
    )


def test_metrics_need_the_errors() -> None:
    with pytest.raises(la.AnalysisError, match="boom_err_deg"):
        la.metrics(frame(np.arange(3) * 0.1, boom_deg=np.zeros(3)))


def test_step_metrics_match_hand_computed_values() -> None:
    n = 1000  # dt 0.1 s; boom steps 0 -> 10 deg at sample 100 and 10 -> 4 deg at sample 600
    ref = np.where(np.arange(n) < 100, 0.0, np.where(np.arange(n) < 600, 10.0, 4.0))
    y = np.zeros(n)
    y[100:600] = 10.1
    y[100:110] = [0, 2, 4, 6, 8, 10, 12, 11, 10.5, 10.1]
    y[600:] = 3.9
    y[600:602] = [10.1, 7.0]
    df = frame(
        np.arange(n) * 0.1,
        boom_ref_deg=ref,
        boom_deg=y,
        arm_ref_deg=np.full(n, 5.0),
        arm_deg=np.full(n, 5.0),
    )
    out = la.step_metrics(df)
    assert list(out.index) == [("boom", 1), ("boom", 2)] and tuple(out.columns) == la.STEP_COLUMNS
    first, second = out.loc[("boom", 1)], out.loc[("boom", 2)]
    assert first.to_dict() == pytest.approx(
        {
            "t_s": 10.0,
            "from_deg": 0.0,
            "to_deg": 10.0,
            "rise_time_s": 0.4,  # 10 % (2 deg) at +0.1 s, 90 % (>= 9 deg) at +0.5 s
            "overshoot_deg": 2.0,
            "overshoot_pct": 20.0,
            "settling_time_s": 0.9,  # last outside the 0.2 deg band at +0.8 s
            "final_error_deg": -0.1,
        }
    )
    assert second.to_dict() == pytest.approx(
        {
            "t_s": 60.0,
            "from_deg": 10.0,
            "to_deg": 4.0,
            "rise_time_s": 0.1,
            "overshoot_deg": 0.1,
            "overshoot_pct": 100 * 0.1 / 6.1,
            "settling_time_s": 0.2,
            "final_error_deg": 0.1,
        }
    )


def test_a_moving_reference_has_no_steps(recording: Path) -> None:
    df = la.load(recording)
    assert not la.is_stepwise(df) and la.step_metrics(df).empty


def test_step_metrics_of_a_simulated_step_run() -> None:
    p = runplan.plan("pid", "steps", model="reduced", duration_s=20.0)
    df = la.frame_from_sim(
        loop.simulate(p.config.rig, p.controller.make(), p.reference, p.dt),
        la.default_links(),
    )
    out = la.step_metrics(df)
    assert list(out.index) == [("boom", 1), ("arm", 1)]  # Table 3's first step, at 15 s
    assert (out["t_s"] == 15.0).all() and list(out["to_deg"]) == pytest.approx([21.0, 30.0])
    assert (out["rise_time_s"] > 0).all() and (out["overshoot_deg"] >= 0).all()
