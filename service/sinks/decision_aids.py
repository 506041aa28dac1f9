"""Decision aids shared by the rerun overlay and the report figure: trend fit and band, plan.

Pure (numpy only): the plots draw what these return.

The damping trend's fit travels in the go / no-go evidence of each watched mode
(``trend_coefficients``: ascending powers of EAS [m/s] giving the damping ratio [-];
``trend_coefficients_covariance``; ``trend_airspeeds_eas_m_s``: the EAS of the fitted test
points; see :func:`flutterwatch.service.steps.alarms.decision.decide_next_point`). The band is the fitted
mean +- ``z`` standard deviations, ``var = a(v)^T Cov a(v)`` with ``a(v) = (1, v, v^2 ...)``
[Numerical Recipes, 3rd ed., Sec. 15.4], drawn from the lowest fitted EAS to the check speed
(the next planned point + 15 %).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

N_CURVE = 60  # points on a drawn trend curve (a quadratic is smooth at this resolution)


@dataclass(frozen=True, slots=True)
class TrendCurve:
    """A mode's damping trend as drawn: EAS [m/s] and damping ratio [-] (mean, lower, upper)."""

    mode: int
    airspeed_eas_m_s: np.ndarray
    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    z: float
    check_eas_m_s: float


def trend_band(
    coefficients: Sequence[float],
    covariance: Sequence[Sequence[float]],
    v: np.ndarray,
    z: float = 2.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, mean - z sigma, mean + z sigma of the polynomial fit at EAS ``v`` [m/s].

    ``coefficients`` shape (d + 1,) ascending powers of ``v``; ``covariance`` (d + 1, d + 1).
    """
    c = np.asarray(coefficients, float)
    cov = np.asarray(covariance, float)
    v = np.asarray(v, float)
    a = np.stack([v**j for j in range(c.size)], axis=-1)
    mean = a @ c
    std = np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", a, cov, a), 0.0))
    return mean, mean - z * std, mean + z * std


def trend_curve(
    mode: int, evidence: Mapping[str, Any], check_eas_m_s: float, z: float = 2.0
) -> TrendCurve | None:
    """The drawable trend of one mode's go / no-go evidence, or None when it carries no fit."""
    c, cov, vs = (
        evidence.get(k)
        for k in ("trend_coefficients", "trend_coefficients_covariance", "trend_airspeeds_eas_m_s")
    )
    if not (isinstance(c, list) and c and isinstance(cov, list) and isinstance(vs, list) and vs):
        return None
    if not (math.isfinite(check_eas_m_s) and all(math.isfinite(float(x)) for x in c)):
        return None
    v0 = float(min(vs))
    v1 = max(float(check_eas_m_s), float(max(vs)))
    v = np.linspace(v0, v1, N_CURVE)
    mean, lo, hi = trend_band(c, cov, v, z)
    return TrendCurve(int(mode), v, mean, lo, hi, float(z), float(check_eas_m_s))


def latest_trends(decisions: Sequence[Mapping[str, Any]], z: float = 2.0) -> list[TrendCurve]:
    """Each mode's trend from the latest report decision that carries one (report JSON form)."""
    out: dict[int, TrendCurve] = {}
    for d in decisions:
        check = d.get("check_eas_m_s")
        if not isinstance(check, (int, float)):
            continue
        for m in d.get("modes", []):
            cur = trend_curve(int(m["mode"]), m, float(check), z)
            if cur is not None:
                out[cur.mode] = cur
    return [out[k] for k in sorted(out)]


def steady(
    eas_m_s: Sequence[float], tolerance_fraction: float = 0.02, tolerance_m_s: float = 3.0
) -> bool:
    """True when the EAS samples of a window stay within the test-point tolerance of their mean.

    The tolerance is the segmenter's default (``max(2 % EAS, 3 m/s)``, flutterwatch.service.config
    SegmentConfig): a window taken while accelerating between points is not at one airspeed.
    """
    v = np.asarray(eas_m_s, float)
    if v.size == 0:
        return False
    tol = max(tolerance_fraction * abs(float(v.mean())), tolerance_m_s)
    return float(v.max() - v.min()) <= tol
