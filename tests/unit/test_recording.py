"""MCAP layer: what the recorder writes, what survives a kill, and what recover() rebuilds."""

from __future__ import annotations

import dataclasses
import json
import shutil
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from lab import recording as r
from lab.core import messages as m
from lab.recording import arrays

RIG = "excavator"
T0 = 1_700_000_000_000_000_000  # ns, log time of sample 0
DT = 1_000_000  # ns, one sample
CONFIG = b'[rig]\nname = "excavator"\n'
FILE_ORDER = {"log_time_order": False}


@dataclass
class Sent:
    """What a synthetic run handed to the writer, in order."""

    messages: list[tuple[str, int, bytes]]  # key, log time, payload

    def before(self, log_time_ns: int) -> list[tuple[str, int, bytes]]:
        return [x for x in self.messages if x[1] < log_time_ns]


TEL = m.telemetry_type("fpid", (("p", "V"), ("i", "V"), ("fuzzy", ""), ("u", "V")))
ALL = (*m.TYPES, TEL)  # every topic of a run of FPID


def synthetic(k: int) -> list[m.Message]:
    """One message of every CDR type for sample k, plus an event every 500 samples."""
    stamp, a = m.stamp_from_ns(k * DT), 0.001 * k
    msgs: list[m.Message] = [
        m.RigState(stamp, k, k * 1e-3, (a, -a), (k, -k)),
        m.RigTruth(
            stamp,
            k,
            (a, -a),
            (1.0, 2.0),
            (0.1, 0.2),
            (1e5, 2e5),
            (3e5, 4e5),
            (5.0, 6.0),
            (0.5, 0.6),
            (12.0, -12.0),
        ),
        m.Reference(stamp, k, (a, a), (0.0, 0.1), 1.5 + a, -0.5),
        m.Command(stamp, k, (0.5, -0.5)),
        TEL(stamp, k, (a, a), (1.0, 1.0), (2.0, 2.0), (0.1, -0.1), (6.0, -6.0)),
    ]
    if k % 500 == 0:
        msgs.append(m.Event(stamp, k, "device", "started" if k == 0 else "limit", {"k": k}))
    return msgs


def record(
    path: Path,
    samples: range,
    config: Path | None = None,
    kill_at: tuple[int, Path] | None = None,
    flush_interval_ns: int = 10**9,
) -> Sent:
    """Write every type for each sample at 1 kHz; optionally copy the file mid-run (a kill)."""
    sent = Sent([])
    writer = r.RecordingWriter(path, flush_interval_ns=flush_interval_ns)
    writer.start({"argv": "lab up --controller fn", "lab": "0.1.0"}, config, time_ns=T0)
    for k in samples:
        for msg in synthetic(k):
            key, payload = m.key(type(msg), RIG), m.encode(msg)
            assert writer.write(key, payload, T0 + k * DT)
            sent.messages.append((key, T0 + k * DT, payload))
        if kill_at and k == kill_at[0]:
            shutil.copy(path, kill_at[1])
    writer.close()
    return sent


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "run.toml"
    path.write_bytes(CONFIG)
    return path


@pytest.fixture
def run(tmp_path: Path, config: Path) -> tuple[Path, Sent]:
    path = tmp_path / "run.mcap"
    return path, record(path, range(1000), config)


def test_plain_mcap_reader_sees_everything(run: tuple[Path, Sent]) -> None:
    path, sent = run
    keys = {m.key(c, RIG) for c in ALL}
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "lab"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == keys
        for cls in ALL:
            channel = channels[m.key(cls, RIG)]
            schema = summary.schemas[channel.schema_id]
            s = m.schema(cls)
            assert (schema.name, schema.encoding, schema.data) == (s.name, s.encoding, s.data)
            assert channel.message_encoding == s.message_encoding
        assert len(summary.schemas) == len(ALL)
        counts = summary.statistics.channel_message_counts
        assert sum(counts.values()) == len(sent.messages)
        assert counts[channels[m.key(m.Event, RIG)].id] == 2
        got = [(c.topic, x.log_time, x.data) for _, c, x in reader.iter_messages(**FILE_ORDER)]
        assert got == sent.messages
        metadata = {x.name: x.metadata for x in reader.iter_metadata()}
        assert metadata["run"] == {"argv": "lab up --controller fn", "lab": "0.1.0"}
        stats = json.loads(metadata["summary"][m.key(m.RigState, RIG)])
        assert stats["count"] == 1000 and stats["missing"] == 0 and stats["last"] == 999
        [attachment] = list(reader.iter_attachments())
        assert (attachment.name, attachment.media_type, attachment.data) == (
            "run.toml",
            "application/toml",
            CONFIG,
        )


