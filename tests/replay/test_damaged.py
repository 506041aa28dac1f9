"""Damaged session files: what can be read is replayed, what cannot is said, nothing is silent.

* truncated (a recorder killed mid-write): replayed up to the last complete chunk, with a warning
  giving the bytes lost; what was replayed equals the live session's estimates;
* a corrupted chunk in a finished file: the others are replayed, the warning counts the lost
  messages, and every lost accelerometer block shows as a sequence gap in the report;
* a message whose bytes do not decode: counted, warned about, in the report;
* unusable files (not MCAP, empty, header only, no accelerometer stream, missing): exit code 2
  with one line on stderr.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader

from flutterwatch import cli
from flutterwatch.replay.run import ReplayConfig, main
from flutterwatch.service import wire
from flutterwatch.service.recording.reader import SessionReader
from flutterwatch.service.recording.writer import SessionWriter
from tests.replay.test_replay import KEYS, anon, logged

NS = 10**9


def chunk_indexes(path):
    with open(path, "rb") as f:
        return sorted(
            make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )


def quiet_reader(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return SessionReader(path)


def test_truncated_file_replays_up_to_its_last_complete_chunk(live, tmp_path, capsys):
    data = live.mcap.read_bytes()
    chunks = chunk_indexes(live.mcap)
    assert len(chunks) >= 4  # the monitor flushes every second: one chunk per ~6 s of data
    mid = chunks[len(chunks) // 2]
    cut = mid.chunk_start_offset + mid.chunk_length // 2  # inside a chunk: it is lost whole
    bad = tmp_path / "truncated.mcap"
    bad.write_bytes(data[:cut])
    res = main(ReplayConfig(str(bad), quiet=True))
    text = " ".join(res.warnings)
    assert "truncated" in text and f"lost {cut - mid.chunk_start_offset} bytes" in text, text
    assert res.read.mode == "stream" and res.read.chunks == len(chunks) // 2
    # what was replayed is the live session: every live estimate whose data end 3 s (the
    # test point's exit allowance: exit_time + max_gap + 1 s) before the recovered data is
    # reproduced exactly; after that point the live and the cut stream differ
    reader = quiet_reader(bad)
    last_end = max(v.end_ns for _, v in reader.values([KEYS.accel]))
    est, _ = logged(live)
    before = [e for e in est if e.window_end_ns <= last_end - 3 * NS]
    assert len(before) >= 3
    keyed = {(e.window, e.window_start_ns): e for e in res.estimates}
    assert anon([keyed[(e.window, e.window_start_ns)] for e in before], seq=False) == anon(
        before, seq=False
    )
    # through the command: exit 0 and the warning on stderr; --strict makes it an error
    assert cli.main(["replay", str(bad), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "is damaged: lost" in err and "% of the file" in err
    assert cli.main(["replay", str(bad), "--quiet", "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "LOST" in err[0]


def test_corrupted_chunk_is_reported_and_every_lost_block_is_a_gap(live, tmp_path):
    data = bytearray(live.mcap.read_bytes())
    chunks = chunk_indexes(live.mcap)
    mid = chunks[len(chunks) // 2]
    at = mid.chunk_start_offset + mid.chunk_length // 2
    data[at : at + 16] = bytes(b ^ 0xFF for b in data[at : at + 16])  # inside the compressed data
    bad = tmp_path / "corrupted.mcap"
    bad.write_bytes(bytes(data))
    good = quiet_reader(live.mcap)
    n_accel = sum(1 for _ in good.messages([KEYS.accel]))
    n_total = good.report.messages
    res = main(ReplayConfig(str(bad), quiet=True))
    assert res.read.mode == "indexed" and len(res.read.losses) == 1
    lost = res.read.losses[0]
    assert lost.messages == n_total - res.read.messages > 0  # counted from the message index
    text = " ".join(res.warnings)
    assert f"{lost.messages} messages" in text and "chunk unreadable" in text
    src = res.report["ingest"]["source"]
    lost_accel = n_accel - src["received"]["accel"]
    assert lost_accel > 0
    seq = src["sequence"]["accel"]
    assert seq["missing"] == lost_accel and seq["gaps"] == 1  # one hole, every block counted
    assert f"{lost_accel} values missing" in text


def small_session(path, garbage_at: int | None = None, streams=("accel", "flight")) -> None:
    from tests.replay.feed import messages

    with SessionWriter(path) as sink:
        for i, (stream, v) in enumerate(messages(2, "pub", 10 * NS)):
            if i > 400:
                break
            if stream not in streams:
                continue
            if stream == "accel" and garbage_at is not None and v.seq == garbage_at:
                sink.write_encoded(
                    KEYS.accel,
                    wire.schema_name(wire.AccelBlock),
                    b"\x08\x01garbage",
                    10 * NS + i,
                    10 * NS + i,
                )
                continue
            sink.write(KEYS.key(stream), v, 10 * NS + i)


def test_undecodable_message_is_counted_and_warned(tmp_path):
    path = tmp_path / "s.mcap"
    small_session(path, garbage_at=50)
    res = main(ReplayConfig(str(path), quiet=True))
    src = res.report["ingest"]["source"]
    assert src["malformed_total"] == 1 and src["received"]["accel"] == 199  # of 200 written
    assert src["sequence"]["accel"]["missing"] == 1  # and block 50 is a gap
    assert any("1 recorded messages did not decode" in w for w in res.warnings)


@pytest.mark.parametrize("kind", ["text", "empty", "header", "no_accel", "missing"])
def test_unusable_files_exit_2_with_one_line(tmp_path, capsys, kind):
    path = tmp_path / f"{kind}.mcap"
    if kind == "text":
        path.write_text("time,accel\n0,1\n")
        words = "not an MCAP file"
    elif kind == "empty":
        path.write_bytes(b"")
        words = "not an MCAP file"
    elif kind == "header":
        small_session(tmp_path / "full.mcap")
        path.write_bytes((tmp_path / "full.mcap").read_bytes()[:60])
        words = "nothing to replay"
    elif kind == "no_accel":
        small_session(path, streams=("flight",))
        words = "no accelerometer stream"
    else:
        words = "cannot open session"
    assert cli.main(["replay", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flutterwatch replay: error:") and words in err[0]


def test_report_of_a_damaged_file_records_the_loss(live, tmp_path):
    data = live.mcap.read_bytes()
    bad = tmp_path / "cut.mcap"
    last = chunk_indexes(live.mcap)[-1]  # cut inside the last chunk: the others are readable
    cut = last.chunk_start_offset + last.chunk_length // 2
    bad.write_bytes(data[:cut])
    out = tmp_path / "r.json"
    main(ReplayConfig(str(bad), quiet=True, report_path=str(out)))
    f = json.loads(out.read_text())["replay"]["file"]
    assert not f["complete"] and f["bytes"] == cut
    assert f["bytes_lost"] > 0 and f["losses"][0]["offset"] + f["bytes_lost"] == f["bytes"]
    assert np.isclose(sum(x["length"] for x in f["losses"]), f["bytes_lost"])
