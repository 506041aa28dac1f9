"""RerunWriter: record to a temporary .rrd, read it back with rerun.chunk.RrdReader, check the values.

No viewer is started and no port is bound: the viewer path is checked with connect_grpc patched.
Values travel as float64 (float32 samples widen exactly), times as int64 ns, so most comparisons
are exact; the few float tolerances are stated where they appear.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from flutterwatch.predictor.locifile import LociFile, PredictedMode
from flutterwatch.service.errors import ConfigError, DataError
from flutterwatch.service.overlay.loci import save_loci_rrd
from flutterwatch.service.overlay.writer import RerunWriter
from flutterwatch.service.wire import AccelBlock, AlarmMsg, EstimateMsg, FlightState, ModeMsg

T0 = 1_700_000_000_000_000_000  # ns
ROW_ID = "rerun.controls.RowId"


# ---------------------------------------------------------------------------------------------
# reading a recording back


class Recording:
    """Rows per entity (in logging order) and the latest static components per entity."""

    def __init__(self, path: Path) -> None:
        reader = RrdReader(path)
        self.n_blueprints = len(reader.blueprints())
        self.app_ids = [s.application_id for s in reader.recordings()]
        rows: dict[str, list[dict]] = defaultdict(list)
        self.static: dict[str, dict] = defaultdict(dict)
        for chunk in reader.stream():
            rb = chunk.to_record_batch()
            cols = {}
            for name in rb.schema.names:
                col = rb.column(name)
                if pa.types.is_duration(col.type):
                    col = col.cast(pa.int64())
                cols[name] = col.to_pylist()
            for i in range(rb.num_rows):
                row = {k: v[i] for k, v in cols.items() if v[i] is not None}
                if chunk.is_static:
                    self.static[chunk.entity_path].update(row)
                else:
                    rows[chunk.entity_path].append(row)
        # row ids are time-ordered TUIDs: sorting restores the logging order across chunks
        self.rows = {e: sorted(r, key=lambda row: row[ROW_ID]) for e, r in rows.items()}

    def column(self, entity: str, name: str) -> list:
        return [row[name] for row in self.rows[entity] if name in row]

    def scalars(self, entity: str) -> np.ndarray:
        return np.array(self.column(entity, "Scalars:scalars"), dtype=float)


# ---------------------------------------------------------------------------------------------
# fixtures


def _loci() -> LociFile:
    """Two modes over speeds 100..300 (model units; speed_m_s = 0.5, so 50..150 m/s)."""
    speeds = np.linspace(100.0, 300.0, 21)
    f1 = 2 * np.pi * (3.0 - 0.002 * (speeds - 100))  # [rad/s]
    f2 = 2 * np.pi * (7.0 + 0.001 * (speeds - 100))
    z1 = 0.03 - 0.0001 * (speeds - 100)  # reaches 1 % at 300
    z2 = np.full_like(speeds, 0.05)
    modes = (
        PredictedMode(1, f1, z1, np.ones(2, complex)),
        PredictedMode(2, f2, z2, np.ones(2, complex)),
    )
    return LociFile(
        "test",
        "transient",
        1.225,
        0.5,
        speeds,
        ("a", "b"),
        modes,
        ({"mode": 1, "speed": 280.0, "frequency_rad_s": 17.0},),
        (),
        {},
    )


def _block(
    seq: int, t0_ns: int, n: int = 64, channels: tuple[str, ...] = ("a", "b", "c")
) -> AccelBlock:
    rng = np.random.default_rng(seq)
    return AccelBlock(
        "run",
        seq,
        t0_ns,
        512.0,
        channels,
        ("m/s^2",) * len(channels),
        rng.standard_normal((n, len(channels))).astype(np.float32),
    )


def _sink(tmp_path: Path, **kw) -> tuple[RerunWriter, Path]:
    path = tmp_path / "s.rrd"
    return RerunWriter(rrd_path=str(path), time_origin_ns=kw.pop("time_origin_ns", T0), **kw), path


# ---------------------------------------------------------------------------------------------
# constructor


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({}, "exactly one of rrd_path and viewer_url"),
        ({"rrd_path": "x.rrd", "viewer_url": "rerun+http://127.0.0.1:9876/proxy"}, "exactly one"),
        ({"rrd_path": "session.mcap"}, r"'session.mcap' must end in '.rrd'"),
        ({"rrd_path": "/nonexistent-dir/x.rrd"}, "does not exist"),
        (
            {"viewer_url": "http://127.0.0.1:9876"},
            r"viewer_url = 'http://127.0.0.1:9876' must start with",
        ),
        ({"rrd_path": "x.rrd", "app_id": ""}, "app_id must be a non-empty string"),
        ({"rrd_path": "x.rrd", "damping_ylim_pct": (5.0, 1.0)}, "damping_ylim_pct"),
        ({"rrd_path": "x.rrd", "frequency_ylim_hz": (0.0, float("nan"))}, "frequency_ylim_hz"),
    ],
)
def test_constructor_rejects_bad_arguments(tmp_path, monkeypatch, kwargs, match):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=match):
        RerunWriter(**kwargs)


def test_viewer_url_streams_with_the_blueprint_and_writes_no_file(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(
        rr.RecordingStream,
        "connect_grpc",
        lambda self, url, default_blueprint=None: calls.append((url, default_blueprint)),
    )
    monkeypatch.setattr(rr.RecordingStream, "save", lambda *a, **k: pytest.fail("save() called"))
    monkeypatch.setattr(rr.RecordingStream, "disconnect", lambda self: None)
    sink = RerunWriter(viewer_url="rerun+http://127.0.0.1:9/proxy", recording_id="r1")
    sink.close()
    assert len(calls) == 1
    assert calls[0][0] == "rerun+http://127.0.0.1:9/proxy"
    assert calls[0][1] is not None  # the blueprint goes with the connection, once
    assert sink.rec.get_recording_id() == "r1"


def test_rrd_has_one_blueprint_and_the_app_id(tmp_path):
    sink, path = _sink(tmp_path, app_id="fw-test")
    sink.close()
    sink.close()  # idempotent
    rec = Recording(path)
    assert rec.n_blueprints == 1
    assert rec.app_ids == ["fw-test"]


# ---------------------------------------------------------------------------------------------
# raw signals


def test_accel_rows_times_and_values(tmp_path):
    sink, path = _sink(tmp_path)
    blocks = [
        _block(0, T0 + 10**9),
        _block(1, T0 + 10**9 + 125_000_000),
        _block(2, T0 + 2 * 10**9, n=17),
    ]
    for b in blocks:
        sink.log_accel(b)
    sink.close()
    rec = Recording(path)
    rows = rec.rows["/accel"]
    assert len(rows) == 64 + 64 + 17  # one row per sample sent
    t = np.array(rec.column("/accel", "time"))
    np.testing.assert_array_equal(
        t, np.concatenate([b.times_ns() for b in blocks]) - T0
    )  # exact ns
    y = rec.scalars("/accel")
    np.testing.assert_array_equal(
        y, np.vstack([b.samples for b in blocks]).astype(float)
    )  # f32 -> f64 exact
    assert rec.static["/accel"]["SeriesLines:names"] == ["a [m/s^2]", "b [m/s^2]", "c [m/s^2]"]


def test_accel_new_channel_set_gets_its_own_entity(tmp_path):
    sink, path = _sink(tmp_path)
    sink.log_accel(_block(0, T0))
    sink.log_accel(_block(0, T0 + 10**9, n=10, channels=("x", "y")))  # publisher restarted
    sink.log_accel(_block(1, T0 + 2 * 10**9, n=5))  # the first layout again
    sink.close()
    rec = Recording(path)
    assert len(rec.rows["/accel"]) == 64 + 5
    assert len(rec.rows["/accel/layout2"]) == 10
    assert rec.scalars("/accel/layout2").shape == (10, 2)
    assert rec.static["/accel/layout2"]["SeriesLines:names"] == ["x [m/s^2]", "y [m/s^2]"]


def test_time_origin_defaults_to_the_first_time_seen(tmp_path):
    path = tmp_path / "o.rrd"
    sink = RerunWriter(rrd_path=str(path))
    sink.log_accel(_block(0, T0 + 5 * 10**9))
    sink.log_flight(FlightState("run", 0, T0 + 6 * 10**9, 100.0, 100.0, 1.225, 0.3, 0.0))
    sink.close()
    rec = Recording(path)
    assert rec.column("/accel", "time")[0] == 0
    assert rec.column("/flight/eas_m_s", "time") == [10**9]


def test_flight_state_series(tmp_path):
    sink, path = _sink(tmp_path)
    rho = 0.9
    for i, v in enumerate((100.0, 150.0, 200.0)):
        tas = v / np.sqrt(rho / 1.225)
        sink.log_flight(FlightState("run", i, T0 + i * 10**8, tas, v, rho, tas / 330.0, 3000.0))
    sink.close()
    rec = Recording(path)
    np.testing.assert_array_equal(rec.scalars("/flight/eas_m_s").ravel(), [100.0, 150.0, 200.0])
    np.testing.assert_allclose(
        rec.scalars("/flight/tas_m_s").ravel(),
        np.array([100.0, 150.0, 200.0]) * np.sqrt(1.225 / rho),
        rtol=1e-15,
    )
    assert rec.column("/flight/mach", "time") == [0, 10**8, 2 * 10**8]


# ---------------------------------------------------------------------------------------------
# predictions and estimates


def test_predictions_on_the_airspeed_timeline_in_m_s(tmp_path):
    sink, path = _sink(tmp_path)
    loci = _loci()
    sink.log_predictions(loci)
    sink.log_damping_threshold(0.015)
    sink.close()
    rec = Recording(path)
    v = loci.speeds * loci.speed_m_s  # 50, 55, ..., 150 m/s: whole numbers, so the index is exact
    for m in loci.modes:
        assert rec.column(f"/predicted/frequency_hz/mode{m.mode}", "airspeed") == list(
            v.astype(int)
        )
        np.testing.assert_allclose(
            rec.scalars(f"/predicted/frequency_hz/mode{m.mode}").ravel(),
            m.frequency_rad_s / (2 * np.pi),
            rtol=1e-15,
        )
        np.testing.assert_allclose(
            rec.scalars(f"/predicted/damping_pct/mode{m.mode}").ravel(),
            100 * m.damping_ratio,
            rtol=1e-15,
        )
        # each mode's alarm lane starts "ok" at the lowest speed and at session start
        first = rec.rows[f"/alarms/state/mode{m.mode}"][0]
        assert (first["StateChange:state"], first["airspeed"], first["time"]) == (["ok"], 50, 0)
    assert rec.column("/predicted/damping_pct/flutter", "airspeed") == [140]  # 280 * 0.5
    np.testing.assert_array_equal(
        rec.scalars("/predicted/damping_pct/threshold").ravel(), [1.5, 1.5]
    )
    assert rec.column("/predicted/damping_pct/threshold", "airspeed") == [50, 150]


def test_predictions_restricted_to_modes(tmp_path):
    sink, path = _sink(tmp_path)
    sink.log_predictions(_loci(), modes=[2])
    with pytest.raises(DataError, match=r"modes \[7\] are not in the loci"):
        sink.log_predictions(_loci(), modes=[2, 7])
    sink.close()
    rec = Recording(path)
    assert "/predicted/frequency_hz/mode2" in rec.rows
    assert "/predicted/frequency_hz/mode1" not in rec.rows
    assert "/predicted/damping_pct/flutter" not in rec.rows  # the flutter mode (1) is not shown


def test_threshold_needs_the_loci_first(tmp_path):
    sink, _ = _sink(tmp_path)
    with pytest.raises(DataError, match="call log_predictions first"):
        sink.log_damping_threshold(0.015)
    sink.close()


def test_estimate_points_and_two_sigma_bars(tmp_path):
    sink, path = _sink(tmp_path)
    modes = (
        ModeMsg(3.0, 0.05, 0.02, 0.004, predicted_mode=2, mac=0.97),
        ModeMsg(9.5, 0.25, 0.04, 0.01),
    )  # unmatched
    est = EstimateMsg("mon", 0, T0 + 10**10, "TP3", 123.4, "test_point", T0, T0 + 10**10, modes)
    sink.log_estimate(est)
    sink.log_estimate(
        EstimateMsg(
            "mon",
            1,
            T0 + 2 * 10**10,
            "TP4",
            130.0,
            "test_point",
            T0,
            T0 + 10**10,
            (ModeMsg(3.1, 0.1, 0.01, 0.002, predicted_mode=2),),
        )
    )
    sink.close()
    rec = Recording(path)
    assert rec.column("/measured/frequency_hz/mode2", "airspeed") == [123, 130]  # EAS, whole m/s
    np.testing.assert_array_equal(rec.scalars("/measured/frequency_hz/mode2").ravel(), [3.0, 3.1])
    # +-2 sigma rows: lo, hi, NaN per estimate; 1e-14 relative covers the f64 sums
    band_f = rec.scalars("/measured/frequency_hz/mode2/band").ravel()
    np.testing.assert_allclose(band_f[[0, 1, 3, 4]], [2.9, 3.1, 2.9, 3.3], rtol=1e-14)
    assert np.isnan(band_f[[2, 5]]).all()
    band_z = rec.scalars("/measured/damping_pct/mode2/band").ravel()
    np.testing.assert_allclose(band_z[[0, 1, 3, 4]], [1.2, 2.8, 0.6, 1.4], rtol=1e-14)
    np.testing.assert_allclose(
        rec.scalars("/measured/damping_pct/mode2").ravel(), [2.0, 1.0], rtol=1e-15
    )
    assert rec.column("/measured/damping_pct/mode2/band", "airspeed") == [123] * 3 + [130] * 3
    np.testing.assert_array_equal(rec.scalars("/measured/frequency_hz/unmatched").ravel(), [9.5])
    np.testing.assert_allclose(
        rec.scalars("/measured/frequency_hz/unmatched/band").ravel()[:2], [9.0, 10.0]
    )
    assert (
        "time" not in rec.rows["/measured/frequency_hz/mode2"][0]
    )  # on the airspeed timeline only


# ---------------------------------------------------------------------------------------------
# latest identification


def test_spectrum_is_linear_in_frequency_and_log_psd(tmp_path):
    sink, path = _sink(tmp_path)
    sink.log_flight(FlightState("run", 0, T0, 120.0, 120.0, 1.225, 0.35, 0.0))
    f = np.linspace(0.0, 64.0, 129)
    psd = np.column_stack([10.0 ** np.sin(f / 10), 1e-3 * (1 + f)])
    sink.log_spectrum(T0 + 10**9, f, psd, ("a", "b"))
    sink.close()
    rec = Recording(path)
    row = rec.rows["/spectrum/psd"][0]
    assert (row["time"], row["airspeed"]) == (10**9, 120)  # stamped at the latest EAS too
    strips = [np.array(s) for s in row["LineStrips2D:strips"]]
    assert [s.shape for s in strips] == [(129, 2), (129, 2)]
    for s, p in zip(strips, psd.T):
        # x proportional to frequency (positions are float32: ~7 digits, hence 1e-6)
        np.testing.assert_allclose(s[:, 0] / s[-1, 0], f / f[-1], rtol=1e-6, atol=1e-6)
    # y (down = negative) linear in log10(PSD); float32 differences of O(100) positions: 1e-4
    slope = (strips[0][:, 1] - strips[0][0, 1])[1:] / (np.log10(psd[1:, 0]) - np.log10(psd[0, 0]))
    ok = np.abs(np.log10(psd[1:, 0] / psd[0, 0])) > 0.1  # avoid dividing by near-zero differences
    np.testing.assert_allclose(slope[ok], slope[ok][0], rtol=1e-4)
    assert slope[ok][0] < 0  # larger PSD is drawn higher (rerun's 2-D y axis points down)


def test_spectrum_rejects_bad_shapes(tmp_path):
    sink, _ = _sink(tmp_path)
    with pytest.raises(DataError, match=r"must be \(n_f,\) and \(n_f, 2\)"):
        sink.log_spectrum(T0, np.arange(10.0), np.ones((10, 3)), ("a", "b"))
    with pytest.raises(DataError, match="ascending"):
        sink.log_spectrum(T0, np.arange(10.0)[::-1], np.ones((10, 1)), ("a",))
    with pytest.raises(DataError, match=">= 0"):
        sink.log_spectrum(T0, np.arange(10.0), -np.ones((10, 1)), ("a",))
    sink.close()


def test_stabilisation_points_and_stability_colours(tmp_path):
    sink, path = _sink(tmp_path)
    sink.log_predictions(_loci())
    sink.log_flight(FlightState("run", 0, T0, 100.0, 100.0, 1.225, 0.3, 0.0))
    orders = np.array([10, 10, 20, 20, 30, 40])
    freqs = np.array([2.8, 6.9, 2.81, 12.0, 2.79, 7.01])
    stable = np.array([False, False, True, False, True, True])
    sink.log_stabilisation(T0 + 10**9, orders, freqs, stable)
    sink.close()
    rec = Recording(path)
    row = rec.rows["/stabilisation/poles"][0]
    xy = np.array(row["Points2D:positions"])
    assert xy.shape == (6, 2)
    # linear axes from 0: position ratios equal value ratios (float32 positions: 1e-6)
    np.testing.assert_allclose(xy[:, 0] / xy[0, 0], freqs / freqs[0], rtol=1e-6)
    np.testing.assert_allclose(xy[:, 1] / xy[0, 1], orders / orders[0], rtol=1e-6)
    colors = row["Points2D:colors"]
    assert len({colors[i] for i in np.flatnonzero(stable)}) == 1
    assert colors[0] != colors[2]  # unstable and stable drawn differently
    # predicted frequencies at the latest EAS (100 m/s = speed 200): mode 1 2.8 Hz, mode 2 7.1 Hz
    labels = rec.rows["/stabilisation/predicted/labels"][0]
    assert labels["Points2D:labels"] == ["1", "2"]
    px = np.array(labels["Points2D:positions"])[:, 0]
    np.testing.assert_allclose(px / xy[0, 0], np.array([2.8, 7.1]) / 2.8, rtol=1e-6)


def test_stabilisation_rejects_mismatched_lengths(tmp_path):
    sink, _ = _sink(tmp_path)
    with pytest.raises(DataError, match="one non-zero length"):
        sink.log_stabilisation(T0, np.array([2, 4]), np.array([1.0]), np.array([True, False]))
    sink.close()


# ---------------------------------------------------------------------------------------------
# alarms and health


def test_alarm_text_level_and_mode_state(tmp_path):
    sink, path = _sink(tmp_path)
    sink.log_alarm(
        AlarmMsg(
            "mon",
            0,
            T0 + 3 * 10**9,
            "caution",
            "trend",
            2,
            287.6,
            "trend reaches 1.5 %",
            quality=("gap",),
        )
    )
    sink.log_alarm(
        AlarmMsg("mon", 1, T0 + 4 * 10**9, "warning", "zw_margin", None, 301.0, "F -> 0")
    )
    sink.clear_alarm(T0 + 5 * 10**9, 2, eas_m_s=250.0)
    sink.close()
    rec = Recording(path)
    texts = rec.column("/alarms/log", "TextLog:text")
    assert texts[0] == ["mode 2, trend at 287.6 m/s EAS: trend reaches 1.5 % [quality: gap]"]
    assert texts[1] == ["all modes, zw_margin at 301.0 m/s EAS: F -> 0"]
    assert rec.column("/alarms/log", "TextLog:level") == [["CAUTION"], ["WARNING"]]
    assert rec.column("/alarms/log", "airspeed") == [288, 301]
    lane = rec.rows["/alarms/state/mode2"]
    assert [(r["StateChange:state"], r["time"], r["airspeed"]) for r in lane] == [
        (["caution"], 3 * 10**9, 288),
        (["ok"], 5 * 10**9, 250),
    ]
    assert rec.column("/alarms/state/all", "StateChange:state") == [["warning"]]
    assert rec.static["/alarms/state/mode2"]["StateConfiguration:values"] == [
        "ok",
        "advisory",
        "caution",
        "warning",
    ]


def test_status_counters_and_summary(tmp_path):
    sink, path = _sink(tmp_path)
    sink.log_status(T0 + 10**9, {"blocks": 10, "gaps": 0, "drops": 1, "malformed": 3})
    sink.log_status(T0 + 2 * 10**9, {"blocks": 20, "gaps": 2, "drops": 1, "malformed": 3})
    with pytest.raises(DataError, match=r"status counter 'gaps' = 'many' must be a finite number"):
        sink.log_status(T0, {"gaps": "many"})
    with pytest.raises(DataError, match="'drops' = nan"):
        sink.log_status(T0, {"drops": float("nan")})
    sink.close()
    rec = Recording(path)
    np.testing.assert_array_equal(rec.scalars("/status/blocks").ravel(), [10, 20])
    np.testing.assert_array_equal(rec.scalars("/status/gaps").ravel(), [0, 2])
    assert rec.column("/status/blocks", "time") == [10**9, 2 * 10**9]
    (summary,) = rec.column("/status/summary", "TextDocument:text")[-1]
    assert "| gaps | 2 |" in summary and "| blocks | 20 |" in summary


# ---------------------------------------------------------------------------------------------
# flutterwatch predict --rrd


def test_save_loci_rrd_keeps_model_units(tmp_path):
    path = tmp_path / "loci.rrd"
    loci = _loci()
    save_loci_rrd(str(path), loci)
    rec = Recording(path)
    assert rec.n_blueprints == 1
    assert rec.column("/predicted/damping_pct/mode1", "airspeed") == list(loci.speeds.astype(int))
    np.testing.assert_allclose(
        rec.scalars("/predicted/damping_pct/mode1").ravel(),
        100 * loci.modes[0].damping_ratio,
        rtol=1e-15,
    )


# ---------------------------------------------------------------------------------------------
# flutterwatch screenshot: argument checks only (taking a picture starts a viewer: not in tests)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"size": "wide"}, "size = 'wide' must be WIDTHxHEIGHT"),
        ({"size": "100x900"}, "each >= 200"),
        ({"scale": 2.0}, r"scale = 2.0 must be in \(0, 1\]"),
    ],
)
def test_screenshot_rejects_bad_arguments_before_starting_a_viewer(tmp_path, kwargs, match):
    from flutterwatch.commands.screenshot import screenshot

    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")
    with pytest.raises(ConfigError, match=match):
        screenshot(str(rrd), str(tmp_path / "out.png"), **kwargs)
    with pytest.raises(ConfigError, match="no such recording"):
        screenshot(str(tmp_path / "missing.rrd"), str(tmp_path / "out.png"))


def test_exciter_inputs_go_to_their_own_entity_in_the_signals_tab(tmp_path):
    """Issue 19: a block's exciter inputs, one row per sample at the accelerations' times."""
    from dataclasses import replace as _replace

    sink, path = _sink(tmp_path)
    b = _block(0, T0)
    u = np.linspace(-1.0, 1.0, 64, dtype=np.float32)[:, None]
    b = _replace(
        b,
        input_channels=("p.force",),
        input_units=("N",),
        input_points=("p",),
        input_kinds=("force",),
        inputs=u,
    )
    sink.log_accel(b)
    sink.log_accel(_block(1, T0 + 125_000_000))  # a block without inputs: nothing there
    sink.close()
    rec = Recording(path)
    assert len(rec.rows["/inputs"]) == 64
    np.testing.assert_array_equal(rec.scalars("/inputs"), u.astype(float))
    np.testing.assert_array_equal(np.array(rec.column("/inputs", "time")), b.times_ns() - T0)
    assert rec.static["/inputs"]["SeriesLines:names"] == ["p.force [N] at p"]
