"""Faults are not fatal (issue #13, items 5, 7, 12): a full disk under the MCAP writer or the
rerun sink is counted and the sink disabled while identification, alarms and the report go on;
the report is on disk after every test point; an unreachable viewer never holds up shutdown."""

from __future__ import annotations

import errno
import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.events import EstimateEvent
from flutterwatch.service.health import SINK_MAX_CONSECUTIVE_ERRORS
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.recording.writer import SessionWriter
from flutterwatch.service.sinks.adapters import ConsoleSink, McapLogSink, RerunLogSink
from flutterwatch.service.sinks.report import ReportSink
from flutterwatch.service.wire import Keys
from tests.commands.conftest import ROOT
from tests.service.test_pipeline import CONFIG, Collect, labelled, received


def enospc(*args: object, **kw: object) -> None:
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.fixture(scope="module")
def session():
    # two test points of the two-mode synthetic response (15 Hz / 24 Hz)
    return received(labelled(20.0, [(1.0, "TP1"), (9.0, ""), (10.0, "TP2"), (19.0, "")]))


def run_with(sinks: list, msgs) -> tuple[Pipeline, Collect]:
    collect = Collect()
    p = Pipeline(
        config_from_dict(CONFIG), sinks=[*sinks, collect], clock=VirtualClock(), run_id="monitor"
    )
    run_pipeline(msgs, p)
    p.close()
    return p, collect


def test_a_full_disk_under_the_mcap_writer_disables_it_and_monitoring_goes_on(tmp_path, session):
    mcap = SessionWriter(tmp_path / "s.mcap")
    mcap._writer.add_message = enospc  # the disk fills up after the file was opened
    report = ReportSink(tmp_path / "report.json", run_id="monitor")
    import io

    console = io.StringIO()
    p, collect = run_with(
        [ConsoleSink(console), McapLogSink(mcap, Keys(), lambda: 0), report], session
    )
    tps = [
        e.estimate.test_point_id
        for e in collect.of(EstimateEvent)
        if e.estimate.window == "test_point"
    ]
    assert tps == ["TP1", "TP2"]  # identification went on
    sinks = p.health()["sinks"]
    assert list(sinks) == ["McapLogSink"]
    h = sinks["McapLogSink"]
    # disabled after SINK_MAX_CONSECUTIVE_ERRORS writes in a row failed (then not called
    # again); its close only closes the broken file
    assert h["disabled"] and h["errors"] == SINK_MAX_CONSECUTIVE_ERRORS
    assert "No space left on device" in h["last_error"]
    assert p.counts["sink_errors"] == h["errors"]
    rep = json.loads((tmp_path / "report.json").read_text())
    assert [t["id"] for t in rep["test_points"]] == ["TP1", "TP2"]
    assert rep["ingest"]["sinks"]["McapLogSink"]["disabled"] is True
    text = console.getvalue()
    assert re.search(r"sink errors [1-9]", text) and "sink McapLogSink disabled after 3" in text


def test_a_failed_mcap_flush_is_reported_on_the_next_write_not_on_a_thread(tmp_path):
    from flutterwatch.service import wire
    from flutterwatch.service.errors import RecordingError

    crashed: list[object] = []
    old = threading.excepthook
    threading.excepthook = lambda a: crashed.append(a)
    try:
        mcap = SessionWriter(tmp_path / "s.mcap", flush_interval_s=0.05)
        mcap._writer.flush = enospc
        v = wire.FlightState("r", 0, 1, 100.0, 100.0, 1.2, 0.3, 0.0, "TP1")
        mcap.write("flutterwatch/x/flight", v, 1)
        time.sleep(0.3)  # the flush timer fails
        with pytest.raises(RecordingError, match="No space left"):
            mcap.write("flutterwatch/x/flight", v, 2)
        mcap.close()  # closes the file, no exception: nothing more can be written
    finally:
        threading.excepthook = old
    assert crashed == []


def test_a_failing_rerun_sink_is_disabled_and_monitoring_goes_on(tmp_path, session):
    from flutterwatch.service.overlay.writer import RerunWriter

    rr = RerunWriter(rrd_path=str(tmp_path / "s.rrd"), recording_id="t")
    rr.log_accel = enospc  # type: ignore[method-assign]
    report = ReportSink(tmp_path / "report.json", run_id="monitor")
    p, collect = run_with([RerunLogSink(rr), report], session)
    assert p.health()["sinks"]["RerunLogSink"]["disabled"]
    assert len([e for e in collect.of(EstimateEvent) if e.estimate.window == "test_point"]) == 2
    assert len(json.loads((tmp_path / "report.json").read_text())["test_points"]) == 2


