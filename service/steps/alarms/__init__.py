"""Alarms on identified damping: threshold, trend, Zimmerman-Weissenburger margin, deviation.

Pure functions of the test-point history (no I/O); :class:`AlarmMonitor` adds the history and
the de-duplicating :class:`AlarmLatch`. Formulas, defaults and sources: docs/alarms.md.
"""

from flutterwatch.service.steps.alarms.deviation import check_deviation
from flutterwatch.service.steps.alarms.evaluate import AlarmMonitor, MonitorUpdate, evaluate_alarms
from flutterwatch.service.steps.alarms.fit import PolyFit, weighted_polyfit
from flutterwatch.service.steps.alarms.latch import AlarmLatch, LatchUpdate
from flutterwatch.service.steps.alarms.threshold import check_threshold
from flutterwatch.service.steps.alarms.trend import check_trend, fit_damping_trend
from flutterwatch.service.steps.alarms.types import (
    LEVEL_RANK,
    Alarm,
    AlarmKind,
    AlarmLevel,
    Assessment,
    Condition,
    ConditionLike,
    EstimateLike,
    ModePoint,
    PredictedLocus,
    mode_points,
)
from flutterwatch.service.steps.alarms.zw_margin import (
    check_flutter_margin,
    check_flutter_margins,
    choose_pair,
    flutter_margin,
    flutter_margin_of_modes,
    flutter_margin_routh,
    flutter_margin_std,
    flutter_partner,
    pole_parameters,
    predicted_flutter_eas,
)

__all__ = [
    "LEVEL_RANK",
    "Alarm",
    "AlarmKind",
    "AlarmLatch",
    "AlarmLevel",
    "AlarmMonitor",
    "Assessment",
    "Condition",
    "ConditionLike",
    "EstimateLike",
    "LatchUpdate",
    "ModePoint",
    "MonitorUpdate",
    "PolyFit",
    "PredictedLocus",
    "check_deviation",
    "check_flutter_margin",
    "check_flutter_margins",
    "check_threshold",
    "check_trend",
    "choose_pair",
    "evaluate_alarms",
    "fit_damping_trend",
    "flutter_margin",
    "flutter_margin_of_modes",
    "flutter_margin_routh",
    "flutter_margin_std",
    "flutter_partner",
    "mode_points",
    "pole_parameters",
    "predicted_flutter_eas",
    "weighted_polyfit",
]
