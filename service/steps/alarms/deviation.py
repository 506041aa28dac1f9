"""Measured damping departing from the prediction at the same EAS (the aircraft is not the model).

With the predicted damping ``zeta_p(V)`` of the matched mode, interpolated linearly along its
locus at the test point's EAS, and

    ``sigma = sqrt(sigma_measured^2 + sigma_model^2)``

an alarm (level configurable, default caution) is raised when ``|zeta - zeta_p| > k sigma``
(default k = 3: a 0.27 % false-alarm rate per estimate for Gaussian errors). The evidence says
whether the aircraft is less damped ("below") or more damped ("above") than predicted, and
reports the frequency difference too (not alarmed on: frequency offsets are expected from
model-test correlation and do not by themselves threaten stability).
"""

from __future__ import annotations

import math

from flutterwatch.service.config import DeviationConfig, QualityConfig
from flutterwatch.service.steps.alarms.threshold import point_quality
from flutterwatch.service.steps.alarms.types import (
    Alarm,
    Assessment,
    ModePoint,
    PredictedLocus,
    fnum,
    sigma_missing,
)


def check_deviation(
    point: ModePoint, locus: PredictedLocus | None, config: DeviationConfig, quality: QualityConfig
) -> Assessment | None:
    """Assess one matched estimate against its predicted locus.

    None (not evaluated) for an unmatched estimate, a mode without a locus, an estimate without a
    sigma (``sigma_missing``), or an EAS outside the locus's range (no extrapolation of the
    prediction).
    """
    if point.mode is None or locus is None or sigma_missing(point):
        return None  # (without the estimate's sigma, no difference in sigmas)
    pred = locus.at(point.airspeed_eas_m_s)
    if pred is None:
        return None
    w_pred, z_pred = pred
    sigma = math.hypot(point.damping_ratio_std, config.model_damping_sigma)
    diff = point.damping_ratio - z_pred
    n_sigma = abs(diff) / sigma if sigma > 0 else math.inf
    f_pred_hz = w_pred / (2.0 * math.pi)
    evidence: dict[str, object] = {
        "damping_ratio": point.damping_ratio,
        "damping_ratio_std": point.damping_ratio_std,
        "predicted_damping_ratio": z_pred,
        "model_damping_sigma": config.model_damping_sigma,
        "sigma": sigma,
        "difference": diff,
        "n_sigma": fnum(n_sigma),
        "k_sigma": config.k_sigma,
        "direction": "below" if diff < 0 else "above",
        "frequency_hz": point.frequency_hz,
        "predicted_frequency_hz": f_pred_hz,
        "frequency_difference_hz": point.frequency_hz - f_pred_hz,
    }
    alarm = None
    if n_sigma > config.k_sigma:
        word = "less" if diff < 0 else "more"
        alarm = Alarm(
            level=config.level,
            kind="deviation",
            mode=point.mode,
            airspeed_eas_m_s=point.airspeed_eas_m_s,
            time_ns=point.time_ns,
            message=(
                f"mode {point.mode}: measured damping {100 * point.damping_ratio:.2f} % is {word} "
                f"than predicted {100 * z_pred:.2f} % by {n_sigma:.1f} sigma (> {config.k_sigma:g}) at "
                f"{point.airspeed_eas_m_s:.1f} m/s EAS"
            ),
            evidence=evidence,
            quality=tuple(dict.fromkeys(point_quality(point, quality))),
        )
    return Assessment("deviation", point.mode, alarm, evidence)