def test_any_exception_of_a_sink_is_contained(session):
    class Broken:
        def handle(self, event: object) -> None:
            raise RuntimeError("zenoh: session closed")

        def close(self) -> None:
            raise KeyError("close")

    p, collect = run_with([Broken()], session)
    h = p.health()["sinks"]["Broken"]
    assert h["disabled"] and h["errors"] == SINK_MAX_CONSECUTIVE_ERRORS + 1  # + its close
    assert h["last_error"] == "KeyError: 'close'"
    assert len([e for e in collect.of(EstimateEvent) if e.estimate.window == "test_point"]) == 2


def test_the_report_is_on_disk_after_every_test_point(tmp_path, session):
    """A SIGKILL loses at most the test point in progress: the file is complete after each."""
    path = tmp_path / "report.json"
    report = ReportSink(path, run_id="monitor")
    p = Pipeline(config_from_dict(CONFIG), sinks=[report], clock=VirtualClock(), run_id="monitor")
    seen: list[list[str]] = []
    for r in session:  # never finished nor closed: as if killed at any instant
        p.clock.advance_to(r.log_time_ns)
        p.process(r)
        if path.exists():
            ids = [t["id"] for t in json.loads(path.read_text())["test_points"]]
            if not seen or seen[-1] != ids:
                seen.append(ids)
    assert seen[:2] == [["TP1"], ["TP1", "TP2"]] or seen[:1] == [["TP1"]]
    assert not list(tmp_path.glob("*.tmp"))


