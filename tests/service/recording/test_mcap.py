"""MCAP session log: round trip, layout, flushing, SIGKILL recovery, truncation and corruption."""

import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader

from flutterwatch import cli
from flutterwatch.service import wire
from flutterwatch.service.errors import ConfigError, RecordingError
from flutterwatch.service.recording.reader import RecordingWarning, read_session
from flutterwatch.service.recording.recover import recover
from flutterwatch.service.recording.writer import SessionWriter

from ..wire.test_wire import VALUES, accel

ROOT = Path(__file__).resolve().parents[3]
KEYS = wire.Keys("fwtest", "rec")
TOPIC = {
    wire.AccelBlock: KEYS.accel,
    wire.FlightState: KEYS.flight,
    wire.EstimateMsg: KEYS.estimate,
    wire.AlarmMsg: KEYS.alarm,
    wire.StatusMsg: KEYS.status,
}


def session_values(n_blocks=300):
    """(topic, value, log_time) with the other streams interleaved, log times increasing."""
    out = []
    for i in range(n_blocks):
        out.append((KEYS.accel, accel(n=64, c=4, seed=i, seq=i, t0_ns=i * 125_000_000), 10**9 + i))
        if i % 50 == 0:
            for v, _ in VALUES.values():
                if not isinstance(v, wire.AccelBlock):
                    out.append((TOPIC[type(v)], v, 10**9 + i))
    return out


def write(path, values, **kw):
    kw.setdefault("chunk_size", 16_384)  # several chunks
    with SessionWriter(
        path,
        metadata={"flutterwatch.config": {"aircraft": "rec", "fs_hz": "512"}},
        attachments={"loci.json": ("application/json", b'{"modes": []}')},
        **kw,
    ) as sink:
        for topic, v, t in values:
            sink.write(topic, v, t)
    return path


@pytest.fixture
def session_file(tmp_path):
    values = session_values()
    return write(tmp_path / "s.mcap", values), values


def read_all(path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = read_session(path, **kw)
        got = [(m.topic, v, m.log_time_ns) for m, v in r.values()]
    return r, got, [w for w in caught if issubclass(w.category, RecordingWarning)]


def test_round_trip_equal_in_log_time_order(session_file):
    path, values = session_file
    r, got, warned = read_all(path)
    assert got == values and not warned
    assert r.report.complete and r.report.messages == len(values) and r.report.chunks > 3
    assert r.metadata == {"flutterwatch.config": {"aircraft": "rec", "fs_hz": "512"}}
    assert [(a.name, a.media_type, a.data) for a in r.attachments] == [
        ("loci.json", "application/json", b'{"modes": []}')
    ]


def test_layout_for_foxglove_and_rerun(session_file):
    path, values = session_file
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(values)
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count > 3
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)  # indexed
        # one schema per type, one channel per topic, registered once
        assert sorted(s.name for s in summary.schemas.values()) == sorted(wire.DECODERS)
        assert sorted(c.topic for c in summary.channels.values()) == sorted(TOPIC.values())
        for s in summary.schemas.values():
            assert s.encoding == "protobuf"
            fds = descriptor_pb2.FileDescriptorSet.FromString(s.data)
            names = {f"{f.package}.{m.name}" for f in fds.file for m in f.message_type}
            assert s.name in names
        assert {c.message_encoding for c in summary.channels.values()} == {"protobuf"}
        msgs = list(reader.iter_messages(topics=[KEYS.accel]))
    # publish_time is the block's own t0; sequence counts per channel from 0
    assert [m.publish_time for _, _, m in msgs] == [i * 125_000_000 for i in range(300)]
    assert [m.sequence for _, _, m in msgs] == list(range(300))


def test_time_and_topic_filters(session_file):
    path, _values = session_file
    r = read_session(path)
    got = [m.log_time_ns for m in r.messages([KEYS.accel], 10**9 + 100, 10**9 + 200)]
    assert got == list(range(10**9 + 100, 10**9 + 200))


def test_out_of_order_log_times_come_out_sorted(tmp_path):
    blocks = [accel(n=4, c=1, seq=i) for i in range(50)]
    times = [10**9 + ((i * 37) % 50) for i in range(50)]  # a permutation of 50 times
    path = write(tmp_path / "o.mcap", [(KEYS.accel, b, t) for b, t in zip(blocks, times)])
    _r, got, _ = read_all(path)
    assert [t for _, _, t in got] == sorted(times)
    assert [v.seq for _, v, _ in got] == [blocks[times.index(t)].seq for t in sorted(times)]


