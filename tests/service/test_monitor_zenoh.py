"""`flutterwatch monitor` in its own process, publishers in theirs, zenoh on 127.0.0.1.

Ingest at the nominal rate (512 Hz, 64-sample blocks, 8 blocks/s) with a fuzzed burst of
malformed messages and a publisher killed (SIGKILL) and restarted; the status query; the MCAP of
a monitor killed with SIGKILL.
"""

from __future__ import annotations

import io
import json
import time
import warnings

import numpy as np

from flutterwatch.service import transport, wire
from tests.service.conftest import free_port, start_monitor, start_publisher
from tests.service.sim_publisher import synthetic_messages

# the synthetic two-mode record: identification band and short windows (see test_pipeline.py)
CONFIG = {
    "identify": {"band": [10.0, 40.0], "block_duration_s": 0.5},
    "segment": {"window_length_s": 2.0, "window_hop_s": 1.0},
    "monitor": {"window_alarm_level": "off", "status_interval_s": 1.0},
    "alarms": {
        "threshold": {"enabled": False},
        "trend": {"enabled": False},
        "flutter_margin": {"enabled": False},
        "deviation": {"enabled": False},
    },
}


def test_nominal_rate_malformed_burst_and_publisher_restart(procs, tmp_path, bah_loci):
    port = free_port()
    report, session = tmp_path / "report.json", tmp_path / "session.mcap"
    mon = start_monitor(
        procs,
        tmp_path,
        port,
        bah_loci,
        "--report",
        str(report),
        "--mcap",
        str(session),
        "--no-history",
        config=CONFIG,
    )
    # publisher 1: 3 s at the nominal rate, 40 malformed payloads before block 8, then killed
    p1 = start_publisher(
        procs,
        tmp_path,
        port,
        "--synthetic",
        "3",
        "--seed",
        "1",
        "--malformed-at",
        "8",
        "--malformed-count",
        "40",
        "--linger",
        name="p1",
    )
    p1.wait_line("done", timeout=30)
    sent1 = [int(x) for x in p1.lines[-2].split()[1:4]]
    p1.kill()
    # publisher 2: a new run (new run id, sequence from 0), 3 s, then end of stream
    p2 = start_publisher(
        procs, tmp_path, port, "--synthetic", "3", "--seed", "2", "--eos", name="p2"
    )
    p2.wait_line("sent", timeout=30)  # one second of the new run is out
    with transport.open_session(transport.ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",))) as s:
        deadline = time.monotonic() + 10
        status: list[dict] = []
        while time.monotonic() < deadline and not status:
            status = transport.query_status(s, wire.Keys("flutterwatch", "test").status)
    assert status, "the monitor's status queryable did not answer"
    st = status[0]
    assert set(st) >= {"estimates", "active_alarms", "ingest", "test_point", "run_id"}
    assert st["ingest"]["source"]["malformed_total"] == 40
    # which estimates exist at the moment of the query depends on the machine's load; that every
    # estimate kind is reported is checked on the session log below
    assert all(e["window"] == k for k, e in st["estimates"].items())
    p2.wait_line("done", timeout=30)
    sent2 = [int(x) for x in p2.lines[-2].split()[1:4]]
    assert mon.wait(60) == 0, mon.stderr()
    assert sent1 == [24, 24, 40] and sent2 == [24, 24, 0]

    r = json.loads(report.read_text())
    src = r["ingest"]["source"]
    # zero lost: every good block of both runs was received and delivered
    assert src["received"]["accel"] == 48 and r["ingest"]["accel_blocks"] == 48
    assert src["queue_drops"] == {}
    seq = src["sequence"]["accel"]
    assert (seq["gaps"], seq["missing"], seq["duplicates"], seq["late"]) == (0, 0, 0, 0)
    assert seq["restarts"] == 1 and r["ingest"]["publisher_restarts"]["accel"] == 1
    # the burst: all 40 counted and rejected, by kind (random bytes and truncations do not
    # parse, a short sample field is a size error, schema version 99 a version error)
    assert src["malformed_total"] == 40
    assert set(src["malformed"]["accel"]) <= {
        "malformed",
        "size",
        "version",
        "value",
        "empty",
        "channels",
        "time",
    }
    assert src["malformed"]["accel"].get("version", 0) >= 10
    # recovered: a test point per run, each identifying the 15 Hz mode (3 s at 2 % damping:
    # sigma_f / f ~ 0.3 %, so within 3 %; the weaker 24 Hz mode may be rejected as uncertain
    # in so short a record)
    tps = r["test_points"]
    assert [t["id"] for t in tps] == ["TP1", "TP1"] and tps[1]["start_ns"] > tps[0]["end_ns"]
    assert "accel_restarted" in tps[0]["quality"] or "end:run_restarted" in tps[0]["quality"]
    for t in tps:
        f = sorted(m["frequency_hz"] for m in t["modes"])
        assert any(abs(x - 15.0) < 0.45 for x in f), (f, t["quality"])

    # the session log: every block as received, bit for bit, the loci and the configuration
    from flutterwatch.service.recording.reader import SessionReader

    reader = SessionReader(session)
    assert not reader.report.losses
    keys = wire.Keys("flutterwatch", "test")
    blocks = [v for _, v in reader.values([keys.accel])]
    expected = [v for s, v in synthetic_messages(3, 1, "x") if s == "accel"] + [
        v for s, v in synthetic_messages(3, 2, "x") if s == "accel"
    ]
    assert len(blocks) == 48
    assert all(np.array_equal(a.samples, b.samples) for a, b in zip(blocks, expected))
    assert [a.name for a in reader.attachments] == ["loci.json"]
    assert reader.attachments[0].data == bah_loci.read_bytes()
    meta = reader.metadata["flutterwatch.config"]
    assert json.loads(meta["pipeline_json"])["identify"]["band"] == [10.0, 40.0]
    est = [v for _, v in reader.values([keys.estimate])]
    assert est and all(e.run_id == r["run_id"] for e in est)
    assert {e.window for e in est} == {"sliding", "test_point"}
    assert json.loads(reader.metadata["flutterwatch.ingest"]["json"])["accel_blocks"] == 48


def test_mcap_of_a_monitor_killed_with_sigkill_is_recovered_up_to_its_last_flush(
    procs, tmp_path, bah_loci
):
    from flutterwatch.service.recording.reader import RecordingWarning, SessionReader

    port = free_port()
    session = tmp_path / "killed.mcap"
    mon = start_monitor(
        procs, tmp_path, port, bah_loci, "--mcap", str(session), "--no-history", config=CONFIG
    )
    pub = start_publisher(procs, tmp_path, port, "--synthetic", "8", "--seed", "4", "--linger")
    sent_at: list[tuple[int, float]] = []
    for _ in range(4):  # four seconds of data
        line = pub.wait_line("sent", timeout=30)
        sent_at.append((int(line.split()[1]), float(line.split()[4])))
    t_kill = time.time()
    mon.kill()  # SIGKILL: no finish, no summary, the chunk in progress is lost
    keys = wire.Keys("flutterwatch", "test")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        reader = SessionReader(session)
    assert any(issubclass(x.category, RecordingWarning) for x in w)
    blocks = [v for _, v in reader.values([keys.accel])]
    # the sink closes its chunk at least every 1 s (write path, or timer every 0.25 s): blocks
    # sent more than 1.5 s before the kill (1 s + timer period + delivery slack) are on disk
    safe = max(n for n, t in sent_at if t < t_kill - 1.5)
    assert len(blocks) >= safe, (len(blocks), sent_at, t_kill)
    expected = [v for s, v in synthetic_messages(8, 4, "x") if s == "accel"]
    assert [b.seq for b in blocks] == list(range(len(blocks)))
    assert all(np.array_equal(a.samples, b.samples) for a, b in zip(blocks, expected))
    assert reader.attachments and reader.attachments[0].name == "loci.json"


def test_end_of_stream_overtaking_the_last_block_loses_nothing(procs, tmp_path, bah_loci):
    # The end-of-stream status travels on another key than the accel blocks and can arrive before
    # the last of them: here it is sent 0.3 s BEFORE the last block (and so logged before it).
    # It names the last sequence number of each stream: the monitor stops by itself only once
    # that block has arrived, and the replay of its session processes every block too.
    from flutterwatch.replay.run import ReplayConfig
    from flutterwatch.replay.run import main as replay_main
    from flutterwatch.service.recording.reader import SessionReader

    port = free_port()
    report, session = tmp_path / "report.json", tmp_path / "session.mcap"
    mon = start_monitor(
        procs,
        tmp_path,
        port,
        bah_loci,
        "--report",
        str(report),
        "--no-history",
        "--mcap",
        str(session),
        config=CONFIG,
    )
    pub = start_publisher(procs, tmp_path, port, "--synthetic", "2", "--seed", "5", "--eos-early")
    pub.wait_line("done", timeout=30)
    sent = [int(x) for x in pub.lines[-2].split()[1:3]]
    assert mon.wait(60) == 0, mon.stderr()[-3000:]
    live = json.loads(report.read_text())
    assert live["ingest"]["source"]["received"]["accel"] == sent[0]
    assert live["ingest"]["accel_blocks"] == sent[0]  # every block processed, not only received
    assert live["ingest"]["end_of_stream"]["pending"] == {}
    # in the file the notice precedes the last block, in file order and in log time
    order = [
        (m.topic.rsplit("/", 1)[-1], m.log_time_ns)
        for m in SessionReader(session).messages(order="file")
    ]
    i_eos = next(k for k, (t, _) in enumerate(order) if t == "status")
    i_last = max(k for k, (t, _) in enumerate(order) if t == "accel")
    assert i_eos < i_last and order[i_eos][1] < order[i_last][1]
    res = replay_main(ReplayConfig(str(session), quiet=True), out=io.StringIO(), err=io.StringIO())
    assert res.report["ingest"]["accel_blocks"] == sent[0]
    assert live["test_points"] and res.report["test_points"] == live["test_points"]


def test_an_unsequenced_notice_overtaking_the_last_block_still_ends_the_run(
    procs, tmp_path, bah_loci
):
    # an older source's notice names no sequence numbers, so it ends the streams where it
    # arrives; here it arrives 0.3 s before the last block, which then reopens the accel
    # stream: the monitor must neither hang (it used to wait forever: nothing pending, the
    # stream no longer ended) nor lose the block; it stops once the streams are quiet (10 s)
    port = free_port()
    report = tmp_path / "report.json"
    mon = start_monitor(
        procs, tmp_path, port, bah_loci, "--report", str(report), "--no-history", config=CONFIG
    )
    pub = start_publisher(
        procs,
        tmp_path,
        port,
        "--synthetic",
        "2",
        "--seed",
        "5",
        "--eos-early",
        "--eos-unsequenced",
    )
    pub.wait_line("done", timeout=30)
    sent = [int(x) for x in pub.lines[-2].split()[1:3]]
    assert mon.wait(60) == 0, mon.stderr()[-3000:]
    r = json.loads(report.read_text())
    assert r["ingest"]["accel_blocks"] == sent[0]  # the overtaken block processed too
    eos = r["ingest"]["end_of_stream"]
    assert eos["notices"] == 1 and eos["unsequenced"] == 1 and eos["overtaken"] >= 1
    assert eos["contradicted"] == 0 and eos["pending"] == {}
    assert "overtook the last values" in mon.stderr()


def test_a_forged_end_of_stream_does_not_stop_the_monitor(procs, tmp_path, bah_loci):
    # an attacker who reads the run id sends an end-of-stream notice naming the real run and a
    # last sequence number 5 blocks ahead, 2 s into a 4 s stream: the streams "end" there, the
    # next real values contradict it, and the monitor goes on to the real end of the stream
    port = free_port()
    report = tmp_path / "report.json"
    mon = start_monitor(
        procs, tmp_path, port, bah_loci, "--report", str(report), "--no-history", config=CONFIG
    )
    pub = start_publisher(
        procs, tmp_path, port, "--synthetic", "4", "--seed", "6", "--forge-eos-at", "16", "--eos"
    )
    pub.wait_line("done", timeout=60)
    sent = [
        int(x) for x in next(x for x in reversed(pub.lines) if x.startswith("sent ")).split()[1:3]
    ]
    assert mon.wait(60) == 0, mon.stderr()[-3000:]
    r = json.loads(report.read_text())
    assert r["ingest"]["accel_blocks"] == sent[0] == 32  # every block, to the real end
    eos = r["ingest"]["end_of_stream"]
    assert eos["notices"] == 2 and eos["contradicted"] >= 1 and eos["pending"] == {}