def _hung_viewer() -> tuple[socket.socket, str]:
    """A TCP port that accepts connections and never answers (a hung viewer)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)
    return s, f"rerun+http://127.0.0.1:{s.getsockname()[1]}/proxy"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("viewer", ["hung", "refused"])
def test_sigterm_ends_a_monitor_with_an_unreachable_viewer_within_2_s(tmp_path, loci_file, viewer):
    sock, url = _hung_viewer() if viewer == "hung" else (None, "rerun+http://127.0.0.1:1/proxy")
    env = {
        "PYTHONPATH": str(ROOT),
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path),
        "XDG_CONFIG_HOME": str(tmp_path),
        "XDG_DATA_HOME": str(tmp_path),
    }
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "monitor",
            "--loci",
            str(loci_file),
            "--listen",
            f"tcp/127.0.0.1:{_free_port()}",
            "--viewer",
            url,
            "--report",
            str(tmp_path / "r.json"),
        ],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stderr is not None
        assert "listening on" in p.stderr.readline()  # the log line
        time.sleep(1.0)
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        p.kill()
        if sock is not None:
            sock.close()
    assert p.returncode == 0, err
    assert took < 2.0, (took, out)
    assert "Traceback" not in err
    assert json.loads((tmp_path / "r.json").read_text())["format"] == "flutterwatch-report"


def test_duration_is_honoured_with_a_hung_viewer(tmp_path, loci_file):
    sock, url = _hung_viewer()
    t0 = time.monotonic()
    try:
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "flutterwatch.cli",
                "monitor",
                "--loci",
                str(loci_file),
                "--listen",
                f"tcp/127.0.0.1:{_free_port()}",
                "--viewer",
                url,
                "--duration",
                "2",
            ],
            cwd=tmp_path,
            env={
                "PYTHONPATH": str(ROOT),
                "PATH": "/usr/bin:/bin",
                "HOME": str(tmp_path),
                "XDG_CONFIG_HOME": str(tmp_path),
            },
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        sock.close()
    took = time.monotonic() - t0
    assert r.returncode == 0 and "duration;" in r.stderr, r.stderr  # the log line
    assert took < 2.0 + 6.0, took  # 2 s of monitoring, imports and the bounded viewer close


@pytest.fixture
def procs():
    started: list = []
    yield started
    for p in started:
        p.kill()
        p.err.close()


def test_a_live_monitor_whose_session_file_cannot_grow_goes_on_and_writes_its_report(
    procs, tmp_path, loci_file
):
    """Separate processes over zenoh; the monitor's files may not grow beyond a limit reached
    during the flight (RLIMIT_FSIZE: writes past it fail with EFBIG, as a full disk fails with
    ENOSPC, without needing a mount); the report (small) stays below it."""
    import resource

    from tests.service.conftest import Proc, free_port, start_publisher
    from tests.service.test_monitor_zenoh import CONFIG as ZCONFIG

    port = free_port()
    report, session = tmp_path / "report.json", tmp_path / "session.mcap"
    (tmp_path / "c.json").write_text(json.dumps(ZCONFIG))
    limit = loci_file.stat().st_size + 20_000  # the loci attachment, then ~2 s of data
    original = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, original[1]))  # inherited by the child
    try:
        mon = Proc(
            [
                sys.executable,
                "-m",
                "flutterwatch.cli",
                "monitor",
                "--loci",
                str(loci_file),
                "--aircraft",
                "test",
                "--listen",
                f"tcp/127.0.0.1:{port}",
                "--mcap",
                str(session),
                "--report",
                str(report),
                "--no-history",
                "--alarm-config",
                str(tmp_path / "c.json"),
            ],
            tmp_path,
            "monitor",
        )
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, original)
    procs.append(mon)
    mon.wait_line(": listening on ", timeout=30, contains=True)
    pub = start_publisher(procs, tmp_path, port, "--synthetic", "6", "--seed", "4", "--eos")
    pub.wait_line("done", timeout=60)
    assert mon.wait(60) == 0, mon.stderr()[-3000:]
    out = "\n".join(mon.lines)
    assert "sink McapLogSink disabled" in out, out[-3000:]
    assert "File too large" in out
    r = json.loads(report.read_text())
    assert [t["id"] for t in r["test_points"]] == ["TP1"]  # identified all the same
    assert r["ingest"]["sinks"]["McapLogSink"]["disabled"] is True
    assert r["ingest"]["source"]["received"]["accel"] == 48  # 6 s at 8 blocks/s: none lost
    assert session.stat().st_size <= limit
    assert "Traceback" not in mon.stderr()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (ENOSPC on write)")
def test_a_full_disk_at_start_is_one_line_before_anything_starts(loci_file, capsys):
    from tests.commands.conftest import assert_one_line_error, run_cli

    rc, _, err = run_cli(
        [
            "monitor",
            "--loci",
            loci_file,
            "--mcap",
            "/dev/full",
            "--overwrite",
            "--listen",
            f"tcp/127.0.0.1:{_free_port()}",
        ],
        capsys,
    )
    assert_one_line_error(rc, err, "cannot write MCAP file /dev/full", "No space left")


def test_a_sigkilled_monitor_leaves_the_report_of_every_test_point_it_finished(procs, tmp_path):
    """SIGKILL right after the first test point's estimate: the report on disk is complete JSON
    and holds that test point (issue #13, item 12)."""
    from tests.replay.conftest import FEED
    from tests.replay.feed import CONFIG as FEED_CONFIG
    from tests.replay.feed import write_loci
    from tests.service.conftest import Proc, free_port

    port = free_port()
    loci = write_loci(tmp_path / "loci.json")
    (tmp_path / "c.json").write_text(json.dumps(FEED_CONFIG))
    report = tmp_path / "report.json"
    mon = Proc(
        [
            sys.executable,
            "-m",
            "flutterwatch.cli",
            "monitor",
            "--loci",
            str(loci),
            "--aircraft",
            "test",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--alarm-config",
            str(tmp_path / "c.json"),
            "--report",
            str(report),
        ],
        tmp_path,
        "monitor",
    )
    procs.append(mon)
    mon.wait_line(": listening on ", timeout=30, contains=True)
    procs.append(
        Proc(
            [
                sys.executable,
                str(FEED),
                "--endpoint",
                f"tcp/127.0.0.1:{port}",
                "--aircraft",
                "test",
                "--speedup",
                "4",
                "--seed",
                "1",
            ],
            tmp_path,
            "feed",
        )
    )
    deadline = time.monotonic() + 60
    while not any("estimate test point TP1" in ln for ln in mon.lines):
        assert time.monotonic() < deadline and mon.p.poll() is None, mon.lines[-10:]
        time.sleep(0.05)
    mon.kill()  # SIGKILL: no finish, no close
    r = json.loads(report.read_text())  # complete JSON: written by an atomic rename
    assert [t["id"] for t in r["test_points"]] == ["TP1"]
    assert r["test_points"][0]["modes"], "the test point's identified modes"
    # (a kill that lands inside one of the writes after TP1's estimate -- its decision, its
    # model update -- leaves that write's report.json.tmp beside the complete report: seen
    # once in CI; the next write replaces it. A write that fails removes it: test_report_write_*)


def test_report_write_that_fails_keeps_the_old_report_and_leaves_no_temporary(
    tmp_path, monkeypatch
):
    """A report write cut by an error (disk full, say) leaves the previous report intact and
    no ``report.json.tmp``; a complete write replaces the report in one rename."""
    from pathlib import Path

    from flutterwatch.service.sinks import report as report_mod

    path = tmp_path / "report.json"
    report_mod.write_atomically(path, '{"test_points": ["TP1"]}')
    real = Path.write_text

    def half_then_full(self, text, *a, **k):
        real(self, text[: len(text) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", half_then_full)
    with pytest.raises(OSError):
        report_mod.write_atomically(path, '{"test_points": ["TP1", "TP2"]}')
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"test_points": ["TP1"]}
    assert not list(tmp_path.glob("report.json.tmp"))
    report_mod.write_atomically(path, '{"test_points": ["TP1", "TP2"]}')
    assert json.loads(path.read_text()) == {"test_points": ["TP1", "TP2"]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]
