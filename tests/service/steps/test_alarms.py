"""Threshold and deviation alarms, the de-duplicating latch, and the monitor end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.service.config import AlarmConfig, DeviationConfig, QualityConfig, ThresholdConfig
from flutterwatch.service.errors import DataError
from flutterwatch.service.steps.alarms import (
    Alarm,
    AlarmLatch,
    AlarmMonitor,
    Assessment,
    Condition,
    ModePoint,
    PredictedLocus,
    check_deviation,
    check_threshold,
    mode_points,
)
from flutterwatch.service.steps.segment import dynamic_pressure_pa

Q = QualityConfig()


def point(zeta, sigma, mode=1, v=150.0, f=5.0, mac=0.95):
    return ModePoint(
        mode=mode,
        airspeed_eas_m_s=v,
        dynamic_pressure_pa=dynamic_pressure_pa(v),
        time_ns=7,
        frequency_hz=f,
        frequency_hz_std=0.01,
        damping_ratio=zeta,
        damping_ratio_std=sigma,
        mac=mac,
    )


def estimate(f, zeta, sz, mode, mac=0.95, quality=()):
    return ModalEstimate(
        frequency_hz=f,
        frequency_hz_std=0.01,
        damping_ratio=zeta,
        damping_ratio_std=sz,
        shape=np.ones(2) / np.sqrt(2),
        channels=("a", "b"),
        predicted_mode=mode,
        mac=mac,
        quality=quality,
    )


# --------------------------------------------------------------------------- threshold
@pytest.mark.parametrize(
    "zeta, sigma, level",
    [
        (0.020, 0.002, None),  # above the minimum
        (0.0151, 0.010, None),  # just above: sigma does not matter
        (0.0149, 0.002, "caution"),  # below, but 0.0149 + 2 x 0.002 = 0.0189 >= 0.015
        (0.0100, 0.0024, "warning"),  # 0.0100 + 2 x 0.0024 = 0.0148 < 0.015: warning
        (0.0100, 0.0026, "caution"),  # 0.0100 + 2 x 0.0026 = 0.0152 >= 0.015: caution
        (0.0050, 0.002, "warning"),  # 0.009 < 0.015: confidently below
        (-0.004, 0.002, "warning"),  # negative damping
    ],
)
def test_threshold_levels(zeta, sigma, level):
    a = check_threshold(point(zeta, sigma), ThresholdConfig(), Q)
    assert (a.alarm.level if a.alarm else None) == level
    assert a.evidence["damping_ratio_min"] == 0.015


def test_threshold_on_unmatched_mode_is_flagged():
    p = ModePoint(None, 150.0, 13781.25, 7, 9.3, 0.02, 0.005, 0.001)
    a = check_threshold(p, ThresholdConfig(), Q)
    assert a.alarm is not None and a.alarm.mode is None
    assert "unmatched_mode" in a.alarm.quality and "9.30 Hz" in a.alarm.message


def test_alarm_evidence_is_json_serialisable_and_alarm_hashable():
    a = check_threshold(point(0.005, 0.002), ThresholdConfig(), Q).alarm
    assert a is not None
    json.dumps(a.evidence)
    assert hash(a) == hash(a)  # evidence (a dict) is excluded from the hash
    assert a.key == ("threshold", 1)


# --------------------------------------------------------------------------- deviation
LOCUS = PredictedLocus.from_arrays(1, [100.0, 200.0], [30.0, 34.0], [0.04, 0.02])


def test_deviation_fires_only_beyond_k_sigma():
    # predicted at 150 m/s: zeta 0.03 (linear interpolation), frequency 32 rad/s
    cfg = DeviationConfig()  # k = 3
    sigma = 0.002
    for n_sigma, fires in [(2.9, False), (-2.9, False), (3.1, True), (-3.1, True)]:
        a = check_deviation(point(0.03 + n_sigma * sigma, sigma), LOCUS, cfg, Q)
        assert a is not None
        assert (a.alarm is not None) == fires, n_sigma
        assert a.evidence["n_sigma"] == pytest.approx(abs(n_sigma), rel=1e-9)
        assert a.evidence["direction"] == ("below" if n_sigma < 0 else "above")
        assert a.evidence["predicted_damping_ratio"] == pytest.approx(0.03, rel=1e-12)
        assert a.evidence["predicted_frequency_hz"] == pytest.approx(32.0 / (2 * np.pi))


def test_deviation_combines_model_sigma():
    # measured 4 sigma_m below; with sigma_model = sigma_m the combined sigma is sqrt(2) sigma_m,
    # i.e. 2.83 combined sigma < 3: no alarm
    a = check_deviation(
        point(0.03 - 4 * 0.002, 0.002), LOCUS, DeviationConfig(model_damping_sigma=0.002), Q
    )
    assert a is not None and a.alarm is None
    assert a.evidence["n_sigma"] == pytest.approx(4 / np.sqrt(2), rel=1e-12)


def test_deviation_not_evaluated_outside_the_locus_or_unmatched():
    assert check_deviation(point(0.03, 0.002, v=250.0), LOCUS, DeviationConfig(), Q) is None
    assert check_deviation(point(0.03, 0.002, mode=None), LOCUS, DeviationConfig(), Q) is None
    assert check_deviation(point(0.03, 0.002), None, DeviationConfig(), Q) is None


def test_locus_validation():
    with pytest.raises(DataError, match="strictly increasing"):
        PredictedLocus.from_arrays(1, [100.0, 90.0], [1.0, 1.0], [0.1, 0.1])
    with pytest.raises(DataError, match="one length"):
        PredictedLocus.from_arrays(1, [100.0, 110.0], [1.0], [0.1, 0.1])
    lo = PredictedLocus.from_arrays(2, [100.0, np.nan, 120.0], [1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
    assert lo.airspeed_eas_m_s.tolist() == [100.0, 120.0]  # the NaN speed is dropped


# --------------------------------------------------------------------------- mode points
def test_mode_points_keep_the_best_match_per_mode():
    cond = Condition(150.0, dynamic_pressure_pa(150.0), 42)
    pts = mode_points(
        cond,
        [
            estimate(5.0, 0.03, 0.002, 1, mac=0.7),
            estimate(5.1, 0.02, 0.002, 1, mac=0.9),
            estimate(9.0, 0.03, 0.0, 2),  # sigma missing -> floored, flagged
            estimate(12.0, 0.03, 0.002, None, mac=None),
            estimate(float("nan"), 0.03, 0.002, 3),
        ],
    )
    assert [p.mode for p in pts] == [1, 2, None]
    assert pts[0].mac == 0.9 and pts[0].frequency_hz == 5.1
    assert pts[1].damping_ratio_std == 1e-4 and "sigma_missing" in pts[1].quality
    assert all(p.time_ns == 42 and p.airspeed_eas_m_s == 150.0 for p in pts)


# --------------------------------------------------------------------------- latch
def _assess(kind, mode, level):
    alarm = None if level is None else Alarm(level, kind, mode, 100.0, 0, "m")
    return Assessment(kind, mode, alarm)


def test_latch_raises_once_escalates_and_clears():
    latch = AlarmLatch(clear_after=2)
    up = latch.update([_assess("threshold", 1, "caution")])
    assert [a.level for a in up.raised] == ["caution"]
    assert latch.update([_assess("threshold", 1, "caution")]).raised == ()  # de-duplicated
    up = latch.update([_assess("threshold", 1, "warning")])
    assert [a.level for a in up.raised] == ["warning"]  # escalation is raised again
    assert latch.update([_assess("threshold", 1, "caution")]).raised == ()  # no de-escalation
    assert latch.active[0].level == "warning"
    assert latch.update([_assess("threshold", 1, None)]).cleared == ()  # 1 of 2 quiet
    latch.update([_assess("trend", 1, "caution")])  # another key does not disturb it
    up = latch.update([_assess("threshold", 1, None)])
    assert [a.kind for a in up.cleared] == ["threshold"]
    assert [a.kind for a in latch.active] == ["trend"]
    # raised again after clearing
    assert len(latch.update([_assess("threshold", 1, "caution")]).raised) == 1
    assert latch.clear("threshold", 1) is not None and latch.clear("threshold", 1) is None


def test_latch_keeps_state_for_keys_not_assessed():
    latch = AlarmLatch()
    latch.update([_assess("deviation", 2, "caution")])
    assert latch.update([_assess("deviation", 1, None)]).cleared == ()
    assert [a.mode for a in latch.active] == [2]


# --------------------------------------------------------------------------- monitor
def _fly(mon, zeta_of_v, sigma=1e-5):
    raised = []
    for i, v in enumerate(np.arange(100.0, 180.0, 10.0)):
        cond = Condition(v, dynamic_pressure_pa(v), i)
        up = mon.add_test_point(
            cond, [estimate(5.0, zeta_of_v(v), sigma, 1)], next_eas_m_s=v + 10.0
        )
        raised += [(v, a.kind, a.level) for a in up.raised]
    return raised


def _truth(v):
    return 0.04 * (1 - (v / 200.0) ** 2)


V_LOCUS = np.linspace(50.0, 250.0, 201)  # 1 m/s spacing: interpolation error <= 1.25e-7 << 3e-5
LOCI = {1: PredictedLocus.from_arrays(1, V_LOCUS, np.full(V_LOCUS.size, 31.0), _truth(V_LOCUS))}


def test_monitor_end_to_end_trend_and_threshold():
    """A mode losing damping toward 200 m/s, as predicted."""
    mon = AlarmMonitor(AlarmConfig(), loci=LOCI)
    raised = _fly(mon, _truth)
    first = {}
    for v, k, lv in raised:
        first.setdefault((k, lv), v)
    assert first[("trend", "warning")] == 170.0  # 1.15 x 180 = 207 >= 200 (see test_trend)
    assert first[("threshold", "warning")] == 160.0  # zeta(160) = 0.0144 < 0.015; (150) = 0.0175
    assert not any(k == "deviation" for _, k, _ in raised)  # the aircraft is the model here
    # each (kind, mode, level) raised at most once
    assert len(raised) == len(set(raised))
    assert {a.kind for a in mon.latch.active} == {"trend", "threshold"}


def test_monitor_deviation_when_truth_differs_from_prediction():
    # the aircraft has 20 % less damping than predicted; sigma 5e-4: at 100 m/s the difference
    # 0.2 x 0.03 = 0.006 is 12 sigma
    mon = AlarmMonitor(AlarmConfig(), loci=LOCI)
    raised = _fly(mon, lambda v: 0.8 * _truth(v), sigma=5e-4)
    dev = [(v, lv) for v, k, lv in raised if k == "deviation"]
    assert dev == [(100.0, "caution")]  # raised once, at the first test point, then latched
    assert mon.latch.active and any(a.kind == "deviation" for a in mon.latch.active)


def test_monitor_window_assesses_threshold_only():
    mon = AlarmMonitor()
    up = mon.add_window(
        Condition(150.0, dynamic_pressure_pa(150.0), 1), [estimate(5.0, 0.005, 0.001, 1)]
    )
    assert [a.kind for a in up.assessments] == ["threshold"]
    assert up.raised[0].level == "warning"
    assert mon.history == ()


def test_unmatched_modes_latch_each_on_their_own():
    # two unmatched modes (5 Hz and 9 Hz) below the threshold at TP1; at TP2 the 5 Hz mode is
    # damped again (and has drifted 3 %) while the 9 Hz mode is still low: only the 5 Hz alarm
    # clears, the 9 Hz one stays active; the 9 Hz mode was raised on its own at TP1
    mon = AlarmMonitor()
    c = [Condition(v, dynamic_pressure_pa(v), i) for i, v in enumerate((150.0, 160.0, 170.0))]
    up1 = mon.add_test_point(
        c[0], [estimate(5.0, 0.005, 0.001, None), estimate(9.0, 0.006, 0.001, None)]
    )
    assert sorted(a.unmatched_hz for a in up1.raised) == [5.0, 9.0]
    assert len({a.key for a in up1.raised}) == 2
    up2 = mon.add_test_point(
        c[1], [estimate(5.15, 0.03, 0.001, None), estimate(9.1, 0.006, 0.001, None)]
    )
    assert up2.raised == () and [a.unmatched_hz for a in up2.cleared] == [5.0]
    assert [a.unmatched_hz for a in mon.latch.active] == [9.0]
    # a third unmatched mode far from both is yet another key
    up3 = mon.add_test_point(c[2], [estimate(14.0, 0.004, 0.001, None)])
    assert [a.unmatched_hz for a in up3.raised] == [14.0]
    assert sorted(a.unmatched_hz for a in mon.latch.active) == [9.0, 14.0]
