"""The overlay as a flight-test engineer reads it: legend, colours, series, trend band, plan, compaction.

Every test writes a real ``.rrd`` and reads it back (rerun.chunk.RrdReader, the blueprint store
included). Values travel as float64, so the trend band is compared with the analytic
``mean +- 2 sqrt(a^T C a)`` to 1e-12 relative (a few roundings of sums of three terms).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from flutterwatch.service.overlay.loci import MODE_COLORS
from flutterwatch.service.overlay.writer import RerunWriter
from flutterwatch.service.sinks.adapters import RerunLogSink
from flutterwatch.service.sinks.decision_aids import steady, trend_band, trend_curve
from flutterwatch.service.wire import EstimateMsg, FlightState, ModeMsg
from tests.service.sinks.test_rerun_sink import T0, Recording, _block, _loci

S = 10**9


def _rgba(c: tuple[int, int, int]) -> int:
    r, g, b = c
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def _chunks(path: Path) -> int:
    return sum(1 for _ in RrdReader(path).stream())


def _flight(t_s: float, eas: float) -> FlightState:
    return FlightState("sim", int(t_s * 10), T0 + int(t_s * S), eas, eas, 1.225, 0.3, 3000.0, "")


def _est(seq: int, window: str, eas: float, t0_s: float, t1_s: float, tp: str = "") -> EstimateMsg:
    return EstimateMsg(
        "mon",
        seq,
        T0 + int(t1_s * S),
        tp,
        eas,
        window,
        T0 + int(t0_s * S),
        T0 + int(t1_s * S),
        (ModeMsg(7.1, 0.05, 0.02, 0.002, predicted_mode=2),),
    )


# linear trend of damping vs EAS [m/s]: zeta = 0.05 - 1e-4 v, with a known covariance
COEF = [0.05, -1e-4]
COV = [[4e-6, -1.5e-8], [-1.5e-8, 1e-10]]


def _evidence(vs: list[float]) -> dict:
    return {
        "trend_coefficients": COEF,
        "trend_coefficients_covariance": COV,
        "trend_airspeeds_eas_m_s": vs,
    }


# ---------------------------------------------------------------------------------------------
# pure helpers


def test_trend_band_is_the_delta_method_interval():
    v = np.array([100.0, 250.0, 400.0])
    mean, lo, hi = trend_band(COEF, COV, v, z=2.0)
    np.testing.assert_allclose(mean, 0.05 - 1e-4 * v, rtol=1e-14)
    std = np.sqrt(COV[0][0] + 2 * v * COV[0][1] + v**2 * COV[1][1])  # a = (1, v)
    np.testing.assert_allclose(hi - mean, 2 * std, rtol=1e-12)
    np.testing.assert_allclose(mean - lo, 2 * std, rtol=1e-12)


def test_trend_curve_spans_the_fitted_points_to_the_check_speed():
    c = trend_curve(2, _evidence([120.0, 150.0, 180.0]), 1.15 * 210.0)
    assert c.airspeed_eas_m_s[0] == 120.0 and c.airspeed_eas_m_s[-1] == pytest.approx(
        241.5, abs=1e-12
    )
    assert trend_curve(2, {"damping_at_check": 0.01}, 200.0) is None  # no fit in the evidence


@pytest.mark.parametrize(
    "eas, ok",
    [
        ([200.0, 200.5, 199.7], True),  # within max(2 % x 200, 3 m/s) = 4 m/s
        ([200.0, 203.9], True),
        ([200.0, 205.0], False),  # accelerating between points
        ([50.0, 52.9], True),
        ([50.0, 53.2], False),  # the 3 m/s floor at low speed
        ([], False),  # no air data over the window
    ],
)
def test_steady_uses_the_test_point_tolerance(eas, ok):
    assert steady(eas) is ok


# ---------------------------------------------------------------------------------------------
# the recording


def _session(tmp_path: Path, **kw) -> tuple[RerunWriter, Path]:
    path = tmp_path / "s.rrd"
    sink = RerunWriter(rrd_path=str(path), time_origin_ns=T0, **kw)
    return sink, path


def test_legend_is_shown_on_both_overlay_views(tmp_path):
    sink, path = _session(tmp_path)
    sink.close()
    reader = RrdReader(path)
    legends = []
    for chunk in reader.stream(store=reader.blueprints()[0]):
        rb = chunk.to_record_batch()
        if "PlotLegend:visible" in rb.schema.names:
            legends.append(rb.column("PlotLegend:visible").to_pylist()[0])
    assert legends == [[True], [True]]  # frequency and damping views of the overlay tab


def test_one_colour_and_one_legend_name_per_mode_across_series(tmp_path):
    sink, path = _session(tmp_path)
    log = RerunLogSink(sink, _loci(), 0.015, plan_eas_m_s=(60.0, 100.0, 140.0))
    sink.log_estimate(_est(0, "test_point", 100.0, 0, 30, "TP1"))
    sink.log_trend(trend_curve(2, _evidence([60.0, 100.0]), 1.15 * 140.0), "TP1", 140.0, 161.0)
    log.close()
    rec = Recording(path)
    two = [
        rec.static[e]
        for e in (
            "/predicted/damping_pct/mode2",
            "/predicted/frequency_hz/mode2",
            "/measured/damping_pct/mode2",
            "/measured/damping_pct/mode2/band",
            "/trend/damping_pct/mode2/TP1",
        )
    ]
    for st in two:
        colors = st.get("SeriesLines:colors") or st.get("SeriesPoints:colors")
        names = st.get("SeriesLines:names") or st.get("SeriesPoints:names")
        assert colors == [_rgba(MODE_COLORS[1])] and names == ["mode 2"]
    assert rec.static["/predicted/damping_pct/mode1"]["SeriesLines:colors"] == [
        _rgba(MODE_COLORS[0])
    ]
    # the planned points at 0 % and the next point / check speed on the trend
    assert rec.column("/plan/damping_pct/points", "airspeed") == [60, 100, 140]
    np.testing.assert_array_equal(rec.scalars("/plan/damping_pct/points").ravel(), [0, 0, 0])
    assert rec.column("/trend/damping_pct/mode2/TP1/check", "airspeed") == [140, 161]
    # the check mark sits on the fitted mean, 100 x (0.05 - 1e-4 v) [%]; np.interp on the
    # 60-point curve is exact for a line up to rounding (1e-12)
    np.testing.assert_allclose(
        rec.scalars("/trend/damping_pct/mode2/TP1/check").ravel(),
        [100 * (0.05 - 1e-4 * 140), 100 * (0.05 - 1e-4 * 161)],
        rtol=1e-12,
    )
    # the threshold is a readable line (3 px, not 1)
    assert rec.static["/predicted/damping_pct/threshold"]["SeriesLines:widths"] == [3.0]


def test_test_points_and_steady_sliding_windows_are_distinct_series(tmp_path):
    sink, path = _session(tmp_path)
    for k in range(31):  # steady at 100 m/s over 0..30 s, then accelerating 100 -> 130 m/s
        sink.log_flight(_flight(k, 100.0))
    for k in range(31):
        sink.log_flight(_flight(30 + k, 100.0 + k))
    sink.log_estimate(_est(0, "test_point", 100.0, 0, 30, "TP1"))
    sink.log_estimate(_est(1, "sliding", 100.0, 0, 30))  # steady: drawn
    sink.log_estimate(_est(2, "sliding", 115.0, 30, 60))  # accelerating: left out
    sink.close()
    rec = Recording(path)
    assert rec.column("/measured/damping_pct/mode2", "airspeed") == [100]
    assert rec.column("/measured/damping_pct/sliding/mode2", "airspeed") == [100]
    assert sink.sliding_left_out == 1
    tp = rec.static["/measured/damping_pct/mode2"]
    sl = rec.static["/measured/damping_pct/sliding/mode2"]
    assert tp["SeriesPoints:markers"] != sl["SeriesPoints:markers"]
    assert sl["SeriesPoints:marker_sizes"][0] < tp["SeriesPoints:marker_sizes"][0]
    assert "/measured/damping_pct/sliding/mode2/band" not in rec.rows  # bars: test points only


def test_sliding_windows_all_or_none(tmp_path):
    for choice, rows in (("all", [100, 115]), ("off", None)):
        (tmp_path / choice).mkdir()
        sink, path = _session(tmp_path / choice, sliding_windows=choice)
        sink.log_estimate(_est(1, "sliding", 100.0, 0, 30))
        sink.log_estimate(_est(2, "sliding", 115.0, 30, 60))
        sink.close()
        rec = Recording(path)
        got = (
            rec.column("/measured/damping_pct/sliding/mode2", "airspeed")
            if "/measured/damping_pct/sliding/mode2" in rec.rows
            else None
        )
        assert got == rows


def test_trend_band_entity_holds_the_band_and_older_trends_are_hidden(tmp_path):
    sink, path = _session(tmp_path)
    sink.log_trend(trend_curve(2, _evidence([60.0, 100.0]), 140.0), "TP2", 120.0, 140.0)
    sink.log_trend(trend_curve(2, _evidence([60.0, 100.0, 120.0]), 161.0), "TP3", 140.0, 161.0)
    sink.close()
    rec = Recording(path)
    v = np.array(rec.column("/trend/damping_pct/mode2/TP3", "airspeed"), float)
    assert v[0] == 60 and v[-1] == 161  # whole m/s from the lowest fitted point to the check speed
    band = np.array(rec.column("/trend/damping_pct/mode2/TP3/band", "Scalars:scalars"), float)
    assert band.shape == (v.size, 2)
    # the rows are at the rounded EAS of curve points; recompute at the curve's own EAS
    c = trend_curve(2, _evidence([60.0, 100.0, 120.0]), 161.0)
    seq = np.rint(c.airspeed_eas_m_s)
    keep = np.concatenate([[True], np.diff(seq) > 0])
    _, lo, hi = trend_band(COEF, COV, c.airspeed_eas_m_s[keep])
    np.testing.assert_allclose(band[:, 0], 100 * lo, rtol=1e-12)
    np.testing.assert_allclose(band[:, 1], 100 * hi, rtol=1e-12)
    old = rec.static["/trend/damping_pct/mode2/TP2"]
    assert old["SeriesLines:visible_series"] == [False]
    assert old["SeriesLines:names"] == ["mode 2 earlier trends"]
    assert rec.static["/trend/damping_pct/mode2/TP3"].get("SeriesLines:visible_series") is None


def test_out_of_band_modes_get_a_note(tmp_path):
    sink, path = _session(tmp_path)
    log = RerunLogSink(sink, _loci(), 0.015, band_hz=(1.0, 5.0))  # mode 2 (7.0-7.2 Hz) outside
    log.close()
    rec = Recording(path)
    assert "/predicted/damping_pct/mode2" not in rec.rows
    [text] = rec.static["/notes/out_of_band"]["TextDocument:text"]
    assert text.startswith("not shown: mode 2 (7.0-7.2 Hz)") and "1-5 Hz" in text


def test_rrd_is_compacted_on_close_with_the_same_data(tmp_path):
    blocks = [_block(k, T0 + k * 125_000_000) for k in range(300)]  # 300 blocks of 64 samples
    counts, accel = {}, {}
    for compact in (False, True):
        d = tmp_path / str(compact)
        d.mkdir()
        sink = RerunWriter(rrd_path=str(d / "s.rrd"), time_origin_ns=T0, compact=compact)
        for b in blocks:
            sink.log_accel(b)
        sink.close()
        counts[compact] = _chunks(d / "s.rrd")
        accel[compact] = Recording(d / "s.rrd").scalars("/accel")
        if compact:
            before, after = sink.compaction
            assert after < before
        else:
            assert sink.compaction is None
    assert counts[False] >= 300  # one chunk per send_columns call
    assert counts[True] <= 20  # rerun packs them into a few chunks (measured 3, from 302)
    np.testing.assert_array_equal(np.sort(accel[True], axis=0), np.sort(accel[False], axis=0))
    assert accel[True].shape == (300 * 64, 3)
