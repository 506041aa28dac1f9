"""An estimate without a damping sigma (``sigma_missing``) in the alarms and the go / no-go.

Such estimates exist (ERA from a single decay, ``no_uncertainty``) and reach the alarms when no
other estimate of the mode exists. ``mode_points`` gives them the placeholder ``SIGMA_FLOOR``
(1e-4) so that nothing divides by zero; that placeholder once turned into claims: a threshold
*warning* ("0.60 +- 0.01 % is confidently below the minimum"), a deviation of 268 sigma and, in
a fit, nearly all the weight. Here: at most a threshold caution, no deviation, no part in the
fits, and a "hold" where the decision needs the sigma.
"""

from __future__ import annotations

import numpy as np

from flutterwatch.service.config import AlarmConfig, QualityConfig, ThresholdConfig
from flutterwatch.service.steps.alarms import (
    AlarmMonitor,
    Condition,
    PredictedLocus,
    check_deviation,
    check_threshold,
    mode_points,
)
from flutterwatch.service.steps.alarms.decision import decide_next_point
from flutterwatch.service.steps.alarms.types import SIGMA_FLOOR, sigma_missing
from flutterwatch.service.steps.segment import dynamic_pressure_pa
from tests.service.steps.test_alarms import estimate

V = np.linspace(50.0, 250.0, 201)
LOCI = {1: PredictedLocus.from_arrays(1, V, np.full(V.size, 31.0), np.full(V.size, 0.03))}


def _cond(v, i=0):
    return Condition(v, dynamic_pressure_pa(v), i)


def _point(zeta, sigma, v=150.0):
    (p,) = mode_points(_cond(v), [estimate(5.0, zeta, sigma, 1, quality=("era",))])
    return p


def test_no_sigma_is_flagged_and_floored_not_measured():
    p = _point(0.006, float("nan"))
    assert sigma_missing(p) and p.damping_ratio_std == SIGMA_FLOOR
    assert not sigma_missing(_point(0.006, 0.002))


def test_threshold_without_sigma_is_a_caution_never_confident():
    cfg, q = ThresholdConfig(), QualityConfig()
    # with a sigma of 1e-4 this damping would be "confidently" below 1.5 %
    with_sigma = check_threshold(_point(0.006, 1e-4), cfg, q).alarm
    assert with_sigma is not None and with_sigma.level == "warning"
    a = check_threshold(_point(0.006, float("nan")), cfg, q).alarm
    assert a is not None and a.level == "caution"
    assert "sigma unknown" in a.message and "confidently" not in a.message
    assert a.evidence["damping_ratio_std"] is None and "sigma_missing" in a.quality
    # above the minimum: nothing, as with a sigma
    assert check_threshold(_point(0.02, float("nan")), cfg, q).alarm is None


def test_no_deviation_in_sigmas_without_a_sigma():
    cfg = AlarmConfig()
    assert check_deviation(_point(0.006, 0.002), LOCI[1], cfg.deviation, cfg.quality) is not None
    assert check_deviation(_point(0.006, float("nan")), LOCI[1], cfg.deviation, cfg.quality) is None


def test_a_point_without_sigma_takes_no_part_in_the_trend():
    def run(last_sigma):
        mon = AlarmMonitor(AlarmConfig(), loci=LOCI)
        up = None
        for i, (v, z) in enumerate(((100.0, 0.030), (110.0, 0.029), (120.0, 0.028))):
            up = mon.add_test_point(_cond(v, i), [estimate(5.0, z, 0.002, 1)], next_eas_m_s=v + 10)
        # a fourth point at damping ~0 without a sigma: with its placeholder 1e-4 it would pull
        # the fit to itself and raise the trend alarm
        up = mon.add_test_point(
            _cond(130.0, 3), [estimate(5.0, 0.001, last_sigma, 1)], next_eas_m_s=140.0
        )
        return up, mon

    up, mon = run(float("nan"))
    assert not [a for a in up.assessments if a.kind == "trend"]  # the latest point has no sigma
    assert not [a for a in mon.latch.active if a.kind in ("trend", "flutter_margin")]
    # the same point with the floor as a real sigma: the trend sees it and alarms
    up_real, _ = run(SIGMA_FLOOR)
    assert any(a.kind == "trend" and a.alarm is not None for a in up_real.assessments)


def test_the_decision_holds_on_a_mode_whose_only_estimate_has_no_sigma():
    mon = AlarmMonitor(AlarmConfig(), loci=LOCI)
    up = mon.add_test_point(_cond(100.0), [estimate(5.0, 0.03, float("nan"), 1)])
    d = decide_next_point(mon.history[-1], up.assessments, (), {1}, AlarmConfig(), 100.0, 110.0)
    assert d.decision == "hold"
    assert "no standard deviation" in d.modes[0].reasons[0]
    # with a sigma the same damping is a go
    mon = AlarmMonitor(AlarmConfig(), loci=LOCI)
    up = mon.add_test_point(_cond(100.0), [estimate(5.0, 0.03, 0.002, 1)])
    d = decide_next_point(mon.history[-1], up.assessments, (), {1}, AlarmConfig(), 100.0, 110.0)
    assert d.decision == "go"
