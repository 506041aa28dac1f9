"""Replay of a live session (recorded by `flutterwatch monitor` over zenoh, see conftest.py).

The pipeline is deterministic (data times decide, single-threaded BLAS): replaying the same
values through the same code gives bit-identical estimates and alarms, so equality is exact
(the only difference is the run id: a replay is a new run).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from flutterwatch import cli
from flutterwatch.replay.run import ReplayConfig, main
from flutterwatch.service import wire
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.recording.reader import SessionReader
from tests.replay.feed import SPEEDS, mode_truth, write_loci

KEYS = wire.Keys("flutterwatch", "test")


def anon(values, seq: bool = True):
    """Without the run id (a replay is a new run) and, for a partial replay, the message
    counter within the run."""
    return [dataclasses.replace(v, run_id="x", **({} if seq else {"seq": 0})) for v in values]


def logged(live):
    r = SessionReader(live.mcap)
    return [v for _, v in r.values([KEYS.estimate])], [v for _, v in r.values([KEYS.alarm])]


def test_replay_reproduces_the_live_estimates_and_alarms_exactly(live, tmp_path):
    est, alarms = logged(live)
    res = main(ReplayConfig(str(live.mcap), quiet=True, report_path=str(tmp_path / "r.json")))
    # not vacuous: three test points and sliding windows, and alarms from both
    assert len([e for e in est if e.window == "test_point"]) == 3
    assert len([e for e in est if e.window == "sliding"]) >= 10
    assert {a.kind for a in alarms} >= {"threshold"} and len(alarms) >= 2
    assert anon(res.estimates) == anon(est)  # bit for bit: every field, every float
    assert anon(res.alarms) == anon(alarms)
    assert res.run_id != live.report["run_id"] and all(
        e.run_id == res.run_id for e in res.estimates
    )
    # the report: the live monitor's test points and alarms, unchanged
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["test_points"] == live.report["test_points"]
    assert rep["alarms"] == live.report["alarms"]
    assert rep["replay"]["recorded_run_id"] == live.report["run_id"]
    assert rep["replay"]["configuration"] == "recorded" and rep["loci"]["source"] == "recorded"
    assert rep["replay"]["file"]["complete"] and res.warnings == ()
    # and the estimates are right: mode 1 within 2 % of the truth (8 s at 2-4 % damping:
    # sigma_f/f ~ zeta/sqrt(2 pi zeta f T) < 0.4 %; the measured sigma_f/f is ~0.5-0.8 %)
    for tp, v in zip(rep["test_points"], SPEEDS):
        assert tp["airspeed_eas_m_s"] == pytest.approx(v, rel=1e-12)
        (m1,) = [m for m in tp["modes"] if m["predicted_mode"] == 1]
        assert m1["frequency_hz"] == pytest.approx(mode_truth(v)[0][0], rel=0.02)
        assert m1["predicted_frequency_hz"] == pytest.approx(mode_truth(v)[0][0], rel=1e-9)


def test_the_window_workers_change_nothing(live):
    # sliding windows in worker processes (the default) or inline in the replay's process (a
    # campaign's tasks): the same estimates and alarms, bit for bit, in the same order
    inline = main(ReplayConfig(str(live.mcap), quiet=True, window_workers=0))
    default = main(ReplayConfig(str(live.mcap), quiet=True))
    assert len([e for e in inline.estimates if e.window == "sliding"]) >= 10
    assert anon(default.estimates) == anon(inline.estimates)
    assert anon(default.alarms) == anon(inline.alarms)
    with pytest.raises(ConfigError, match="window_workers"):
        ReplayConfig(str(live.mcap), window_workers=-1)


def test_pacing_changes_nothing_but_the_duration(live):
    # the live log times span ~6 s of wall clock (published at 6x); at 300x that is ~20 ms
    est, _ = logged(live)
    res = main(ReplayConfig(str(live.mcap), speed=300.0, quiet=True))
    assert anon(res.estimates) == anon(est)


def test_command_prints_the_table_and_writes_report_plot_and_rrd(live, tmp_path, capsys):
    report, png, rrd = tmp_path / "r.json", tmp_path / "r.png", tmp_path / "r.rrd"
    rc = cli.main(
        [
            "replay",
            str(live.mcap),
            "--quiet",
            "--table",
            "--report",
            str(report),
            "--plot",
            str(png),
            "--rrd",
            str(rrd),
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    rep = json.loads(report.read_text())
    # the report's fields and units
    assert rep["format"] == "flutterwatch-report" and rep["version"] == 1
    assert (
        rep["units"]["airspeed_eas_m_s"].startswith("m/s")
        and rep["units"]["frequency_hz"] == "Hz"
        and rep["units"]["damping_ratio"].startswith("1")
        and rep["units"]["time_ns"].startswith("ns")
    )
    for tp in rep["test_points"]:
        assert set(tp) >= {"id", "airspeed_eas_m_s", "start_ns", "end_ns", "modes", "quality"}
        for m in tp["modes"]:
            assert set(m) >= {
                "frequency_hz",
                "frequency_hz_std",
                "damping_ratio",
                "damping_ratio_std",
                "predicted_mode",
                "predicted_frequency_hz",
                "predicted_damping_ratio",
                "mac",
            }
            assert 0 < m["damping_ratio"] < 1 and m["damping_ratio_std"] > 0
    for a in rep["alarms"]:
        assert set(a) >= {"level", "kind", "mode", "airspeed_eas_m_s", "time_ns"}
    # the table: one row per identified mode, with the test point's EAS and its alarms
    lines = out.splitlines()
    header = next(i for i, ln in enumerate(lines) if ln.startswith("test point"))
    assert "EAS [m/s]" in lines[header] and "ζ [%] ±1σ" in lines[header]
    for tp in rep["test_points"]:
        (row,) = [ln for ln in lines if ln.startswith(tp["id"] + " ")]
        assert f"{tp['airspeed_eas_m_s']:.1f}" in row
        m = min(tp["modes"], key=lambda m: m["predicted_mode"] or 0)
        assert f"{m['frequency_hz']:.3f}±{m['frequency_hz_std']:.3f}" in row
        assert f"{100 * m['damping_ratio']:.2f}±{100 * m['damping_ratio_std']:.2f}" in row
    tp_alarms = [a for a in rep["alarms"] if a["window"] == "test_point"]
    assert tp_alarms and all(f"{a['level']} {a['kind']} m{a['mode']}" in out for a in tp_alarms)
    assert f"Alarms raised ({len(rep['alarms'])})" in out
    # the plot and the rerun recording
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert (
        png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and img.shape[0] > 600 and img.shape[1] > 900
    )
    assert float(np.std(img[..., :3])) > 0.05  # drawn on, not a blank canvas
    assert rrd.stat().st_size > 10_000


def test_loci_override_changes_predictions_and_raises_the_deviation_alarm(live, tmp_path):
    other = write_loci(tmp_path / "other.json", mode1_damping_offset=0.05, model="stiff")
    res = main(ReplayConfig(str(live.mcap), quiet=True, loci_path=str(other)))
    rep = res.report
    assert rep["loci"] == {"file": str(other), "model": "stiff", "source": "--loci"}
    for tp, v in zip(rep["test_points"], SPEEDS):
        (m1,) = [m for m in tp["modes"] if m["predicted_mode"] == 1]
        # the loci are linear in speed between 5 m/s grid points: interpolation is exact
        assert m1["predicted_damping_ratio"] == pytest.approx(mode_truth(v)[0][1] + 0.05, abs=1e-12)

    # measured ~2.5 % with sigma <= 0.8 % against a predicted 7-9 %: more than 3 sigma away
    def deviations(alarms):
        return [
            a
            for a in alarms
            if a.kind == "deviation" and a.mode == 1 and a.evidence()["window"] == "test_point"
        ]

    dev = deviations(res.alarms)
    assert dev and all("less" in a.message for a in dev)
    assert not deviations(logged(live)[1])  # the recorded loci are the truth


def test_test_point_and_time_range_replay_the_same_estimates(live):
    est, _ = logged(live)
    tp2 = [e for e in est if e.test_point_id == "TP2" and e.window == "test_point"]
    res = main(ReplayConfig(str(live.mcap), quiet=True, test_point="TP2"))
    assert [t["id"] for t in res.report["test_points"]] == ["TP2"]
    mine = [e for e in res.estimates if e.window == "test_point" and e.test_point_id == "TP2"]
    assert anon(mine, seq=False) == anon(
        tp2, seq=False
    )  # its samples, its end, its identification: identical
    # a data-time range: the windows inside it are the live windows (same data, same schedule)
    first = min(e.window_start_ns for e in est)
    origin = SessionReader(live.mcap)
    t0 = next(v.t0_ns for _, v in origin.values([KEYS.accel]))
    res = main(ReplayConfig(str(live.mcap), quiet=True, start_s=5.0, end_s=20.0))
    lo, hi = t0 + 5 * 10**9, t0 + 20 * 10**9
    wins = [e for e in res.estimates if e.window == "sliding"]
    live_wins = [
        e
        for e in est
        if e.window == "sliding" and e.window_start_ns >= lo and e.window_end_ns <= hi
    ]
    assert len(live_wins) >= 4 and first < lo
    assert anon([w for w in wins if w.window_start_ns >= lo], seq=False) == anon(
        live_wins, seq=False
    )
    assert all(w.window_end_ns <= hi for w in wins)
    assert res.report["replay"]["outside_range"]["accel"] > 0
    # a range from 1 ms before a live window's start: the range's first block begins before it
    # and (but for a start on a block boundary) ends after it; the window is cut all the same,
    # since the windows begin where the data begin (the block's start), not after its end. Before,
    # this was the flake of the comparison above whenever a window started in the first block.
    m = live_wins[1].window_start_ns
    start_s = (m - t0) / 1e9 - 0.001
    res = main(ReplayConfig(str(live.mcap), quiet=True, start_s=start_s, end_s=start_s + 10.0))
    first = next(e for e in res.estimates if e.window == "sliding")
    assert anon([first], seq=False) == anon([live_wins[1]], seq=False)


def test_argument_errors_are_one_line(live, tmp_path, capsys):
    for argv, words in (
        (["--test-point", "TP9"], "TP9"),
        (["--from", "10", "--to", "5"], "--to"),
        (["--speedup", "0"], "--speedup"),
        (["--aircraft", "x"], "--publish"),
        (["--test-point", "TP1", "--from", "1"], "--test-point"),
    ):
        assert cli.main(["replay", str(live.mcap), "--quiet", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (argv, err)


def test_pacer_releases_values_at_speed_times_the_log_rate():
    from flutterwatch.replay.stream import Pacer
    from flutterwatch.service.sources.sequence import SeqCheck  # noqa: F401 - only for the Received type
    from flutterwatch.service.stream import Received

    class Fake:  # a monotonic clock that only moves when slept on
        t = 100.0

        def now(self):
            return self.t

        def sleep(self, s):
            assert s > 0
            self.t += s

    clock = Fake()
    rs = [
        Received("flight", "k", None, 5 * 10**9 + k * 250_000_000, b"", None)  # type: ignore[arg-type]
        for k in range(9)
    ]  # 2 s of log time
    released = []
    for r in Pacer(rs, 4.0, now=clock.now, sleep=clock.sleep):
        released.append(clock.t)
    # at 4x, value k is due (k * 0.25 s) / 4 after the first: exactly, the clock is exact
    assert released == pytest.approx([100.0 + k * 0.0625 for k in range(9)], abs=1e-12)
    assert list(Pacer(rs, None)) == rs  # as fast as possible: no clock at all