def test_file_order_is_the_order_written_indexed_unfinished_and_recovered(tmp_path):
    # a monitor logs values as its pipeline takes them; their log times (receive times stamped per
    # key) may go backwards in that order: replay reads them in file order, not log-time order
    blocks = [accel(n=4, c=1, seq=i) for i in range(400)]
    times = [10**9 + ((i * 37) % 400) for i in range(400)]
    path = write(
        tmp_path / "o.mcap", [(KEYS.accel, b, t) for b, t in zip(blocks, times)], chunk_size=2048
    )  # many chunks, each with times out of order
    cut = tmp_path / "cut.mcap"  # no summary: read as a stream of records
    cut.write_bytes(path.read_bytes()[: chunk_offsets(path)[0][-1][0]])  # up to the last chunk
    fixed = tmp_path / "fixed.mcap"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        recover(cut, fixed)
        for f in (path, cut, fixed):
            r = read_session(f)
            seqs = [m.decode().seq for m in r.messages(order="file")]
            assert seqs == list(range(len(seqs))) and len(seqs) >= 300, f
            by_time = [m.log_time_ns for m in r.messages()]
            assert by_time == sorted(by_time)
            assert len(by_time) == len(seqs)


def test_timer_flushes_without_writes(tmp_path):
    sink = SessionWriter(tmp_path / "f.mcap", flush_interval_s=0.2)
    try:
        sink.write(KEYS.accel, accel(), 10**9)
        deadline = time.monotonic() + 10
        while sink.flushes == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert sink.flushes >= 1  # the timer closed the chunk although no write followed
        r, got, warned = read_all(tmp_path / "f.mcap")  # read while the writer is still open
        assert [v for _, v, _ in got] == [accel()] and r.report.mode == "stream"
        assert not r.report.losses and not r.report.complete and warned
        assert "unfinished" in r.report.describe()
    finally:
        sink.close()


def test_sink_rejects_bad_input(tmp_path):
    with pytest.raises(ConfigError, match="flush_interval_s"):
        SessionWriter(tmp_path / "x.mcap", flush_interval_s=0)
    with SessionWriter(tmp_path / "y.mcap") as sink:
        with pytest.raises(RecordingError, match="log_time_ns = -1"):
            sink.write(KEYS.accel, accel(), -1)
        sink.write(KEYS.accel, accel(), 1)
        with pytest.raises(RecordingError, match="cannot also log"):
            sink.write(KEYS.accel, VALUES["flight"][0], 2)
    with pytest.raises(RecordingError, match="is closed"):
        sink.write(KEYS.accel, accel(), 3)


# --- damage ------------------------------------------------------------------------------------


def chunk_offsets(path):
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
        return [(ci.chunk_start_offset, ci.chunk_length) for ci in s.chunk_indexes], s


def test_truncated_file_recovers_every_complete_chunk_and_says_what_was_lost(session_file):
    path, values = session_file
    chunks, _ = chunk_offsets(path)
    start3, len3 = chunks[3]
    cut = start3 + len3 // 2  # inside the fourth chunk
    data = path.read_bytes()
    path.with_name("ref.mcap").write_bytes(data)
    path.write_bytes(data[:cut])
    r, got, warned = read_all(path)
    assert r.report.mode == "stream" and not r.report.complete
    # exactly the first three chunks' messages: a prefix of what was written, in order
    assert got == values[: len(got)] and len(got) == r.report.messages > 0
    full = read_session(path.with_name("ref.mcap"))
    with open(path.with_name("ref.mcap"), "rb") as f:
        n_first3 = sum(full._indexed_messages(f, ci) for ci in full._chunks[:3])
    assert len(got) == n_first3
    (loss,) = r.report.losses
    # everything after the last good record is reported: the cut chunk's bytes
    assert (loss.offset, loss.offset + loss.length) == (start3, cut)
    assert "truncated" in loss.reason
    assert warned and "LOST" in str(warned[0].message)
    assert r.metadata and r.attachments  # records before the damage are kept


def test_missing_summary_loses_nothing(session_file):
    path, values = session_file
    chunks, _ = chunk_offsets(path)
    data = path.read_bytes()
    last_start, last_len = chunks[-1]
    # cut the file in the summary section, well after the last chunk and its message index
    path.write_bytes(data[: len(data) - 40])
    r, got, warned = read_all(path)
    assert got == values and r.report.mode == "stream"
    assert r.report.losses and r.report.losses[0].offset > last_start + last_len
    assert not r.report.complete and warned


def test_corrupted_chunk_in_complete_file_is_skipped_and_counted(session_file):
    path, values = session_file
    chunks, summary = chunk_offsets(path)
    start, length = chunks[1]
    data = bytearray(path.read_bytes())
    data[start + length - 20] ^= 0xFF  # a byte of compressed data inside chunk 1
    path.write_bytes(bytes(data))
    r, got, warned = read_all(path)
    assert r.report.mode == "indexed" and not r.report.complete
    (loss,) = r.report.losses
    ci = summary.chunk_indexes[1]
    lost = [v for v in values if ci.message_start_time <= v[2] <= ci.message_end_time]
    assert loss.messages == len(lost) > 0 and (loss.offset, loss.length) == (start, length)
    assert (loss.start_ns, loss.end_ns) == (ci.message_start_time, ci.message_end_time)
    assert got == [v for v in values if v not in lost]  # everything else, in order
    assert r.report.messages_lost == len(lost)
    assert warned and f"LOST {length} bytes" in str(warned[0].message)
    with pytest.raises(RecordingError, match="LOST"):
        read_session(path, on_damage="raise")


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_session(p)
    with pytest.raises(RecordingError, match="cannot open"):
        read_session(tmp_path / "missing.mcap")