def test_mcap_ros2_decodes_the_recording(run: tuple[Path, Sent]) -> None:
    path, _ = run
    cdr = [m.key(c, RIG) for c in ALL if c.ENCODING == "cdr"]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = 0
        decoded_messages = reader.iter_decoded_messages(topics=cdr, log_time_order=False)
        for _, channel, msg, decoded in decoded_messages:
            ours = m.decode(m.parse_key(channel.topic)[1], msg.data)
            for f in dataclasses.fields(ours):
                theirs = getattr(decoded, f.name)
                if f.name == "stamp":
                    theirs = (theirs.sec, theirs.nanosec)
                elif isinstance(theirs, list):
                    theirs = tuple(theirs)
                assert theirs == getattr(ours, f.name), f.name
            assert ours.sample == msg.sequence == msg.publish_time // DT
            n += 1
    assert n == 5000


def test_recording_reader(run: tuple[Path, Sent]) -> None:
    path, sent = run
    rec = r.Recording(path)
    assert rec.finished and rec.profile == "lab"
    assert {t: (c.type, c.count) for t, c in rec.channels.items()} == {
        m.key(c, RIG): (c, 2 if c is m.Event else 1000) for c in ALL
    }
    assert [(x.topic, x.log_time_ns, x.payload) for x in rec.messages()] == sent.messages
    assert rec.metadata["run"]["argv"] == "lab up --controller fn"
    assert [a.data for a in rec.attachments] == [CONFIG]
    state = m.key(m.RigState, RIG)
    data = rec.by_topic([state])[state]
    assert data.sequence.tolist() == list(range(1000))
    assert data.log_time_ns.tolist() == [T0 + k * DT for k in range(1000)]
    assert data.publish_time_ns.tolist() == [k * DT for k in range(1000)]  # the stamp
    arr = m.decode_many(m.RigState, data.payloads)
    np.testing.assert_array_equal(arr["counts"][:, 0], np.arange(1000))
    summary = rec.summary
    assert summary is not None and summary.rejected == {}
    assert summary.topics[m.key(m.Event, RIG)].count == 2
    assert summary.topics[m.key(m.Event, RIG)].last is None  # events carry no sequence


def test_gaps_and_refusals_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "gaps.mcap"
    state = m.key(m.RigState, RIG)
    samples = [k for k in range(300) if not 100 <= k < 105 and k != 200] + [250]
    with r.RecordingWriter(path, profile="") as writer:
        writer.start({}, time_ns=T0)
        for k in samples:
            assert writer.write(state, m.encode(synthetic(k)[0]), T0 + k * DT)
        assert not writer.write("lab/excavator/nonsense", b"x", T0)
        assert not writer.write("not/a/key", b"x", T0)
        assert not writer.write(state, b"\x00\x01\x00\x00 too short", T0)
        assert not writer.write(m.key(m.Event, RIG), b"{bad json", T0)
    rec = r.Recording(path)
    assert rec.profile == ""
    summary = rec.summary
    assert summary is not None
    stats = summary.topics[state]
    assert (stats.count, stats.missing, stats.gaps, stats.backwards, stats.malformed) == (
        len(samples),
        6,
        2,
        1,
        1,
    )
    assert (stats.first, stats.last) == (0, 299)
    assert summary.topics[m.key(m.Event, RIG)].malformed == 1
    assert summary.rejected == {"lab/excavator/nonsense": 1, "not/a/key": 1}
    assert rec.channels[state].count == len(samples)


def test_explicit_times_and_sequence(tmp_path: Path) -> None:
    path = tmp_path / "explicit.mcap"
    with r.RecordingWriter(path) as writer:
        writer.start({}, time_ns=T0)
        writer.write(m.key(m.Command, RIG), m.encode(synthetic(7)[3]), T0, 123, 2**32 + 5)
    [msg] = r.Recording(path).messages()
    assert (msg.publish_time_ns, msg.sequence) == (123, 5)  # MCAP sequence is 32 bits


