"""The minimum damping and a mode the loci predict lightly damped but not approaching instability.

Loci in EAS [m/s]: mode 10 lightly damped and rising (0.4 % at 100 m/s to 0.8 % at 300 m/s, as
the BAH wing's 47.6 Hz mode), mode 2 falling to flutter at 200 m/s (zeta = 0.04 (1 - (V/200)^2)).
The threshold (1.5 %) does not apply to mode 10 while its measured damping is not below the
prediction by more than the deviation's 3 sigma; it does to mode 2 (its prediction falls before
the check speed), to a measurement well below the prediction, without loci, and with
``as_predicted`` off.
"""

from __future__ import annotations

import numpy as np
import pytest

from flutterwatch.service.config import (
    AlarmConfig,
    DeviationConfig,
    FlutterMarginConfig,
    QualityConfig,
    ThresholdConfig,
    config_from_dict,
)
from flutterwatch.service.steps.alarms import (
    AlarmMonitor,
    Condition,
    PredictedLocus,
    check_threshold,
)
from flutterwatch.service.steps.alarms.decision import decide_next_point
from flutterwatch.service.steps.alarms.threshold import not_falling
from flutterwatch.service.steps.segment import dynamic_pressure_pa
from tests.service.steps.test_alarms import estimate, point

V = np.linspace(50.0, 300.0, 251)
LIGHT = PredictedLocus.from_arrays(10, V, np.full(V.size, 300.0), 0.002 + 0.00002 * V)
FLUTTER = PredictedLocus.from_arrays(2, V, np.full(V.size, 20.0), 0.04 * (1 - (V / 200.0) ** 2))
T, D, Q = ThresholdConfig(), DeviationConfig(), QualityConfig()


def test_not_falling_reads_the_locus_between_the_two_speeds():
    assert not_falling(LIGHT, 100.0, 115.0)
    assert not not_falling(FLUTTER, 100.0, 115.0)
    # a hump: rising at 100 m/s, but falling before 160 m/s
    hump = PredictedLocus.from_arrays(3, V, np.full(V.size, 5.0), 0.01 * np.sin(np.pi * V / 250.0))
    assert not_falling(hump, 60.0, 120.0) and not not_falling(hump, 100.0, 160.0)
    assert not not_falling(LIGHT, 290.0, 320.0)  # beyond the locus: no extrapolation


def test_a_lightly_damped_mode_as_predicted_gets_a_note_not_an_alarm():
    p = point(0.0041, 0.0004, mode=10, v=100.0, f=47.6)  # predicted 0.40 %
    a = check_threshold(p, T, Q, LIGHT, 115.0, D)
    assert a.alarm is None
    assert a.evidence["applicable"] is False
    assert "as the loci predict (0.40 % at 100.0 m/s EAS" in a.evidence["reason"]
    # more damped than predicted: the same
    assert (
        check_threshold(point(0.009, 0.0004, mode=10, v=100.0), T, Q, LIGHT, 115.0, D).alarm is None
    )
    # less damped than predicted by more than 3 sigma (0.40 - 0.25 = 0.15 % > 3 x 0.04 %)
    low = check_threshold(point(0.0025, 0.0004, mode=10, v=100.0), T, Q, LIGHT, 115.0, D)
    assert low.alarm is not None and low.alarm.level == "warning"
    # the minimum for every mode without the loci, or with as_predicted off
    assert check_threshold(p, T, Q).alarm.level == "warning"
    off = ThresholdConfig(as_predicted=False)
    assert check_threshold(p, off, Q, LIGHT, 115.0, D).alarm.level == "warning"
    # no sigma: never exempt (nothing to compare with the prediction)
    p0 = point(0.0041, float("nan"), mode=10, v=100.0)
    assert check_threshold(p0, T, Q, LIGHT, 115.0, D).alarm is not None


def test_the_flutter_mode_below_the_minimum_keeps_its_alarm():
    # zeta(162) = 0.0138 < 0.015, measured as predicted: its prediction falls to 0 at 200 m/s
    z = float(FLUTTER.at(162.0)[1])
    a = check_threshold(point(z, 0.0003, mode=2, v=162.0), T, Q, FLUTTER, 1.15 * 172.0, D)
    assert a.alarm is not None and a.alarm.level == "warning"
    assert "applicable" not in a.evidence


def test_monitor_decision_and_trend_on_the_light_mode():
    """Five test points at 100-180 m/s with mode 10 measured on its prediction and mode 2 on
    its own: no alarm on mode 10 (threshold, or the trend's "reaches 1.5 %"), one note said
    with the decision, mode 10 not in the go / no-go; mode 2's trend and threshold as before."""
    loci = {10: LIGHT, 2: FLUTTER}
    # (no flutter margin: these made-up loci would pair mode 2 with mode 10)
    cfg = AlarmConfig(flutter_margin=FlutterMarginConfig(enabled=False))
    mon = AlarmMonitor(cfg, loci=loci)
    raised, notes = [], []
    for i, v in enumerate(np.arange(100.0, 190.0, 20.0)):
        z10, z2 = float(LIGHT.at(v)[1]), float(FLUTTER.at(v)[1])
        cond = Condition(v, dynamic_pressure_pa(v), i)
        ests = [estimate(47.6, z10, 0.0004, 10), estimate(3.2, z2, 0.0003, 2)]
        up = mon.add_test_point(cond, ests, next_eas_m_s=v + 20.0)
        raised += [(v, a.kind, a.mode, a.level) for a in up.raised]
        d = decide_next_point(mon.history[-1], up.assessments, up.active, [2], cfg, v, v + 20.0)
        notes += [(v, k) for k in d.note_keys]
        assert 10 not in {m.mode for m in d.modes}
    assert not any(m == 10 for _, _, m, _ in raised), raised
    assert (100.0, "threshold:10") in notes
    # mode 2: the trend warns (zero crossing before 1.15 x the next point), the threshold too
    kinds2 = {(k, lv) for _, k, m, lv in raised if m == 2}
    assert ("trend", "warning") in kinds2 and ("threshold", "warning") in kinds2
    # mode 10 alone, measured slightly below its prediction (within 3 sigma): its trend lies
    # below 1.5 % all along, which the former trend called a caution ("fitted damping reaches
    # 1.5 % at 140 m/s"); it is rising and far from zero, so nothing
    mon = AlarmMonitor(cfg, loci={10: LIGHT})
    out = []
    for i, v in enumerate((100.0, 120.0, 140.0)):
        z = float(LIGHT.at(v)[1]) - 0.0001 * (v - 100.0) / 10.0  # within 3 sigma of it
        up = mon.add_test_point(
            Condition(v, dynamic_pressure_pa(v), i), [estimate(47.6, z, 0.0004, 10)], v + 20.0
        )
        out += [(a.kind, a.level) for a in up.raised]
    assert out == []  # 0.40, 0.42 - 0.02, 0.44 - 0.04 %: rising, well above zero


def test_as_predicted_is_configurable():
    assert config_from_dict({}).steps.alarms.threshold.as_predicted is True
    c = config_from_dict({"alarms": {"threshold": {"as_predicted": False}}})
    assert c.steps.alarms.threshold.as_predicted is False
    with pytest.raises(Exception, match="as_predicted"):
        config_from_dict({"alarms": {"threshold": {"as_predicted": "yes"}}})
