"""Damping trend: weighted extrapolation of measured damping vs EAS beyond the next test point.

For one mode, the damping ratios measured at the latest test points are fitted against EAS by
weighted least squares (weights ``1/sigma^2``) [1]: a quadratic over the window from
``quadratic_min_points`` points on when its curvature is significant at ``quadratic_significance``
sigma, else a line through the latest ``linear_points`` airspeeds (default 4) -- the local slope.
The damping of a flutter mode often rises and then falls with speed (the BAH wing's mode 2: 2.5,
3.0, 3.1, 2.7, 1.9 % at 500-940 ft/s, flutter at 1155 ft/s). Even on those exact values the
curvature is only 1.6 sigma significant with the sigma of a 90 s test point; a line through all
five then gives 2.0 % at the check speed, where the truth is 0.6 %, and no alarm, while the line
through the latest four gives 1.4 %, a caution. The fit is extrapolated to the check speed

    ``V_check = (1 + margin) * V_next``

with ``V_next`` the next planned test point's EAS (the last measured EAS if none is planned) and
``margin`` = 0.15 by default: the 15 % EAS margin beyond V_D of 14 CFR 25.629(b) / CS 25.629 [2].
Then, between the last measured EAS and ``V_check``:

- warning: the fitted damping reaches 0 (predicted flutter before the check speed);
- caution: the fitted damping reaches ``zeta_min`` (the threshold alarm's minimum), or its lower
  confidence bound ``mean - z * std`` reaches 0.

The evidence reports the fit (degree, coefficients in powers of EAS [m/s], their covariance,
chi^2), the predicted zero-crossing EAS with its delta-method standard deviation, and the
threshold-crossing EAS.

[1] W. H. Press et al., Numerical Recipes, 3rd ed., 2007, Sec. 15.4 (general linear least squares).
[2] 14 CFR 25.629(b)(1), Aeroelastic stability requirements; EASA CS-25, CS 25.629.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flutterwatch.service.config import QualityConfig, ThresholdConfig, TrendConfig
from flutterwatch.service.steps.alarms.fit import PolyFit, fit_auto, weighted_polyfit
from flutterwatch.service.steps.alarms.threshold import point_quality
from flutterwatch.service.steps.alarms.types import (
    Alarm,
    AlarmLevel,
    Assessment,
    ModePoint,
    check_speed,
    fnum,
)


def fit_damping_trend(points: Sequence[ModePoint], config: TrendConfig) -> PolyFit | None:
    """The weighted fit of damping vs EAS, or None if too few points (``trend_fit``)."""
    found = trend_fit(points, config)
    return None if found is None else found[1]


def trend_fit(
    points: Sequence[ModePoint], config: TrendConfig
) -> tuple[list[ModePoint], PolyFit] | None:
    """The points fitted and the fit (module doc), or None if too few points.

    Points at the same EAS count once each in the point counts (repeated test points add weight,
    not degrees).
    """
    pts = list(points)[-config.window_points :] if config.window_points else list(points)
    if len(pts) < config.min_points:
        return None
    fit = _fit(pts, config)
    if fit is None:
        return None
    if fit.degree == 1 and config.linear_points:
        recent = _latest_airspeeds(pts, config.linear_points)
        if len(recent) < len(pts):
            pts, fit = recent, weighted_polyfit(*_columns(recent), 1, config.scale_by_chi2)
    return pts, fit


def _fit(pts: Sequence[ModePoint], config: TrendConfig) -> PolyFit | None:
    v, z, s = _columns(pts)
    if np.unique(v).size < 2:
        return None
    return fit_auto(
        v,
        z,
        s,
        config.fit,
        config.quadratic_min_points,
        config.quadratic_significance,
        config.scale_by_chi2,
    )


def _columns(pts: Sequence[ModePoint]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """EAS [m/s], damping ratios and their standard deviations of ``pts``."""
    return (
        np.array([p.airspeed_eas_m_s for p in pts]),
        np.array([p.damping_ratio for p in pts]),
        np.array([p.damping_ratio_std for p in pts]),
    )


def _latest_airspeeds(pts: Sequence[ModePoint], n: int) -> list[ModePoint]:
    """The latest points (in test order) that cover ``n`` distinct airspeeds, repeats included."""
    seen: set[float] = set()
    k = len(pts)
    while k > 0 and (pts[k - 1].airspeed_eas_m_s in seen or len(seen) < n):
        seen.add(pts[k - 1].airspeed_eas_m_s)
        k -= 1
    return list(pts[k:])


def check_trend(
    points: Sequence[ModePoint],
    next_eas_m_s: float | None,
    config: TrendConfig,
    threshold: ThresholdConfig,
    quality: QualityConfig,
    use_minimum: bool = True,
) -> Assessment | None:
    """Assess one mode's damping trend; None when there are too few test points to fit.

    Parameters
    ----------
    points : the mode's estimates, one per test point, in test order (latest last)
    next_eas_m_s : EAS of the next planned test point [m/s], or None (use the latest EAS)
    use_minimum : raise the caution "reaches zeta_min" (False: a mode the threshold does not
        apply to, ``threshold.py`` "as_predicted": only the zero crossings)
    """
    if not points:
        return None
    found = trend_fit(points, config)
    if found is None:
        return None
    pts, fit = found
    last = pts[-1]
    mode = last.mode
    v_last = max(p.airspeed_eas_m_s for p in pts)
    v_next = v_last if next_eas_m_s is None else float(next_eas_m_s)
    v_check = check_speed(config.margin_fraction, v_last, next_eas_m_s)
    zmin = threshold.damping_ratio_min

    v0 = fit.first_crossing(0.0, v_last)
    v0_std = fit.crossing_std(v0) if v0 is not None else None
    vt = fit.first_crossing(zmin, v_last) if use_minimum else None
    vb = fit.first_band_crossing(0.0, config.z, v_last, v_check)
    z_check, z_check_std = (float(a) for a in fit.predict(v_check))

    level: AlarmLevel | None = None
    reasons = []
    if v0 is not None and v0 <= v_check:
        level = "warning"
        reasons.append(f"fitted damping reaches 0 at {v0:.1f} m/s")
    else:
        if vt is not None and vt <= v_check:
            level = "caution"
            reasons.append(f"fitted damping reaches {100 * zmin:g} % at {vt:.1f} m/s")
        if vb is not None:
            level = "caution"
            reasons.append(f"its {config.z:g}-sigma lower bound reaches 0 at {vb:.1f} m/s")

    flags = [f for p in pts for f in point_quality(p, quality)]
    if len(pts) < quality.few_points:
        flags.append("few_points")
    span = v_last - min(p.airspeed_eas_m_s for p in pts)
    if v_check - v_last > span:
        flags.append("long_extrapolation")
    if fit.dof > 0 and fit.reduced_chi2 > 4.0:
        flags.append("poor_fit")

    evidence: dict[str, object] = {
        "fit": "quadratic" if fit.degree == 2 else "linear",
        "coefficients": [float(c) for c in fit.coefficients],
        "coefficients_covariance": fit.covariance.tolist(),
        "chi2": fit.chi2,
        "dof": fit.dof,
        "covariance_scale": fit.scale,
        "n_points": len(pts),
        "airspeeds_eas_m_s": [p.airspeed_eas_m_s for p in pts],
        "damping_ratios": [p.damping_ratio for p in pts],
        "damping_ratio_stds": [p.damping_ratio_std for p in pts],
        "last_eas_m_s": v_last,
        "next_eas_m_s": v_next,
        "check_eas_m_s": v_check,
        "margin_fraction": config.margin_fraction,
        "damping_at_check": z_check,
        "damping_at_check_std": z_check_std,
        "zero_crossing_eas_m_s": fnum(v0),
        "zero_crossing_eas_std_m_s": fnum(v0_std),
        "threshold_crossing_eas_m_s": fnum(vt),
        "lower_bound_zero_crossing_eas_m_s": fnum(vb),
        "z": config.z,
    }
    alarm = None
    if level is not None:
        alarm = Alarm(
            level=level,
            kind="trend",
            mode=mode,
            airspeed_eas_m_s=last.airspeed_eas_m_s,
            time_ns=last.time_ns,
            message=(
                f"mode {mode}: {evidence['fit']} damping trend over {len(pts)} test points: "
                + "; ".join(reasons)
                + f" (check speed {v_check:.1f} m/s EAS = "
                f"{1 + config.margin_fraction:g} x {v_next:.1f})"
            ),
            evidence=evidence,
            quality=tuple(dict.fromkeys(flags)),
        )
    return Assessment("trend", mode, alarm, evidence)
