"""Damping below a minimum.

MIL-A-8870C [1, Sec. 3.1.1] requires the damping coefficient g of every critical mode to be at
least 0.03 at speeds up to V_L (the limit speed); for light damping ``g = 2 zeta``, so the default
threshold is ``zeta_min = 0.015``. With the estimate's sigma:

- caution: ``zeta < zeta_min``
- warning: ``zeta + k sigma < zeta_min`` (below the minimum with confidence; default k = 2)

The requirement is for *critical* modes. With the loci, a mode predicted below the minimum at
the test point's EAS whose predicted damping does not fall between there and the check speed
(``(1 + margin) x`` the next planned EAS, as the trend's) is lightly damped by design, not
approaching an instability (the BAH wing's mode 10, 47.6 Hz, predicted 0.4-0.8 % and rising
with speed). When its measured damping is not below that prediction (by more than the deviation
alarm's ``k sigma``; more damped is fine), the threshold does not apply (``as_predicted``): the
assessment carries a note instead of an alarm, the trend does not apply the minimum to it either
(only its zero crossings), and the deviation alarm (measured less damped than predicted) and the
trend (damping falling toward zero) still watch it. Without this every test point of a flight
that follows every predicted mode was a no-go on mode 10 from the first one.

[1] MIL-A-8870C, Military Specification: Airplane Strength and Rigidity, Vibration, Flutter, and
    Divergence, US Department of Defense, 1993.
"""

from __future__ import annotations

import math

from flutterwatch.service.config import DeviationConfig, QualityConfig, ThresholdConfig
from flutterwatch.service.steps.alarms.types import (
    Alarm,
    AlarmLevel,
    Assessment,
    ModePoint,
    PredictedLocus,
    fnum,
    sigma_missing,
)


def point_quality(p: ModePoint, quality: QualityConfig) -> list[str]:
    """Flags of one estimate: its own, plus large_sigma / low_mac / unmatched_mode."""
    flags = list(p.quality)
    if p.damping_ratio_std > quality.large_damping_sigma:
        flags.append("large_sigma")
    if p.mode is None:
        flags.append("unmatched_mode")
    elif p.mac is not None and p.mac < quality.mac_min:
        flags.append("low_mac")
    return flags


def not_falling(locus: PredictedLocus, v_from: float, v_to: float) -> bool:
    """Whether the predicted damping never falls below its value at ``v_from`` up to ``v_to``
    (False where the locus does not reach ``v_to``: no extrapolation of the prediction)."""
    start, end = locus.at(v_from), locus.at(v_to)
    if start is None or end is None:
        return False
    v, z = locus.airspeed_eas_m_s, locus.damping_ratio
    inside = z[(v > v_from) & (v < v_to)]
    lowest = min(end[1], float(inside.min())) if inside.size else end[1]
    return lowest >= start[1] - 1e-9


def check_threshold(
    point: ModePoint,
    config: ThresholdConfig,
    quality: QualityConfig,
    locus: PredictedLocus | None = None,
    check_eas_m_s: float | None = None,
    deviation: DeviationConfig | None = None,
) -> Assessment:
    """Assess one estimate's damping against ``config.damping_ratio_min``.

    ``locus`` (the matched mode's prediction), ``check_eas_m_s`` and ``deviation`` (its k and
    model sigma) decide ``as_predicted`` (module doc); without them the minimum applies.
    """
    z, s, zmin, k = (
        point.damping_ratio,
        point.damping_ratio_std,
        config.damping_ratio_min,
        config.k_sigma,
    )
    evidence: dict[str, object] = {
        "damping_ratio": fnum(z),
        "damping_ratio_std": fnum(s),
        "damping_ratio_min": zmin,
        "k_sigma": k,
        "upper_bound": fnum(z + k * s),
        "frequency_hz": fnum(point.frequency_hz),
    }
    unknown = sigma_missing(point)  # no sigma: below the minimum, but not "confidently"
    if unknown:
        evidence["damping_ratio_std"] = None
        evidence["upper_bound"] = None
    level: AlarmLevel | None = None
    if not unknown and z + k * s < zmin:
        level = "warning"
    elif z < zmin:
        level = "caution"
    alarm = None
    if level is not None and config.as_predicted and not unknown:
        note = _as_predicted(point, locus, check_eas_m_s, deviation, zmin)
        if note is not None:
            evidence.update(applicable=False, reason=note)
            level = None
    if level is not None:
        name = (
            f"mode {point.mode}"
            if point.mode is not None
            else f"unmatched mode at {point.frequency_hz:.2f} Hz"
        )
        bound = "confidently " if level == "warning" else ""
        alarm = Alarm(
            level=level,
            kind="threshold",
            mode=point.mode,
            airspeed_eas_m_s=point.airspeed_eas_m_s,
            time_ns=point.time_ns,
            message=(
                f"{name}: damping "
                + (
                    f"{100 * z:.2f} % (sigma unknown)"
                    if unknown
                    else f"{100 * z:.2f} ± {100 * s:.2f} %"
                )
                + f" is {bound}below the minimum {100 * zmin:g} % "
                f"at {point.airspeed_eas_m_s:.1f} m/s EAS"
            ),
            evidence=evidence,
            quality=tuple(dict.fromkeys(point_quality(point, quality))),
            unmatched_hz=point.frequency_hz if point.mode is None else None,
        )
    return Assessment(
        "threshold",
        point.mode,
        alarm,
        evidence,
        unmatched_hz=point.frequency_hz if point.mode is None else None,
    )


def _as_predicted(
    point: ModePoint,
    locus: PredictedLocus | None,
    check_eas_m_s: float | None,
    deviation: DeviationConfig | None,
    zmin: float,
) -> str | None:
    """The note when the threshold does not apply to this estimate (module doc), else None."""
    if locus is None or check_eas_m_s is None or deviation is None:
        return None
    v = point.airspeed_eas_m_s
    pred = locus.at(v)
    if pred is None or not pred[1] < zmin:
        return None
    sigma = math.hypot(point.damping_ratio_std, deviation.model_damping_sigma)
    if not point.damping_ratio >= pred[1] - deviation.k_sigma * sigma:
        return None  # less damped than predicted: the minimum applies
    v_check = max(float(check_eas_m_s), v)
    if not not_falling(locus, v, v_check):
        return None
    return (
        f"mode {point.mode}: damping {100 * point.damping_ratio:.2f} ± "
        f"{100 * point.damping_ratio_std:.2f} % is below the minimum {100 * zmin:g} % as the "
        f"loci predict ({100 * pred[1]:.2f} % at {v:.1f} m/s EAS, not falling up to "
        f"{v_check:.1f} m/s): lightly damped, not approaching an instability, so the minimum "
        "does not apply while it is measured as predicted"
    )
