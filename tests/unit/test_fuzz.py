"""Every decoder fed generated and mutated bytes: only the module's own error class escapes.

Messages (lab.core.codec through lab.core.messages), recordings (every reader of
lab.recording and the analysis on top), CSV trajectories (lab.core.trajectory) and TOML
configuration (lab.config). Example counts are bounded so that the suite stays fast.
"""

from __future__ import annotations

import contextlib
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import lab
from lab import analysis, config
from lab import recording as r
from lab.analysis.tracking import AnalysisError
from lab.core import messages as m
from lab.core import trajectory
from lab.core.kinematics import Singular, Unreachable
from lab.errors import ConfigError, MessageError
from lab.recording import arrays

FUZZ = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
RIG = "excavator"
T0, DT = 1_700_000_000_000_000_000, 1_000_000  # ns
PAYLOADS = [
    m.encode(m.RigState(m.stamp_from_ns(T0), 7, 0.007, (0.1, -0.2), (11, -22))),
    m.encode(m.Command(m.stamp_from_ns(T0), 7, (0.5, -0.5))),
    m.encode(m.Event(m.stamp_from_ns(T0), 7, "device", "finished", {"samples": 8})),
]


def mutated(seed: bytes) -> st.SearchStrategy[bytes]:
    """``seed`` with bytes overwritten, cut short, or with bytes inserted."""
    n = len(seed)
    edits = st.lists(st.tuples(st.integers(0, max(n - 1, 0)), st.integers(0, 255)), max_size=8)

    def apply(e: list[tuple[int, int]], cut: int, insert: tuple[int, bytes]) -> bytes:
        data = bytearray(seed)
        for at, value in e:
            if at < len(data):
                data[at] = value
        at, extra = insert
        data[at:at] = extra
        return bytes(data[:cut])

    return st.builds(
        apply,
        edits,
        st.integers(0, n + 16),
        st.tuples(st.integers(0, n), st.binary(max_size=4)),
    )


# ---- messages -----------------------------------------------------------------------------


@pytest.mark.parametrize("cls", m.TYPES, ids=lambda c: c.NAME)
@FUZZ
@given(data=st.data())
def test_messages_decode_mutated_payloads_or_raise_message_error(
    cls: type[m.Message], data: st.DataObject
) -> None:
    seed = data.draw(st.sampled_from(PAYLOADS))
    payload = data.draw(mutated(seed) | st.binary(max_size=300))
    for decode in (m.decode, m.check, m.header):
        with contextlib.suppress(MessageError):
            decode(cls, payload)
    if cls.ENCODING == "cdr":
        with contextlib.suppress(MessageError):
            m.decode_many(cls, [payload, payload])


# ---- recordings ---------------------------------------------------------------------------


def _recording(path: Path, compression: str) -> bytes:
    """A small recording: 60 samples of state and command, events, in several chunks."""
    with r.RecordingWriter(path, compression=compression, flush_interval_ns=20 * DT) as w:
        w.start({"rig": RIG, "sample_time_s": "0.001"}, time_ns=T0)
        for k in range(60):
            stamp = m.stamp_from_ns(T0 + k * DT)
            w.write(
                m.key(m.RigState, RIG),
                m.encode(m.RigState(stamp, k, k * 1e-3, (0.01 * k, 0.0), (k, 0))),
                T0 + k * DT,
            )
            w.write(m.key(m.Command, RIG), m.encode(m.Command(stamp, k, (0.1, 0.2))), T0 + k * DT)
            if k % 20 == 0:
                event = m.Event(stamp, k, "device", "started", {"k": k})
                w.write(m.key(m.Event, RIG), m.encode(event), T0 + k * DT)
    return path.read_bytes()


@pytest.fixture(scope="module")
def seeds() -> Iterator[dict[str, bytes]]:
    with tempfile.TemporaryDirectory() as folder:
        yield {c: _recording(Path(folder) / f"{c}.mcap", c) for c in r.writer.COMPRESSIONS}


def _read_everything(path: Path, out: Path) -> None:
    """Every reader of a recording, as the commands use them."""
    rec = r.Recording(path)
    list(rec.messages())
    rec.by_topic()
    _ = rec.summary
    scan = arrays.scan_file(path)
    for topic in scan.topics.values():
        topic.heads()
        if topic.cls.ENCODING == "cdr":
            topic.values()
    lab.load(path)
    analysis.info(path)
    r.recover(path, out)


@pytest.mark.parametrize("compression", r.writer.COMPRESSIONS)
@settings(FUZZ, max_examples=50)
@given(data=st.data())
def test_recordings_read_mutated_files_or_raise_recording_error(
    seeds: dict[str, bytes], compression: str, tmp_path: Path, data: st.DataObject
) -> None:
    seed = seeds[compression]
    path = tmp_path / "fuzzed.mcap"
    path.write_bytes(data.draw(mutated(seed), label="file"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", r.TruncatedRecordingWarning)
        with contextlib.suppress(r.RecordingError, AnalysisError):
            _read_everything(path, tmp_path / "recovered.mcap")


def test_a_recording_with_nothing_readable_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "junk.mcap"
    path.write_bytes(r.MAGIC + b"\xff" * 64)
    for read in (lab.load, analysis.info):
        with pytest.raises(r.RecordingError, match=r"junk.mcap: nothing readable \(") as exc:
            read(path)
        assert "\n" not in str(exc.value)


# ---- CSV trajectories and TOML configuration ---------------------------------------------

CSV_SEED = b"t,boom_deg,arm_deg\n0,10,20\n0.5,12,18\n1.0,15,25\n"
XY_SEED = b"t,x,y\n0,1.2,0.1\n0.5,1.1,0.2\n1,1.0,0.1\n"
TOML_SEED = b"""[run]
sample_time_s = 0.001
[rig]
model = "reduced"
[trajectory.circle]
radius_m = 0.035
"""


@FUZZ
@given(data=st.data())
def test_trajectory_csv_reads_mutated_files_or_raises_its_errors(
    tmp_path: Path, data: st.DataObject
) -> None:
    seed = data.draw(st.sampled_from([CSV_SEED, XY_SEED]))
    path = tmp_path / "path.csv"
    path.write_bytes(data.draw(mutated(seed) | st.binary(max_size=200)))
    cfg = config.load().trajectory
    with contextlib.suppress(trajectory.TrajectoryError, Unreachable, Singular):
        trajectory.build(path, cfg, 0.01, l1=0.7, l2=0.6)


@FUZZ
@given(data=st.data())
def test_config_reads_mutated_files_or_raises_config_error(
    tmp_path: Path, data: st.DataObject
) -> None:
    path = tmp_path / "run.toml"
    path.write_bytes(data.draw(mutated(TOML_SEED) | st.binary(max_size=200)))
    with contextlib.suppress(ConfigError):
        config.load(path)
