"""All checks on a sequence of test points, and the stateful monitor that latches their alarms."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from flutterwatch.service.config import AlarmConfig
from flutterwatch.service.steps.alarms.deviation import check_deviation
from flutterwatch.service.steps.alarms.discrete_margin import check_discrete_margin
from flutterwatch.service.steps.alarms.latch import AlarmLatch
from flutterwatch.service.steps.alarms.threshold import check_threshold
from flutterwatch.service.steps.alarms.trend import check_trend
from flutterwatch.service.steps.alarms.types import (
    Alarm,
    Assessment,
    ConditionLike,
    EstimateLike,
    ModePoint,
    PredictedLocus,
    check_speed,
    mode_points,
    sigma_missing,
)
from flutterwatch.service.steps.alarms.zw_margin import check_flutter_margins, predicted_flutter_eas

#: test points kept by AlarmMonitor when a fit window is 0 ("all")
MAX_HISTORY = 256


def evaluate_alarms(
    history: Sequence[Sequence[ModePoint]],
    config: AlarmConfig,
    loci: Mapping[int, PredictedLocus] | None = None,
    next_eas_m_s: float | None = None,
    band_hz: tuple[float, float] | None = None,
) -> tuple[Assessment, ...]:
    """Every enabled check on the latest test point of ``history``.

    Parameters
    ----------
    history : per test point (oldest first, latest last) its modes, at most one per predicted
        mode (:func:`~flutterwatch.service.steps.alarms.types.mode_points`)
    config : the alarm configuration
    loci : predicted locus per mode number, speeds already in EAS [m/s] (deviation; and the pair
        choice of the flutter margin)
    next_eas_m_s : EAS of the next planned test point [m/s], or None
    band_hz : the identification band [Hz], if fixed (a flutter partner outside it cannot be
        identified)

    Returns
    -------
    The assessments that could be made (threshold and deviation on the latest test point's modes;
    trend per mode present at the latest test point; the flutter margin of the pair), each with
    its alarm or None.
    """
    if not history:
        return ()
    latest = list(history[-1])
    out: list[Assessment] = []
    q = config.quality
    if config.threshold.enabled:
        for p in latest:  # the check speed as the trend's (threshold "as_predicted")
            v_check = check_speed(config.trend.margin_fraction, p.airspeed_eas_m_s, next_eas_m_s)
            locus = loci.get(p.mode) if loci is not None and p.mode is not None else None
            out.append(check_threshold(p, config.threshold, q, locus, v_check, config.deviation))
    if config.deviation.enabled and loci is not None:
        for p in latest:
            a = check_deviation(
                p, loci.get(p.mode) if p.mode is not None else None, config.deviation, q
            )
            if a is not None:
                out.append(a)
    # the fits weigh each point by its sigma: an estimate without one (its floor sigma would take
    # nearly all the weight) is left out of them (``types.sigma_missing``)
    measured = [tuple(m for m in tp if not sigma_missing(m)) for tp in history]
    # modes the minimum damping does not apply to at this test point (threshold "as_predicted")
    exempt = {
        a.mode for a in out if a.kind == "threshold" and a.evidence.get("applicable") is False
    }
    if config.trend.enabled:
        for p in measured[-1]:
            if p.mode is None:
                continue
            series = [m for tp in measured for m in tp if m.mode == p.mode]
            a = check_trend(
                series, next_eas_m_s, config.trend, config.threshold, q, p.mode not in exempt
            )
            if a is not None:
                out.append(a)
    if config.flutter_margin.enabled:
        out += check_flutter_margins(
            measured, next_eas_m_s, config.flutter_margin, q, loci, band_hz
        )
    if config.discrete_margin.enabled:
        watched = [m for m, lo in (loci or {}).items() if predicted_flutter_eas(lo) is not None]
        a = check_discrete_margin(measured, next_eas_m_s, config.discrete_margin, q, watched)
        if a is not None:
            out.append(a)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class MonitorUpdate:
    """The result of one evaluation: every assessment, and what the latch raised and cleared."""

    assessments: tuple[Assessment, ...]
    raised: tuple[Alarm, ...]
    cleared: tuple[Alarm, ...]
    active: tuple[Alarm, ...]


class AlarmMonitor:
    """Keeps the test-point history, evaluates the alarms and de-duplicates them.

    Parameters
    ----------
    config : the alarm configuration
    loci : predicted locus per mode number, in EAS [m/s] (optional)
    """

    def __init__(
        self,
        config: AlarmConfig | None = None,
        loci: Mapping[int, PredictedLocus] | None = None,
        band_hz: tuple[float, float] | None = None,
    ) -> None:
        self.config = config if config is not None else AlarmConfig()
        self.loci = dict(loci) if loci is not None else None
        self.band_hz = band_hz
        windows = [
            self.config.trend.window_points,
            self.config.flutter_margin.window_points,
            self.config.discrete_margin.window_points,
        ]
        keep = MAX_HISTORY if 0 in windows else max(windows)
        self._history: deque[tuple[ModePoint, ...]] = deque(maxlen=keep)
        self.latch = AlarmLatch(self.config.clear_after)

    @property
    def history(self) -> tuple[tuple[ModePoint, ...], ...]:
        return tuple(self._history)

    def add_test_point(
        self,
        condition: ConditionLike,
        estimates: Iterable[EstimateLike],
        next_eas_m_s: float | None = None,
    ) -> MonitorUpdate:
        """A test point's estimates: append to the history, evaluate every alarm, latch."""
        self._history.append(mode_points(condition, estimates))
        assessments = evaluate_alarms(
            self._history, self.config, self.loci, next_eas_m_s, self.band_hz
        )
        return self._latch(assessments)

    def add_window(
        self, condition: ConditionLike, estimates: Iterable[EstimateLike]
    ) -> MonitorUpdate:
        """A sliding window's estimates: threshold and deviation only (no history, no trend)."""
        points = mode_points(condition, estimates)
        cfg = self.config
        only = AlarmConfig(
            threshold=cfg.threshold,
            deviation=cfg.deviation,
            quality=cfg.quality,
            trend=type(cfg.trend)(enabled=False),
            flutter_margin=type(cfg.flutter_margin)(enabled=False),
            discrete_margin=type(cfg.discrete_margin)(enabled=False),
            clear_after=cfg.clear_after,
        )
        return self._latch(evaluate_alarms([points], only, self.loci, None))

    def _latch(self, assessments: tuple[Assessment, ...]) -> MonitorUpdate:
        up = self.latch.update(assessments)
        return MonitorUpdate(assessments, up.raised, up.cleared, self.latch.active)

    def reset(self) -> None:
        """Forget the history and the alarms (a new flight)."""
        self._history.clear()
        self.latch.reset()