def test_a_kill_loses_at_most_one_second(tmp_path: Path) -> None:
    path, killed = tmp_path / "run.mcap", tmp_path / "killed.mcap"
    sent = record(path, range(3500), kill_at=(3200, killed))
    assert r.is_unfinished(killed) and not r.is_unfinished(path)
    with pytest.warns(r.TruncatedRecordingWarning, match="intact messages"):
        rec = r.Recording(killed)
    got = [(x.topic, x.log_time_ns, x.payload) for x in rec.messages()]
    assert got == sent.messages[: len(got)]
    assert len(got) >= len(sent.before(T0 + 3 * 10**9))  # flushed at the 3 s mark
    assert sent.messages[len(got) - 1][1] <= T0 + 3200 * DT
    assert rec.metadata["run"]["lab"] == "0.1.0" and rec.summary is None


def test_maybe_flush_when_idle(tmp_path: Path) -> None:
    path, copy = tmp_path / "idle.mcap", tmp_path / "copy.mcap"
    writer = r.RecordingWriter(path)
    writer.start({}, time_ns=T0)
    for k in range(10):
        writer.write(m.key(m.RigState, RIG), m.encode(synthetic(k)[0]), T0 + k * DT)
    assert not writer.maybe_flush(T0 + 500 * DT)
    assert writer.maybe_flush(T0 + 1000 * DT)
    shutil.copy(path, copy)
    writer.close()
    with pytest.warns(r.TruncatedRecordingWarning):
        assert len(list(r.Recording(copy).messages())) == 10


def test_recover_a_killed_recording(tmp_path: Path, config: Path) -> None:
    path, killed, fixed = tmp_path / "run.mcap", tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    sent = record(path, range(2600), config, kill_at=(2500, killed))
    with pytest.warns(r.TruncatedRecordingWarning):
        intact = [(x.topic, x.log_time_ns, x.payload) for x in r.Recording(killed).messages()]
    assert len(intact) >= len(sent.before(T0 + 2 * 10**9))
    report = r.recover(killed, fixed)
    assert not report.complete and report.problems
    assert (report.messages, report.channels, report.metadata, report.attachments) == (
        len(intact),
        len(ALL),
        1,
        1,
    )
    with open(fixed, "rb") as f:  # an indexed file the plain seeking reader takes
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(intact)
        assert summary.chunk_indexes
        got = [(c.topic, x.log_time, x.data) for _, c, x in reader.iter_messages(**FILE_ORDER)]
        assert got == intact
        metadata = {x.name: x.metadata for x in reader.iter_metadata()}
        assert [a.data for a in reader.iter_attachments()] == [CONFIG]
    assert metadata["run"]["argv"] == "lab up --controller fn"
    assert metadata["recovery"]["complete"] == "false"
    rec = r.Recording(fixed)  # no warning: the file is whole
    assert rec.finished and rec.profile == "lab"
    summary = rec.summary  # recomputed from the messages
    state = m.key(m.RigState, RIG)
    assert summary is not None and summary.topics[state].count == rec.channels[state].count
    assert summary.topics[state].missing == 0


def test_recover_a_finished_file_keeps_everything(run: tuple[Path, Sent], tmp_path: Path) -> None:
    path, sent = run
    report = r.recover(path, tmp_path / "copy.mcap")
    assert report.complete and report.problems == () and report.messages == len(sent.messages)
    copy = r.Recording(tmp_path / "copy.mcap")
    assert copy.metadata["summary"] == r.Recording(path).metadata["summary"]
    assert [(x.topic, x.log_time_ns, x.payload) for x in copy.messages()] == sent.messages