def test_random_byte_corruption_never_crashes_and_never_hides(session_file):
    path, values = session_file
    data = path.read_bytes()
    rng = np.random.default_rng(1)
    for _ in range(25):
        bad = bytearray(data)
        for pos in rng.integers(8, len(bad), size=3):
            bad[pos] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(bad))
        r, got, warned = read_all(path)
        # whatever is returned was really written (valid and in order); anything missing
        # is reported: a loss, or undecodable messages, or the file marked incomplete
        assert all(g in values for g in got)
        assert [g[2] for g in got] == sorted(g[2] for g in got)
        if len(got) < len(values):
            assert not r.report.complete or r.report.undecodable
            assert warned


# --- recover -----------------------------------------------------------------------------------


def test_recover_command_rewrites_an_indexed_file(session_file, capsys):
    path, values = session_file
    chunks, _ = chunk_offsets(path)
    path.write_bytes(path.read_bytes()[: chunks[-2][0] + 10])
    out = path.with_name("fixed.mcap")
    assert cli.main(["recover", str(path), str(out)]) == 0
    text = capsys.readouterr().out
    assert "LOST" in text and "recovered" in text and str(out) in text
    r, got, warned = read_all(out)
    assert r.report.complete and not warned
    with pytest.warns(RecordingWarning):
        damaged = read_session(path)
    assert got == values[: len(got)] and len(got) == damaged.report.messages
    assert r.metadata and r.attachments
    assert cli.main(["recover", str(out), str(out)]) == 2  # refuses to overwrite its input


def test_recover_a_complete_file_is_a_copy(session_file):
    path, values = session_file
    report = recover(path, path.with_name("copy.mcap"))
    assert report.complete and report.messages == len(values)
    assert read_all(path.with_name("copy.mcap"))[1] == values


# --- SIGKILL -----------------------------------------------------------------------------------


def test_sigkilled_writer_is_recovered_up_to_its_last_flush(tmp_path):
    rate_hz = 100.0
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("mcap_writer_proc.py")), str(path), "100"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    written = []
    try:
        while len(written) < 350:  # ~3.5 s of data, several flushes
            line = child.stdout.readline()
            assert line, "writer died"
            written.append(tuple(int(x) for x in line.split()))
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        rest, _ = child.communicate(timeout=20)
    written += [tuple(int(x) for x in ln.split()) for ln in rest.splitlines() if ln.strip()]
    r, got, warned = read_all(path)
    seqs = [v.seq for _, v, _ in got]
    assert seqs == list(range(len(seqs))), "a prefix of what was written, in order"
    assert all(v.samples[0, 0] == np.float32(s) for (_, v, _), s in zip(got, seqs))
    assert [t for _, _, t in got] == [t for _, t in written[: len(got)]]
    # the loss is bounded by the flush interval: 1 s, plus up to 0.25 s timer period and
    # 0.25 s of scheduling slack on a loaded 2-core machine -> at most 1.5 s of data
    lost_s = (written[-1][1] - got[-1][2]) / 1e9
    assert lost_s <= 1.5, f"lost {lost_s:.2f} s of data"
    assert len(written) - len(got) <= 1.5 * rate_hz + 1
    assert warned and not r.report.complete
    assert r.metadata == {"config": {"rate_hz": "100.0"}}  # written at start, survives


# --- the replay source -------------------------------------------------------------------------


def test_mcap_source_yields_what_the_live_source_would(session_file):
    from flutterwatch.service.sources.mcap_source import McapSource

    path, values = session_file
    src = McapSource(path, ("accel", "flight"))
    got = list(src)
    want = [(t, v, lt) for t, v, lt in values if t in (KEYS.accel, KEYS.flight)]
    first_flight = next(i for i, w in enumerate(want) if w[0] == KEYS.flight)
    want = [w for i, w in enumerate(want) if w[0] == KEYS.accel or i == first_flight]
    assert [(r.key, r.value, r.log_time_ns) for r in got] == want
    assert [r.payload for r in got] == [wire.encode(v) for _, v, _ in want]
    st = src.stats()
    # 300 consecutive accel blocks; the same flight value logged 6 times -> 5 duplicates dropped
    assert st.sequence["accel"].seen == 300 and st.sequence["accel"].gaps == 0
    assert st.received == {"accel": 300, "flight": 6}
    assert [r.check.verdict for r in got if r.stream == "accel"][:2] == ["first", "ok"]
    assert st.decode_error_total == 0 and src.report.complete


def test_mcap_source_time_range(session_file):
    from flutterwatch.service.sources.mcap_source import McapSource

    path, _ = session_file
    got = list(McapSource(path, ("accel",), start_ns=10**9 + 10, end_ns=10**9 + 20))
    assert [r.value.seq for r in got] == list(range(10, 20))
    assert got[0].check.verdict == "first"  # a range starts a fresh sequence check
