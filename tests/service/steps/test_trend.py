"""Damping-trend alarm on sequences with a known zero-damping speed, and the weighted fit."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flutterwatch.predictor.errors import ConfigError
from flutterwatch.service.config import QualityConfig, ThresholdConfig, TrendConfig
from flutterwatch.service.errors import DataError
from flutterwatch.service.steps.alarms import ModePoint, check_trend, weighted_polyfit
from flutterwatch.service.steps.segment import dynamic_pressure_pa

ZETA0, VF = 0.04, 200.0  # zeta(V) = zeta0 (1 - (V / Vf)^2): zero damping at exactly 200 m/s
SPEEDS = np.arange(100.0, 200.0, 10.0)  # planned test points 100, 110, ..., 190 m/s EAS


def zeta_true(v):
    return ZETA0 * (1.0 - (np.asarray(v) / VF) ** 2)


def series(speeds, zetas, sigma, mode=1):
    return [
        ModePoint(
            mode=mode,
            airspeed_eas_m_s=float(v),
            dynamic_pressure_pa=dynamic_pressure_pa(v),
            time_ns=i * 10**9,
            frequency_hz=5.0,
            frequency_hz_std=0.01,
            damping_ratio=float(z),
            damping_ratio_std=float(s),
        )
        for i, (v, z, s) in enumerate(zip(speeds, zetas, np.broadcast_to(sigma, len(speeds))))
    ]


def first_alarm(zetas, sigma, cfg=None, level="warning"):
    """Index of the first test point after which the trend alarm of ``level`` (or worse) fires."""
    cfg = TrendConfig() if cfg is None else cfg
    for k in range(1, len(SPEEDS)):
        pts = series(SPEEDS[: k + 1], zetas[: k + 1], sigma)
        a = check_trend(pts, SPEEDS[k] + 10.0, cfg, ThresholdConfig(), QualityConfig())
        if (
            a is not None
            and a.alarm is not None
            and (level == "caution" or a.alarm.level == "warning")
        ):
            return k, a
    return None, None


def test_weighted_fit_recovers_an_exact_polynomial_and_textbook_covariance():
    x = np.array([1.0, 2.0, 4.0, 7.0, 8.0])
    y = 0.3 - 0.05 * x + 0.002 * x**2
    fit = weighted_polyfit(x, y, np.full(5, 0.01), 2)
    np.testing.assert_allclose(fit.coefficients, [0.3, -0.05, 0.002], rtol=1e-10, atol=1e-14)
    # linear fit, equal sigma: var(slope) = sigma^2 / sum (x - mean)^2 [Press et al. Eq. 15.2.9]
    lin = weighted_polyfit(x, 1.0 + 2.0 * x, np.full(5, 0.1), 1, scale_by_chi2=False)
    sxx = np.sum((x - x.mean()) ** 2)
    assert lin.covariance[1, 1] == pytest.approx(0.01 / sxx, rel=1e-12)
    _m, s = lin.predict(x.mean())
    assert float(s) == pytest.approx(0.1 / np.sqrt(5), rel=1e-12)  # sigma / sqrt(n) at the mean
    assert lin.first_crossing(-1.0, 0.0) is None  # 1 + 2x never falls to -1 beyond x = 0
    assert lin.first_crossing(-1.0, -5.0) == -5.0  # already below at x_from
    down = weighted_polyfit(x, 11.0 - 2.0 * x, np.full(5, 0.1), 1)
    assert down.first_crossing(0.0, 0.0) == pytest.approx(5.5, rel=1e-12)  # 11 - 2x = 0
    assert down.crossing_std(5.5) == pytest.approx(float(down.predict(5.5)[1]) / 2.0, rel=1e-12)
    with pytest.raises(DataError, match="sigma must be finite and > 0"):
        weighted_polyfit(x, y, np.zeros(5), 1)
    with pytest.raises(DataError, match="distinct x"):
        weighted_polyfit([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], [1.0, 1.0, 1.0], 2)


QUAD = TrendConfig(fit="quadratic")


@pytest.mark.parametrize("cfg, sigma", [(QUAD, 0.002), (TrendConfig(), 1e-5)])
def test_trend_warning_fires_exactly_when_next_point_times_1_15_passes_vf(cfg, sigma):
    zetas = zeta_true(SPEEDS)  # exact values with a reported sigma
    k, a = first_alarm(zetas, sigma, cfg)
    # check speed 1.15 (V_k + 10) >= 200  <=>  V_k >= 163.9: the 170 m/s point (k = 7);
    # at 160 m/s the check speed is 195.5 < 200. The quadratic fit is exact on exact data (and
    # "auto" keeps the quadratic: with sigma 1e-5 the true curvature is > 2 sigma(c2) from 4
    # points on).
    assert k == 7 and SPEEDS[k] == 170.0
    ev = a.evidence
    assert ev["fit"] == "quadratic"
    assert ev["zero_crossing_eas_m_s"] == pytest.approx(VF, rel=1e-9)
    np.testing.assert_allclose(ev["coefficients"], [ZETA0, 0.0, -ZETA0 / VF**2], atol=1e-12)
    assert ev["check_eas_m_s"] == pytest.approx(1.15 * 180.0)
    # the zero-crossing's delta-method sigma, sigma_zeta(Vf) / |dzeta/dV(Vf)| with
    # dzeta/dV = -2 zeta0 / Vf, from the textbook covariance (A^T W A)^-1 in raw powers of V
    # (exact data: chi2 = 0, no inflation)
    v = SPEEDS[: k + 1]
    a_mat = np.stack([v**0, v, v**2], axis=1) / sigma
    x = np.array([1.0, VF, VF**2])
    sd = np.sqrt(x @ np.linalg.inv(a_mat.T @ a_mat) @ x)
    assert ev["zero_crossing_eas_std_m_s"] == pytest.approx(sd / (2 * ZETA0 / VF), rel=1e-6)
    assert a.alarm.mode == 1 and a.alarm.kind == "trend"
    assert a.alarm.airspeed_eas_m_s == 170.0
    json.dumps(a.evidence)  # published on zenoh / logged to MCAP as JSON


def test_trend_caution_fires_when_threshold_is_within_the_check_speed():
    zetas = zeta_true(SPEEDS)
    # zeta = 0.015 at V = 200 sqrt(1 - 0.015/0.04) = 158.1 m/s: with the exact quadratic the check
    # speed first passes it at the 130 m/s point (1.15 x 140 = 161; at 120 m/s, 149.5). sigma is
    # small (1e-4) so the confidence band does not reach 0 earlier.
    k, a = first_alarm(zetas, 1e-4, QUAD, level="caution")
    assert SPEEDS[k] == 130.0 and a.alarm.level == "caution"
    assert a.evidence["threshold_crossing_eas_m_s"] == pytest.approx(
        200 * np.sqrt(1 - 0.375), rel=1e-9
    )


def test_noisy_sequence_warns_near_the_exact_point():
    # seeded Gaussian noise of the reported sigma (0.001), default configuration ("auto" with the
    # 2-sigma curvature test). Measured over 1000 other seeds: 10.6 % warn early (at <= 150 m/s),
    # 99.5 % by the 180 m/s point, none before the 130 m/s point. Bounds below leave >= 4 binomial
    # sigma at n = 200.
    rng = np.random.default_rng(42)
    ks = []
    for _ in range(200):
        zetas = zeta_true(SPEEDS) + 0.001 * rng.standard_normal(SPEEDS.size)
        k, _a = first_alarm(zetas, 0.001)
        ks.append(k if k is not None else 99)
    ks = np.array(ks)
    assert np.all(ks >= 3)
    assert np.mean(ks <= 5) < 0.2
    assert np.mean(ks <= 8) > 0.97  # warned at the latest one test point before Vf


def test_no_alarm_on_a_flat_well_damped_sequence():
    flat = np.full(SPEEDS.size, 0.05)
    assert first_alarm(flat, 0.002, level="caution") == (None, None)  # exact: nothing at all
    rng = np.random.default_rng(7)
    n_caution = n_warning = 0
    for _ in range(200):
        zetas = 0.05 + 0.001 * rng.standard_normal(SPEEDS.size)
        k, a = first_alarm(zetas, 0.001, level="caution")
        n_caution += k is not None
        n_warning += k is not None and a.alarm.level == "warning"
    # zeta = 0.05 is 50 sigma above 0: measured over 1000 other seeds, 0.1 % of sequences give a
    # caution (a spuriously significant curvature) and none a warning; expect 0.2 of 200
    assert n_warning == 0
    assert n_caution <= 2


def test_linear_only_and_too_few_points():
    zetas = zeta_true(SPEEDS)
    # two points are below the default min_points (3): not evaluated
    assert (
        check_trend(
            series(SPEEDS[:2], zetas[:2], 0.002),
            120.0,
            TrendConfig(),
            ThresholdConfig(),
            QualityConfig(),
        )
        is None
    )
    # forced linear: the secant of a concave curve overestimates damping beyond the data, so
    # the warning comes no earlier than the exact (quadratic) one
    k, a = first_alarm(zetas, 0.002, TrendConfig(fit="linear"))
    assert k is None or k >= 7
    if a is not None:
        assert a.evidence["fit"] == "linear"


def test_quality_flags_on_few_points_and_large_sigma():
    zetas = np.array([0.01, 0.006, 0.002])
    a = check_trend(
        series([150.0, 160.0, 170.0], zetas, 0.02),
        180.0,
        TrendConfig(),
        ThresholdConfig(),
        QualityConfig(),
    )
    assert a is not None and a.alarm is not None
    assert "few_points" in a.alarm.quality and "large_sigma" in a.alarm.quality


def test_a_line_through_a_damping_hump_follows_its_fall():
    # zeta(V) = 0.031 sin(pi V / 200): rises to 3.1 % at 100 m/s, falls to 0 at 200 m/s (a hump,
    # as the BAH wing's flutter mode 2: 2.5, 3.0, 3.1, 2.7, 1.9 % at 500-940 ft/s). Exact values
    # at 0.43-0.81 Vf with sigma 0.4 % (a 90 s test point's): the curvature is not significant
    # (linear), and the truth at the check speed 1.15 x 162 = 186.3 m/s is 0.66 %, below the
    # 1.5 % minimum. A line through all five points (the former fit) gives 1.57 % there, no alarm;
    # the line through the latest four gives 1.27 %: a caution.
    v = np.array([86.0, 106.0, 124.0, 144.0, 162.0])
    zetas = 0.031 * np.sin(np.pi * v / 200.0)
    a = check_trend(
        series(v, zetas, 0.004), None, TrendConfig(), ThresholdConfig(), QualityConfig()
    )
    assert a is not None and a.alarm is not None and a.alarm.level == "caution"
    ev = a.evidence
    assert ev["fit"] == "linear" and ev["n_points"] == 4
    assert ev["airspeeds_eas_m_s"] == [106.0, 124.0, 144.0, 162.0]
    # the line through the latest four exact points (equal sigma: unweighted), at 186.3 m/s
    slope, icpt = np.polyfit(v[1:], zetas[1:], 1)
    assert ev["damping_at_check"] == pytest.approx(icpt + slope * 1.15 * 162.0, rel=1e-9)
    assert ev["damping_at_check"] == pytest.approx(0.0127, abs=5e-5)
    assert "over 4 test points" in a.alarm.message
    # the whole window's line (linear_points = 0) extrapolates the hump flat: no alarm
    flat = check_trend(
        series(v, zetas, 0.004),
        None,
        TrendConfig(linear_points=0),
        ThresholdConfig(),
        QualityConfig(),
    )
    assert flat is not None and flat.alarm is None
    assert flat.evidence["damping_at_check"] == pytest.approx(0.0157, abs=5e-5)


def test_the_latest_airspeeds_keep_their_repeats():
    # a repeated test point (same EAS twice) counts as one airspeed: a line through the latest
    # three airspeeds takes both repeats
    v = [100.0, 120.0, 140.0, 140.0, 160.0]
    a = check_trend(
        series(v, [0.03, 0.03, 0.025, 0.026, 0.02], 0.002),
        None,
        TrendConfig(linear_points=3),
        ThresholdConfig(),
        QualityConfig(),
    )
    assert a is not None and a.evidence["airspeeds_eas_m_s"] == [120.0, 140.0, 140.0, 160.0]
    with pytest.raises(ConfigError, match="linear_points must be 0"):
        TrendConfig(linear_points=1)
