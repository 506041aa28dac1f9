"""Zimmerman-Weissenburger flutter margin against an exact binary (pitch-plunge) flutter model.

The model: M x'' + D x' + (K + q C) x = 0 with constant mass M and damping D, and aerodynamic
stiffness q C (lift ~ q alpha acting at an aerodynamic centre ahead of the elastic axis). Its
characteristic polynomial det(M s^2 + D s + K + q C) has A_3 constant, A_2 and A_1 linear and A_0
quadratic in q, so F(q) = A_2 A_1/A_3 - (A_1/A_3)^2 - A_0 is exactly quadratic in q, and its root
is exactly the q at which a root pair crosses the imaginary axis.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy.optimize import brentq

from flutterwatch.predictor.poles import modal_parameters
from flutterwatch.service.config import FlutterMarginConfig, QualityConfig
from flutterwatch.service.steps.alarms import (
    ModePoint,
    check_flutter_margin,
    choose_pair,
    flutter_margin,
    flutter_margin_of_modes,
    flutter_margin_routh,
    flutter_margin_std,
    pole_parameters,
)
from flutterwatch.service.steps.segment import RHO0_KG_M3, eas_from_dynamic_pressure

M = np.array([[1.0, 0.1], [0.1, 0.25]])
D = np.array([[0.4, 0.0], [0.0, 0.25]])  # ~2 % structural damping in each mode
K = np.diag([100.0, 156.25])  # plunge 10 rad/s, pitch 25 rad/s uncoupled
C = np.array([[0.0, 0.02], [0.0, -0.002]])  # aerodynamic stiffness per Pa


def charpoly(q: float) -> np.ndarray:
    """Monic characteristic polynomial, ascending coefficients [A0, A1, A2, A3, 1]."""
    kq = K + q * C

    def entry(i: int, j: int) -> np.ndarray:
        return np.array([kq[i, j], D[i, j], M[i, j]])

    p = P.polysub(P.polymul(entry(0, 0), entry(1, 1)), P.polymul(entry(0, 1), entry(1, 0)))
    return p / p[-1]


def mode_pair(q: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """((omega, beta) of the lower mode, (omega, beta) of the upper) from the exact roots."""
    r = P.polyroots(charpoly(q))
    up = sorted((x for x in r if x.imag > 0), key=lambda x: x.imag)
    return (up[0].imag, -up[0].real), (up[1].imag, -up[1].real)


def exact_flutter_q() -> float:
    return brentq(lambda q: max(P.polyroots(charpoly(q)).real), 12000.0, 30000.0, xtol=1e-10)


def test_formula_equals_routh_hurwitz_and_orlando_for_random_poles():
    rng = np.random.default_rng(0)
    b1, b2 = rng.uniform(-0.5, 3.0, (2, 200))
    w1, w2 = rng.uniform(1.0, 60.0, (2, 200))
    keep = np.abs(b1 + b2) > 1e-3
    b1, b2, w1, w2 = b1[keep], b2[keep], w1[keep], w2[keep]
    p1, p2 = b1**2 + w1**2, b2**2 + w2**2
    a3, a2 = 2 * (b1 + b2), p1 + p2 + 4 * b1 * b2
    a1, a0 = 2 * (b1 * p2 + b2 * p1), p1 * p2
    f = flutter_margin(w1, b1, w2, b2)
    # Routh-Hurwitz Delta_3 / A_3^2 and Orlando's product form: algebraically identical, so
    # equal to rounding (values up to ~1e7 with cancellation: 1e-9 relative)
    np.testing.assert_allclose(f, flutter_margin_routh(a3, a2, a1, a0), rtol=1e-9)
    s = b1 + b2
    orlando = b1 * b2 * (s**2 + (w1 - w2) ** 2) * (s**2 + (w1 + w2) ** 2) / s**2
    np.testing.assert_allclose(f, orlando, rtol=1e-9)
    # sign (Orlando's form): F > 0 <=> beta1 beta2 > 0; with A_3 = 2 (beta1 + beta2) > 0 this is
    # "both modes stable"
    assert np.all((f > 0) == (b1 * b2 > 0))
    stable_sum = (b1 + b2) > 0
    assert np.all((f[stable_sum] > 0) == ((b1 > 0) & (b2 > 0))[stable_sum])


def test_margin_from_roots_matches_polynomial_and_is_quadratic_in_q():
    qs = np.linspace(0.0, 16000.0, 9)
    f_roots, f_poly = [], []
    for q in qs:
        (w1, b1), (w2, b2) = mode_pair(q)
        f_roots.append(float(flutter_margin(w1, b1, w2, b2)))
        a0, a1, a2, a3, _ = charpoly(q)
        f_poly.append(float(flutter_margin_routh(a3, a2, a1, a0)))
    # roots are accurate to ~1e-13 relative; F ~ 1e5 with cancellation: 1e-8 relative
    np.testing.assert_allclose(f_roots, f_poly, rtol=1e-8)
    # exactly quadratic: a quadratic through 3 points predicts the other 6 to rounding
    c = np.polyfit(qs[[0, 4, 8]], np.array(f_poly)[[0, 4, 8]], 2)
    np.testing.assert_allclose(np.polyval(c, qs), f_poly, rtol=1e-9)
    # and its root is the exact flutter dynamic pressure (a pair on the imaginary axis)
    qf = exact_flutter_q()
    roots = np.roots(c)
    q_root = min(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0)
    assert q_root == pytest.approx(qf, rel=1e-8)


def test_pole_parameters_use_the_shared_conversion():
    # a pole -beta + i omega: its damped frequency [Hz] and zeta (flutterwatch.predictor.poles) map back exactly
    pole = -0.7 + 13.0j
    mp = modal_parameters([pole])
    f_hz = mp.frequency_rad_s[0] / (2 * math.pi)
    w, b = pole_parameters(f_hz, mp.damping_ratio[0])
    assert float(w) == pytest.approx(13.0, rel=1e-14)
    assert float(b) == pytest.approx(0.7, rel=1e-13)


def _points(qs, sigma_f_hz=0.0, sigma_zeta=1e-4):
    """ModePoints of both modes at the given q from the exact roots (via frequency [Hz], zeta)."""
    history = []
    for i, q in enumerate(qs):
        tp = []
        for mode, (w, b) in zip((1, 2), mode_pair(q)):
            mp = modal_parameters([-b + 1j * w])
            tp.append(
                ModePoint(
                    mode=mode,
                    airspeed_eas_m_s=eas_from_dynamic_pressure(q),
                    dynamic_pressure_pa=q,
                    time_ns=i * 10**9,
                    frequency_hz=w / (2 * math.pi),
                    frequency_hz_std=sigma_f_hz,
                    damping_ratio=float(mp.damping_ratio[0]),
                    damping_ratio_std=sigma_zeta,
                )
            )
        history.append(tuple(tp))
    return history


def test_extrapolated_flutter_q_is_exact_on_the_binary_model():
    qf = exact_flutter_q()
    qs = [2000.0, 4000.0, 6000.0, 8000.0]
    cfg = FlutterMarginConfig()
    a = check_flutter_margin(_points(qs), None, None, cfg, QualityConfig())
    assert a is not None
    ev = a.evidence
    assert ev["pair"] == [1, 2] and ev["pair_choice"] == "measured_approach"
    assert ev["fit"] == "quadratic"
    # exact data and an exactly quadratic F: the extrapolated q_F is exact to rounding
    assert ev["flutter_dynamic_pressure_pa"] == pytest.approx(qf, rel=1e-7)
    assert ev["flutter_eas_m_s"] == pytest.approx(math.sqrt(2 * qf / RHO0_KG_M3), rel=1e-7)
    # 1.15 x 8000 Pa's EAS is 121.1 m/s, far below V_F = 174 m/s: no alarm yet
    assert a.alarm is None


def test_alarm_fires_when_the_check_speed_passes_the_flutter_speed():
    qf = exact_flutter_q()
    v_f = eas_from_dynamic_pressure(qf)
    qs = [2000.0, 4000.0, 6000.0, 8000.0, 10000.0]
    cfg, qual = FlutterMarginConfig(z=0.0), QualityConfig()
    hist = _points(qs)
    # next planned test point just below / above V_F / 1.15 (the 15 % margin)
    below = check_flutter_margin(hist, (1, 2), v_f / 1.15 - 0.5, cfg, qual)
    above = check_flutter_margin(hist, (1, 2), v_f / 1.15 + 0.5, cfg, qual)
    assert below is not None and below.alarm is None
    assert above is not None and above.alarm is not None
    assert above.alarm.level == "warning" and above.alarm.kind == "flutter_margin"
    assert above.alarm.mode == (1, 2)
    assert above.evidence["pair_choice"] == "configured"
    json.dumps(above.alarm.evidence)  # JSON-serialisable for the sinks


def test_margin_sigma_propagation_matches_monte_carlo():
    (w1, b1), (w2, b2) = mode_pair(8000.0)
    z1, z2 = b1 / math.hypot(w1, b1), b2 / math.hypot(w2, b2)
    p1 = ModePoint(1, 100.0, 8000.0, 0, w1 / (2 * math.pi), 0.01, z1, 0.002)
    p2 = ModePoint(2, 100.0, 8000.0, 0, w2 / (2 * math.pi), 0.02, z2, 0.003)
    sd = flutter_margin_std(p1, p2)
    rng = np.random.default_rng(3)
    n = 20000
    f = np.array(
        [
            flutter_margin_of_modes(
                p1.frequency_hz + 0.01 * rng.standard_normal(),
                z1 + 0.002 * rng.standard_normal(),
                p2.frequency_hz + 0.02 * rng.standard_normal(),
                z2 + 0.003 * rng.standard_normal(),
            )
            for _ in range(n)
        ]
    )
    # small sigmas: first order holds; the Monte-Carlo sd has ~0.5 % sampling error at n = 2e4
    assert float(np.std(f)) == pytest.approx(sd, rel=0.03)


def test_choose_pair_prefers_the_approaching_pair():
    hist = _points([2000.0, 6000.0, 10000.0])
    # add a third mode far away whose frequency separation from mode 2 grows
    extra = []
    for i, tp in enumerate(hist):
        m2 = tp[1]
        extra.append(
            (
                *tp,
                ModePoint(
                    3,
                    m2.airspeed_eas_m_s,
                    m2.dynamic_pressure_pa,
                    m2.time_ns,
                    8.0 + 0.2 * i,
                    0.0,
                    0.03,
                    1e-3,
                ),
            )
        )
    assert choose_pair(extra) == (1, 2)
    # a single test point cannot show an approach
    assert choose_pair(extra[:1]) is None


def test_too_few_points_is_not_evaluated():
    assert (
        check_flutter_margin(
            _points([2000.0]), (1, 2), None, FlutterMarginConfig(), QualityConfig()
        )
        is None
    )


def test_choose_pair_from_predicted_loci():
    from flutterwatch.service.steps.alarms import PredictedLocus

    hist = _points([2000.0, 6000.0])
    hist = [
        (
            *tp,
            ModePoint(
                3,
                tp[0].airspeed_eas_m_s,
                tp[0].dynamic_pressure_pa,
                tp[0].time_ns,
                20.0,
                0.0,
                0.03,
                1e-3,
            ),
        )
        for tp in hist
    ]
    v = np.linspace(40.0, 250.0, 50)
    # predicted: modes 2 and 3 coalesce (frequencies meet at 250 m/s), mode 1 stays apart
    loci = {
        1: PredictedLocus.from_arrays(1, v, np.full(50, 10.0), np.full(50, 0.02)),
        2: PredictedLocus.from_arrays(2, v, np.linspace(60.0, 100.0, 50), np.full(50, 0.02)),
        3: PredictedLocus.from_arrays(3, v, np.linspace(125.0, 101.0, 50), np.full(50, 0.02)),
    }
    assert choose_pair(hist, loci=loci) == (2, 3)
    a = check_flutter_margin(hist, None, None, FlutterMarginConfig(), QualityConfig(), loci)
    assert a is not None and a.evidence["pair"] == [2, 3]
    assert a.evidence["pair_choice"] == "predicted_coalescence"
