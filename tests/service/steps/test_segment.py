"""Segmenter and window schedule on synthetic airspeed profiles with known test points."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from flutterwatch.service.config import SegmentConfig
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.steps.segment import (
    RHO0_KG_M3,
    Segmenter,
    TestPointEnd,
    TestPointStart,
    Window,
    WindowSchedule,
    dynamic_pressure_pa,
    eas_from_dynamic_pressure,
)

NS = 1_000_000_000


@dataclass(frozen=True, slots=True)
class FS:
    """Stand-in for flutterwatch.service.wire.FlightState (same fields)."""

    run_id: str
    seq: int
    time_ns: int
    airspeed_true_m_s: float
    airspeed_eas_m_s: float
    density_kg_m3: float
    mach: float
    altitude_m: float
    test_point_id: str | None = None


def profile(
    plateaus,
    dwell_s=30.0,
    ramp_s=10.0,
    rate_hz=20.0,
    noise=0.5,
    seed=1,
    run_id="r1",
    labels=False,
    t0_s=100.0,
):
    """EAS holding each plateau for dwell_s, ramping linearly between them in ramp_s.

    Returns the states and the true (start_s, end_s, eas) of each plateau.
    """
    rng = np.random.default_rng(seed)
    segs, t, truth = [], t0_s, []
    for i, v in enumerate(plateaus):
        if i > 0:
            segs.append((t, t + ramp_s, plateaus[i - 1], v, None))
            t += ramp_s
        segs.append((t, t + dwell_s, v, v, f"TP{i}" if labels else None))
        truth.append((t, t + dwell_s, v))
        t += dwell_s
    states, seq = [], 0
    alt, rho = 3000.0, 0.909  # ISA at 3 km
    for a, b, v0, v1, lab in segs:
        n = round((b - a) * rate_hz)
        for k in range(n):
            tt = a + k / rate_hz
            eas = v0 + (v1 - v0) * (tt - a) / (b - a) + noise * rng.standard_normal()
            tas = eas * math.sqrt(RHO0_KG_M3 / rho)
            states.append(FS(run_id, seq, round(tt * NS), tas, eas, rho, tas / 328.6, alt, lab))
            seq += 1
    return states, truth


def run(seg, states):
    events = []
    for s in states:
        events += seg.update(s)
    return events + seg.finish()


def ends(events):
    return [e for e in events if isinstance(e, TestPointEnd)]


def test_dynamic_pressure_roundtrip():
    # q = rho0 V^2 / 2 exactly; 100 m/s EAS -> 6125 Pa
    assert dynamic_pressure_pa(100.0) == pytest.approx(6125.0, rel=1e-15)
    assert eas_from_dynamic_pressure(6125.0) == pytest.approx(100.0, rel=1e-15)


def test_steady_detection_finds_the_plateaus_with_noise():
    plateaus = [100.0, 120.0, 140.0, 160.0]
    states, truth = profile(plateaus, noise=0.5)
    events = run(Segmenter(SegmentConfig()), states)
    found = ends(events)
    assert [type(e) for e in events] == [TestPointStart, TestPointEnd] * len(plateaus)
    assert len(found) == len(plateaus)
    for e, (a, b, v) in zip(found, truth):
        # ramp at 2 m/s^2 with tol 3 m/s: up to ~1.6 s of ramp passes the window test, plus the
        # 0.5 s smoothing lag -> boundaries within 2.5 s of the true plateau
        assert abs(e.start_ns / NS - a) < 2.5
        assert abs(e.end_ns / NS - b) < 2.5
        # ramp samples inside the point bias the mean by < tol * 2.5 s / 30 s = 0.25 m/s, and
        # the noise mean's standard error is 0.5/sqrt(600) = 0.02 m/s
        assert e.airspeed_eas_m_s == pytest.approx(v, abs=0.3)
        assert e.dynamic_pressure_pa == pytest.approx(
            0.5 * RHO0_KG_M3 * e.airspeed_eas_m_s**2, rel=1e-12
        )
        # noise sigma 0.5 plus the ramp samples inside the point (~4 s of up to 3 m/s of 34 s:
        # variance ~ 0.25 + 4 * 3 / 34 = 0.6)
        assert 0.45 < e.airspeed_eas_std_m_s < 0.9
        assert e.density_kg_m3 == pytest.approx(0.909, rel=1e-12)
        assert e.quality == ()
    assert [e.reason for e in found] == ["steadiness_lost"] * 3 + ["finished"]
    assert [e.index for e in found] == [0, 1, 2, 3]
    starts = [e for e in events if isinstance(e, TestPointStart)]
    for s, e in zip(starts, found):
        assert s.start_ns == e.start_ns and s.detected_ns - s.start_ns >= 10 * NS


def test_isolated_spikes_do_not_split_a_test_point():
    states, _truth = profile([100.0], dwell_s=60.0, noise=0.3)
    # a +15 m/s spike every 10 s: smoothed (tau 0.5 s at 20 Hz, alpha = 0.095) it moves the
    # steadiness signal by 1.4 m/s < 3 m/s, so neither the start nor the end test sees it
    spiked = [
        replace(s, airspeed_eas_m_s=s.airspeed_eas_m_s + 15.0) if i % 200 == 100 else s
        for i, s in enumerate(states)
    ]
    found = ends(run(Segmenter(SegmentConfig()), spiked))
    assert len(found) == 1
    assert found[0].duration_s == pytest.approx(60.0 - 0.05, abs=0.1)
    # unsmoothed, a spike lasting 0.05 s < exit_time 1 s does not end a started point
    late = [
        replace(s, airspeed_eas_m_s=s.airspeed_eas_m_s + 15.0) if i % 200 == 100 and i > 300 else s
        for i, s in enumerate(states)
    ]
    found = ends(run(Segmenter(SegmentConfig(smoothing_s=0.0)), late))
    assert len(found) == 1
    assert found[0].duration_s == pytest.approx(60.0 - 0.05, abs=0.1)
    assert found[0].n_samples == 1200  # the spike samples are inside the point


def test_continuous_acceleration_is_not_a_test_point():
    # 1 m/s^2 for 60 s: any 10 s window spans 10 m/s > 2 * 3 m/s tolerance
    states, _ = profile([100.0, 160.0], dwell_s=0.05, ramp_s=60.0, noise=0.0)
    assert ends(run(Segmenter(), states[1:-1])) == []


def test_short_plateau_below_dwell_is_not_a_test_point():
    # 5 s plateaus joined by 2 m/s^2 ramps: a plateau plus the ramp ends within tolerance
    # (~1.5 s each side) spans < 10 s, so nothing is steady for the 10 s dwell
    states, _ = profile([100.0, 120.0, 140.0], dwell_s=5.0, noise=0.2)
    assert ends(run(Segmenter(SegmentConfig(min_dwell_s=10.0)), states)) == []
    # with a 4 s dwell each plateau is a test point
    assert len(ends(run(Segmenter(SegmentConfig(min_dwell_s=4.0)), states))) == 3


def test_source_labels_are_trusted():
    states, truth = profile([100.0, 120.0, 140.0], labels=True, noise=0.5)
    found = ends(run(Segmenter(SegmentConfig(source="auto")), states))
    assert [e.test_point_id for e in found] == ["TP0", "TP1", "TP2"]
    for e, (a, b, v) in zip(found, truth):
        # a labelled point spans exactly its labelled samples (20 Hz: last sample 0.05 s early)
        assert e.start_ns == round(a * NS)
        assert e.end_ns == round((b - 0.05) * NS)
        assert e.n_samples == 600
        assert e.airspeed_eas_m_s == pytest.approx(v, abs=4 * 0.5 / math.sqrt(600))
    assert [e.reason for e in found] == ["id_changed", "id_changed", "finished"]
    # "steady" ignores the labels and finds the same three plateaus
    found_s = ends(run(Segmenter(SegmentConfig(source="steady")), states))
    assert [e.test_point_id for e in found_s] == [None, None, None]


def test_short_labelled_point_is_flagged():
    states, _ = profile([100.0, 130.0], labels=True, dwell_s=4.0, noise=0.1)
    found = ends(run(Segmenter(SegmentConfig(source="id")), states))
    assert len(found) == 2 and all("short_dwell" in e.quality for e in found)


def test_gap_ends_the_test_point_and_restarts_detection():
    states, _ = profile([100.0], dwell_s=60.0, noise=0.3)
    # remove 20 s..25 s of the plateau (flight-state silence of 5 s > max_gap 1 s)
    t_cut0, t_cut1 = 120 * NS, 125 * NS
    kept = [s for s in states if not (t_cut0 <= s.time_ns < t_cut1)]
    seg = Segmenter()
    events = run(seg, kept)
    found = ends(events)
    assert [e.reason for e in found] == ["gap", "finished"]
    assert found[0].end_ns == t_cut0 - NS // 20
    # detection restarts after the gap: the new point starts at the first sample after it
    assert found[1].start_ns == t_cut1
    assert seg.counts.gaps == 1


def test_block_times_end_a_point_when_flight_state_goes_silent():
    states, _ = profile([100.0], dwell_s=30.0, noise=0.3)
    seg = Segmenter()
    events = []
    for s in states:
        events += seg.update(s)
    assert seg.in_test_point
    last = states[-1].time_ns
    assert seg.advance(last + NS // 2) == []  # within max_gap
    out = seg.advance(last + 2 * NS)
    assert len(out) == 1 and out[0].reason == "gap" and out[0].end_ns == last
    assert not seg.in_test_point and seg.counts.gaps == 1


def test_restarted_source_ends_the_point_and_starts_over():
    a, _ = profile([100.0], dwell_s=30.0, noise=0.3, run_id="r1")
    b, _ = profile([100.0], dwell_s=30.0, noise=0.3, run_id="r2", seed=2, t0_s=10.0)
    seg = Segmenter()
    found = ends(run(seg, a + b))  # r2's clock restarts earlier than r1's: not "out of order"
    assert [(e.run_id, e.reason) for e in found] == [("r1", "run_restarted"), ("r2", "finished")]
    assert seg.counts.restarts == 1 and seg.counts.out_of_order == 0


def test_out_of_order_duplicate_and_invalid_samples_are_counted_and_ignored():
    states, _ = profile([100.0], dwell_s=30.0, noise=0.3)
    bad = list(states)
    bad.insert(300, states[100])  # old sample
    bad.insert(400, bad[399])  # duplicate
    bad.insert(500, replace(states[500], airspeed_eas_m_s=float("nan")))
    bad.insert(501, replace(states[500], airspeed_eas_m_s=-5.0))
    seg = Segmenter()
    clean = ends(run(Segmenter(), states))
    dirty = ends(run(seg, bad))
    assert seg.counts.out_of_order == 2 and seg.counts.invalid == 2
    assert seg.counts.accepted == len(states)
    assert dirty == clean


def test_segment_config_validation_names_the_key():
    with pytest.raises(ConfigError, match="min_dwell_s must be > 0"):
        SegmentConfig(min_dwell_s=0.0)
    with pytest.raises(ConfigError, match="tolerance_fraction"):
        SegmentConfig(tolerance_fraction=0.7)


# --------------------------------------------------------------------------- windows
def test_windows_are_aligned_to_hop_multiples_and_complete():
    ws = WindowSchedule(length_s=2.0, hop_s=0.5)
    out: list[Window] = []
    t = int(10.2 * NS)
    while t <= 15 * NS:
        out += ws.update(t, "r")
        t += NS // 100  # 100 Hz block ends
    # first window starts at the first hop multiple >= 10.2 s, i.e. 10.5 s; ends at 12.5 s ...
    starts = [w.start_ns / NS for w in out]
    assert starts == pytest.approx([10.5, 11.0, 11.5, 12.0, 12.5, 13.0])
    assert all(w.end_ns - w.start_ns == 2 * NS for w in out)
    assert [w.index for w in out] == list(range(6))


def test_windows_begin_where_the_data_begin_so_a_range_replay_cuts_the_live_windows():
    # blocks of 0.25 s from 0.1 s (live) and the same blocks from the one straddling 5.0 s (a
    # replay of the range from 5.0 s: its first block starts at 4.85 s, ends at 5.1 s): the
    # window at 5.0 s begins inside that block, and both schedules cut it
    def blocks(first: float):
        t = first
        while t < 12.0:
            yield int(round(t * NS)), int(round((t + 0.25) * NS))
            t += 0.25

    live, ranged = WindowSchedule(length_s=2.0, hop_s=1.0), WindowSchedule(length_s=2.0, hop_s=1.0)
    lw = [w for t0, end in blocks(0.1) for w in live.update(end, "r", t0)]
    rw = [w for t0, end in blocks(4.85) for w in ranged.update(end, "r", t0)]
    assert [w.start_ns / NS for w in rw] == pytest.approx([5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    assert [(w.start_ns, w.end_ns) for w in lw if w.start_ns >= 5 * NS] == [
        (w.start_ns, w.end_ns) for w in rw
    ]
    assert lw[0].start_ns == 1 * NS  # the live run's first: the first hop multiple >= 0.1 s
    # by the block ends alone the range would start at 6.0 s (the first hop multiple >= 5.1 s)
    late = WindowSchedule(length_s=2.0, hop_s=1.0)
    assert [w for t0, end in blocks(4.85) for w in late.update(end, "r")][0].start_ns == 6 * NS


def test_window_schedule_skips_across_a_gap_and_a_restart():
    ws = WindowSchedule(length_s=1.0, hop_s=0.5, max_gap_s=0.2)
    out = []
    for k in range(301):  # 0 .. 3 s at 100 Hz
        out += ws.update(k * NS // 100, "r")
    assert [w.start_ns / NS for w in out] == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    # windows [2.5, 3.5) has begun, [3.0, 4.0) too (3.0 <= last): both skipped at the gap
    out2 = []
    for k in range(500, 701):  # resumes at 5 s
        out2 += ws.update(k * NS // 100, "r")
    assert ws.skipped == 2
    assert [w.start_ns / NS for w in out2] == pytest.approx([5.0, 5.5, 6.0])
    # a new run_id restarts the schedule (its clock may be earlier): [6.5, 7.5) and [7.0, 8.0)
    # had begun by the last time 7.0 s and are skipped
    out3 = ws.update(int(6.05 * NS), "r2")
    assert out3 == [] and ws.skipped == 4


def test_real_wire_flight_states_with_empty_labels():
    from flutterwatch.service.wire import FlightState

    states, _truth = profile([100.0, 130.0], noise=0.3)
    real = [
        FlightState(
            run_id=s.run_id,
            seq=s.seq,
            time_ns=s.time_ns,
            airspeed_true_m_s=s.airspeed_true_m_s,
            airspeed_eas_m_s=s.airspeed_eas_m_s,
            density_kg_m3=s.density_kg_m3,
            mach=s.mach,
            altitude_m=s.altitude_m,
            test_point_id="",
        )
        for s in states
    ]
    found = ends(run(Segmenter(), real))
    # "" means "between points": detection by steadiness, as for the stand-in
    assert found == ends(run(Segmenter(), states))
    assert len(found) == 2 and found[0].test_point_id is None