def test_every_truncation_reads_without_exceptions(tmp_path: Path, config: Path) -> None:
    path, cut = tmp_path / "run.mcap", tmp_path / "cut.mcap"
    sent = record(path, range(1000), config, flush_interval_ns=100 * DT)
    data = path.read_bytes()
    previous = 0
    for size in [*range(0, 300, 13), *range(300, len(data), len(data) // 25), len(data) - 30]:
        cut.write_bytes(data[:size])
        with pytest.warns(r.TruncatedRecordingWarning):
            n = len(list(r.Recording(cut).messages()))
        assert previous <= n <= len(sent.messages)
        previous = n
        r.recover(cut, tmp_path / "fixed.mcap")
        assert len(list(r.Recording(tmp_path / "fixed.mcap").messages())) == n


def test_a_corrupt_chunk_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sent = record(path, range(1000), flush_interval_ns=100 * DT)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 3
    chunk = summary.chunk_indexes[1]
    data = bytearray(path.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 8] = bytes(8)
    path.write_bytes(bytes(data))
    with pytest.warns(r.TruncatedRecordingWarning, match="corrupt CHUNK"):
        got = [(x.topic, x.log_time_ns, x.payload) for x in r.Recording(path).messages()]
    lost = len(sent.messages) - len(got)
    first = next(i for i, (a, b) in enumerate(zip(got, sent.messages)) if a != b)
    assert 0 < lost < len(sent.messages) // 3  # one chunk of several, the rest intact
    assert got == sent.messages[:first] + sent.messages[first + lost :]


def test_not_a_recording(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello, world" * 10)
    with pytest.raises(r.RecordingError, match="not an MCAP file"):
        r.Recording(junk)
    with pytest.raises(r.RecordingError, match="not an MCAP file"):
        r.recover(junk, tmp_path / "out.mcap")
    with pytest.raises(r.RecordingError, match="cannot read"):
        r.Recording(tmp_path / "missing.mcap")
    with pytest.raises(r.RecordingError, match="same file"):
        r.recover(junk, junk)
    assert r.is_unfinished(junk)


def test_writer_options_are_checked(tmp_path: Path) -> None:
    with pytest.raises(r.RecordingError, match="profile"):
        r.RecordingWriter(tmp_path / "a.mcap", profile="ros2")
    with pytest.raises(r.RecordingError, match="compression"):
        r.RecordingWriter(tmp_path / "a.mcap", compression="gzip")
    with pytest.raises(r.RecordingError, match="cannot write"):
        r.RecordingWriter(tmp_path / "no" / "such" / "dir.mcap")
    with r.RecordingWriter(tmp_path / "b.mcap") as writer:
        with pytest.raises(r.RecordingError, match="cannot read"):
            writer.start({}, tmp_path / "missing.toml", time_ns=0)
        with pytest.raises(TypeError, match="str to str"):
            writer.start({"n": 1}, time_ns=0)  # type: ignore[dict-item]
    assert r.Recording(tmp_path / "b.mcap").channels == {}


# ---- the one walk under both readers ------------------------------------------------------


def _damage(path: Path) -> str | None:
    """The record reader's TruncatedRecordingWarning text for ``path`` (None: no warning)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        list(r.Recording(path).messages())
    texts = [str(w.message) for w in caught if issubclass(w.category, r.TruncatedRecordingWarning)]
    assert len(texts) <= 1
    return texts[0] if texts else None


def _array_damage(path: Path) -> str | None:
    """The same words from the array reader's scan of ``path``."""
    scan = arrays.scan_file(path)
    if not scan.problems:
        return None
    with pytest.warns(r.TruncatedRecordingWarning) as caught:
        r.warn_damaged(scan.path, scan.problems, scan.message_count)
    return str(caught[0].message)


def _summary_start(data: bytes) -> int:
    """The offset of a finished file's summary section, from its footer."""
    return struct.unpack_from("<Q", data, len(data) - len(r.MAGIC) - 20)[0]


def test_both_readers_report_the_same_damage(tmp_path: Path, config: Path) -> None:
    path, cut = tmp_path / "run.mcap", tmp_path / "cut.mcap"
    record(path, range(1000), config, flush_interval_ns=100 * DT)
    data = path.read_bytes()
    end = _summary_start(data)  # cuts past here are in the summary: only the reader notices
    for size in [0, 5, 8, 12, 17, 100, *range(300, end, end // 20), end - 3]:
        cut.write_bytes(data[:size])
        words = _damage(cut)
        assert words is not None and "intact messages" in words
        assert _array_damage(cut) == words, size


def _ten_chunks(path: Path, index: int) -> tuple[Sent, int, bytearray]:
    """A recording of 1000 samples in chunks of 100: what was sent, where chunk ``index``
    starts, and the file's bytes, to damage and write back."""
    sent = record(path, range(1000), flush_interval_ns=100 * DT)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sent, summary.chunk_indexes[index].chunk_start_offset, bytearray(path.read_bytes())


def test_a_corrupt_chunk_header_is_named_alike(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sent, start, data = _ten_chunks(path, 2)
    name = start + 9 + 32  # the compression name, after its length
    assert data[name : name + 4] == b"zstd"
    data[name : name + 4] = b"zzzz"
    path.write_bytes(bytes(data))
    words = _damage(path)
    assert words is not None
    assert f"skipped a corrupt CHUNK record at byte {start}" in words
    assert "unsupported compression 'zzzz'" in words
    assert _array_damage(path) == words
    assert 0 < len(sent.messages) - arrays.scan_file(path).message_count < len(sent.messages) // 3


def test_a_chunk_crc_mismatch_is_caught_by_the_record_reader(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sent, start, data = _ten_chunks(path, 1)
    crc = start + 9 + 24  # the uncompressed CRC in the chunk header
    assert any(data[crc : crc + 4])  # the writer records CRCs
    data[crc] ^= 1
    path.write_bytes(bytes(data))
    with pytest.warns(r.TruncatedRecordingWarning, match="chunk CRC mismatch"):
        got = list(r.Recording(path).messages())
    assert 0 < len(sent.messages) - len(got) < len(sent.messages) // 3
    scan = arrays.scan_file(path)  # the array reader checks lengths, not CRCs
    assert scan.problems == [] and scan.message_count == len(sent.messages)


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_both_readers_decode_every_compression(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "run.mcap"
    sent = Sent([])
    with r.RecordingWriter(path, compression=compression, flush_interval_ns=50 * DT) as writer:
        writer.start({}, time_ns=T0)
        for k in range(200):
            for msg in synthetic(k):
                key, payload = m.key(type(msg), RIG), m.encode(msg)
                writer.write(key, payload, T0 + k * DT)
                sent.messages.append((key, T0 + k * DT, payload))
    path.with_suffix(".copy").write_bytes(path.read_bytes()[:-1])  # unfinished: walked
    with pytest.warns(r.TruncatedRecordingWarning, match="no summary and footer"):
        rec = r.Recording(path.with_suffix(".copy"))
    assert [(x.topic, x.log_time_ns, x.payload) for x in rec.messages()] == sent.messages
    scan = arrays.scan_file(path)
    assert scan.problems == [] and scan.message_count == len(sent.messages)


def test_top_level_messages_are_read_alike(tmp_path: Path) -> None:
    """An unchunked file: messages are records of the data section, not of chunks."""
    path, cut = tmp_path / "flat.mcap", tmp_path / "cut.mcap"
    state, payloads = m.key(m.RigState, RIG), [m.encode(synthetic(k)[0]) for k in range(300)]
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start("lab", "test")
        s = m.schema(m.RigState)
        channel = w.register_channel(
            state, s.message_encoding, w.register_schema(s.name, s.encoding, s.data)
        )
        for k, payload in enumerate(payloads):
            w.add_message(channel, T0 + k * DT, payload, k * DT, k)
        w.finish()
    data = path.read_bytes()
    assert [x.payload for x in r.Recording(path).messages()] == payloads
    scan = arrays.scan_file(path)
    assert scan.problems == [] and len(scan.topics[state]) == len(payloads)
    cut.write_bytes(data[: len(data) // 2])
    words = _damage(cut)
    assert words is not None and "in a MESSAGE record" in words
    assert _array_damage(cut) == words
    n = len(arrays.scan_file(cut).topics[state])
    assert 0 < n < len(payloads)
    np.testing.assert_array_equal(
        arrays.scan_file(cut).topics[state].values(), m.decode_many(m.RigState, payloads[:n])
    )


def test_a_chunk_without_messages_declares_its_channels(tmp_path: Path) -> None:
    """Other writers chunk schemas and channels apart from the messages."""
    flat, path = tmp_path / "flat.mcap", tmp_path / "chunked.mcap"
    state, payloads = m.key(m.RigState, RIG), [m.encode(synthetic(k)[0]) for k in range(50)]
    with open(flat, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start("lab", "test")
        s = m.schema(m.RigState)
        sid = w.register_schema(s.name, s.encoding, s.data)
        channel = w.register_channel(state, s.message_encoding, sid)
        for k, payload in enumerate(payloads):
            w.add_message(channel, T0 + k * DT, payload, k * DT, k)
        w.finish()
    data = flat.read_bytes()
    records, at = [], len(r.MAGIC)
    while not records or records[-1][0] != 0x0F:  # to the data-end record: (opcode, bytes)
        end = at + 9 + struct.unpack_from("<Q", data, at + 1)[0]
        records.append((data[at], data[at:end]))
        at = end
    declared = b"".join(x for op, x in records if op in (0x03, 0x04))  # schema, channel
    body = struct.pack("<QQQII", 0, 0, len(declared), 0, 0) + struct.pack("<Q", len(declared))
    chunk = struct.pack("<BQ", 0x06, len(body) + len(declared)) + body + declared
    header, *rest = (x for op, x in records if op not in (0x03, 0x04))
    path.write_bytes(r.MAGIC + header + chunk + b"".join(rest))  # no summary, no footer
    with pytest.warns(r.TruncatedRecordingWarning, match="no summary and footer"):
        assert [x.payload for x in r.Recording(path).messages()] == payloads
    scan = arrays.scan_file(path)
    assert scan.problems == [] and len(scan.topics[state]) == len(payloads)
