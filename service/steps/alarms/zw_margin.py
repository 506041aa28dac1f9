"""Zimmerman-Weissenburger flutter margin of a coupled mode pair, extrapolated in dynamic pressure.

For two modes with poles ``-beta_i +/- i omega_i`` (``beta = zeta omega_n`` the decay rate [1/s],
``omega`` the damped frequency [rad/s]) the flutter margin is [1]

    F = [ (w2^2 - w1^2)/2 + (b2^2 - b1^2)/2 ]^2
        + 4 b1 b2 [ (w2^2 + w1^2)/2 + 2 ((b2 + b1)/2)^2 ]
        - [ ((b2 - b1)/(b2 + b1)) (w2^2 - w1^2)/2 + 2 ((b2 + b1)/2)^2 ]^2        [(rad/s)^4]

which equals the Routh-Hurwitz stability function ``Delta_3 / A_3^2 = A_2 A_1/A_3 - (A_1/A_3)^2 - A_0``
of the monic quartic ``s^4 + A_3 s^3 + A_2 s^2 + A_1 s + A_0`` with those four roots (derivation in
docs/alarms.md): F > 0 while the pair is stable and F = 0 at flutter. For a binary flutter model
whose structural terms are constant and whose aerodynamic stiffness grows with q, F is a quadratic
function of the dynamic pressure [1, 2], so F measured at subcritical test points is fitted in q
(weighted by 1/sigma_F^2, sigma_F propagated from the estimates' sigmas) and extrapolated to F = 0:
the predicted flutter dynamic pressure q_F and its EAS ``sqrt(2 q_F / rho_0)``.

Alarm, with ``q_check = rho_0 ((1 + margin) V_next)^2 / 2`` (the 15 % EAS margin, as for the trend):

- warning: the latest measured F <= 0, or the fitted F reaches 0 at q <= q_check;
- caution: the lower confidence bound ``F - z sigma`` reaches 0 at q <= q_check.

[1] N. H. Zimmerman, J. T. Weissenburger, "Prediction of flutter onset speed based on flight testing
    at subcritical speeds", J. Aircraft 1(4), 1964, 190-202.
[2] S. J. Price, B. H. K. Lee, "Evaluation and extension of the flutter-margin method for flight
    flutter prediction", J. Aircraft 30(3), 1993, 395-402.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flutterwatch.predictor.poles import poles_from_modal
from flutterwatch.service.config import FlutterMarginConfig, QualityConfig
from flutterwatch.service.steps.alarms.margin_fit import extrapolate_margin
from flutterwatch.service.steps.alarms.threshold import point_quality
from flutterwatch.service.steps.alarms.types import (
    Alarm,
    Assessment,
    ModePoint,
    PredictedLocus,
)


def flutter_margin(
    omega1_rad_s: ArrayLike, beta1_1_s: ArrayLike, omega2_rad_s: ArrayLike, beta2_1_s: ArrayLike
) -> NDArray[np.float64]:
    """Zimmerman-Weissenburger F from damped frequencies [rad/s] and decay rates [1/s].

    NaN where ``beta1 + beta2 == 0`` (the formula's denominator). Broadcasts its arguments.
    """
    w1, b1, w2, b2 = (
        np.asarray(a, dtype=float) for a in (omega1_rad_s, beta1_1_s, omega2_rad_s, beta2_1_s)
    )
    bsum = b1 + b2
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(bsum != 0, (b2 - b1) / np.where(bsum != 0, bsum, 1.0), np.nan)
    half_sum = 0.5 * bsum
    dw = 0.5 * (w2**2 - w1**2)
    f = (
        (dw + 0.5 * (b2**2 - b1**2)) ** 2
        + 4.0 * b1 * b2 * (0.5 * (w2**2 + w1**2) + 2.0 * half_sum**2)
        - (ratio * dw + 2.0 * half_sum**2) ** 2
    )
    return np.asarray(f, dtype=float)


def flutter_margin_routh(
    a3: ArrayLike, a2: ArrayLike, a1: ArrayLike, a0: ArrayLike
) -> NDArray[np.float64]:
    """``A_2 A_1/A_3 - (A_1/A_3)^2 - A_0`` of the monic quartic ``s^4 + A_3 s^3 + ... + A_0``."""
    a3_, a2_, a1_, a0_ = (np.asarray(a, dtype=float) for a in (a3, a2, a1, a0))
    r = a1_ / a3_
    return np.asarray(a2_ * r - r * r - a0_, dtype=float)


def pole_parameters(
    frequency_hz: ArrayLike, damping_ratio: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(damped frequency omega [rad/s], decay rate beta [1/s]) of damped frequency [Hz] and zeta.

    ``omega_n = omega / sqrt(1 - zeta^2)``; the pole is :func:`flutterwatch.predictor.poles.poles_from_modal`'s,
    so ``beta = -Re(pole) = zeta omega_n``.
    """
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)
    z = np.asarray(damping_ratio, dtype=float)
    pole = poles_from_modal(w / np.sqrt(1.0 - z**2), z)
    return np.asarray(pole.imag, dtype=float), np.asarray(-pole.real, dtype=float)


def flutter_margin_of_modes(f1_hz: float, zeta1: float, f2_hz: float, zeta2: float) -> float:
    """F [(rad/s)^4] of two modes given by damped frequency [Hz] and damping ratio."""
    w1, b1 = pole_parameters(f1_hz, zeta1)
    w2, b2 = pole_parameters(f2_hz, zeta2)
    return float(flutter_margin(w1, b1, w2, b2))


def flutter_margin_std(p1: ModePoint, p2: ModePoint) -> float:
    """First-order (central-difference) sigma of F from the two estimates' independent sigmas."""
    x = np.array([p1.frequency_hz, p1.damping_ratio, p2.frequency_hz, p2.damping_ratio])
    s = np.array(
        [p1.frequency_hz_std, p1.damping_ratio_std, p2.frequency_hz_std, p2.damping_ratio_std]
    )
    var = 0.0
    for i in range(4):
        if s[i] <= 0:
            continue
        h = 1e-6 * max(abs(x[i]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        d = (flutter_margin_of_modes(*xp) - flutter_margin_of_modes(*xm)) / (2 * h)
        var += (d * s[i]) ** 2
    return math.sqrt(var)


def _pairs_by_test_point(
    history: Sequence[Sequence[ModePoint]], a: int, b: int
) -> list[tuple[ModePoint, ModePoint]]:
    out = []
    for tp in history:
        pa = next((p for p in tp if p.mode == a), None)
        pb = next((p for p in tp if p.mode == b), None)
        if pa is not None and pb is not None:
            out.append((pa, pb))
    return out


def choose_pair(
    history: Sequence[Sequence[ModePoint]],
    min_points: int = 2,
    loci: Mapping[int, PredictedLocus] | None = None,
) -> tuple[int, int] | None:
    """The coupled pair to watch: the two modes whose frequencies approach each other.

    Among mode pairs measured together at >= ``min_points`` test points: with predicted loci, the
    pair whose predicted frequencies come closest (relative separation) at or above the latest
    EAS; without, the pair whose measured relative separation ``|f2 - f1| / mean`` falls fastest
    with dynamic pressure (a least-squares slope < 0). None when no pair qualifies.
    """
    modes = sorted({p.mode for tp in history for p in tp if p.mode is not None})
    v_last = max((p.airspeed_eas_m_s for tp in history for p in tp), default=0.0)
    best: tuple[float, tuple[int, int]] | None = None
    for a, b in itertools.combinations(modes, 2):
        common = _pairs_by_test_point(history, a, b)
        if len(common) < min_points:
            continue
        if loci is not None:
            if a not in loci or b not in loci:
                continue
            la, lb = loci[a], loci[b]
            lo = max(la.airspeed_eas_m_s[0], lb.airspeed_eas_m_s[0], v_last)
            hi = min(la.airspeed_eas_m_s[-1], lb.airspeed_eas_m_s[-1])
            if hi < lo:
                continue
            v = np.linspace(lo, hi, 200)
            fa = np.interp(v, la.airspeed_eas_m_s, la.frequency_rad_s)
            fb = np.interp(v, lb.airspeed_eas_m_s, lb.frequency_rad_s)
            score = float(np.min(np.abs(fb - fa) / (0.5 * (fa + fb))))
        else:
            q = np.array([pa.dynamic_pressure_pa for pa, _ in common])
            sep = np.array(
                [
                    abs(pb.frequency_hz - pa.frequency_hz)
                    / (0.5 * (pa.frequency_hz + pb.frequency_hz))
                    for pa, pb in common
                ]
            )
            if np.ptp(q) <= 0:
                continue
            score = float(np.polyfit(q / np.ptp(q), sep, 1)[0])  # per range of q
            if score >= 0:
                continue
        if best is None or score < best[0]:
            best = (score, (a, b))
    return None if best is None else best[1]


def predicted_flutter_eas(locus: PredictedLocus) -> float | None:
    """The EAS where a predicted locus's damping first falls from > 0 to <= 0 [m/s], or None."""
    z, v = locus.damping_ratio, locus.airspeed_eas_m_s
    down = np.flatnonzero((z[:-1] > 0) & (z[1:] <= 0))
    if down.size == 0:
        return None
    k = int(down[0])
    return float(v[k] + (v[k + 1] - v[k]) * z[k] / (z[k] - z[k + 1]))


def flutter_partner(loci: Mapping[int, PredictedLocus], mode: int) -> tuple[int, float] | None:
    """The predicted flutter partner of ``mode`` and ``mode``'s predicted flutter EAS [m/s].

    The partner is the mode whose predicted frequency approaches ``mode``'s toward its flutter:
    among the other modes whose relative frequency separation ``|f_j - f| / f`` is smaller at the
    flutter speed than at the lowest speed of the loci, the one closest at the flutter speed
    (the coalescing pair of classical bending-torsion flutter). None when ``mode`` has no
    predicted flutter or no mode approaches it.
    """
    la = loci.get(mode)
    if la is None:
        return None
    v_f = predicted_flutter_eas(la)
    if v_f is None:
        return None
    v0 = la.airspeed_eas_m_s[0]
    best: tuple[float, int] | None = None
    for j, lj in loci.items():
        if j == mode or not (lj.airspeed_eas_m_s[0] <= v_f <= lj.airspeed_eas_m_s[-1]):
            continue
        lo = max(v0, lj.airspeed_eas_m_s[0])

        def sep(v: float, lj: PredictedLocus = lj) -> float:
            f = float(np.interp(v, la.airspeed_eas_m_s, la.frequency_rad_s))
            g = float(np.interp(v, lj.airspeed_eas_m_s, lj.frequency_rad_s))
            return abs(g - f) / f if f > 0 else math.inf

        s_f = sep(v_f)
        if s_f < sep(lo) and (best is None or s_f < best[0]):
            best = (s_f, j)
    return None if best is None else (best[1], v_f)


def _not_applicable(mode: int, partner: int, v_f: float, reason: str) -> Assessment:
    evidence: dict[str, object] = {
        "applicable": False,
        "pair": [mode, partner],
        "pair_choice": "predicted_coalescence",
        "predicted_flutter_eas_m_s": v_f,
        "reason": reason,
    }
    return Assessment("flutter_margin", (mode, partner), None, evidence)


def check_flutter_margins(
    history: Sequence[Sequence[ModePoint]],
    next_eas_m_s: float | None,
    config: FlutterMarginConfig,
    quality: QualityConfig,
    loci: Mapping[int, PredictedLocus] | None = None,
    band_hz: tuple[float, float] | None = None,
) -> list[Assessment]:
    """The flutter-margin assessments: of the configured pair; else, with loci, of each mode with
    a predicted flutter and its predicted partner (:func:`flutter_partner`) where the assumptions
    hold, and an assessment ``evidence["applicable"] = False`` (no alarm, with the reason) where
    the partner cannot be identified: predicted damping above ``max_partner_damping_ratio`` at
    the latest test point's EAS, or its frequency outside ``band_hz``; without loci, or with no
    predicted flutter, of :func:`choose_pair`'s pair."""
    if config.pair is not None:
        a = check_flutter_margin(history, config.pair, next_eas_m_s, config, quality, loci)
        return [] if a is None else [a]
    watched = []
    if loci:
        watched = sorted(
            (fp[1], m, fp[0]) for m in loci if (fp := flutter_partner(loci, m)) is not None
        )
    if not watched:
        a = check_flutter_margin(history, None, next_eas_m_s, config, quality, loci)
        return [] if a is None else [a]
    v_last = max((p.airspeed_eas_m_s for tp in history for p in tp), default=None)
    out: list[Assessment] = []
    for v_f, mode, partner in watched:
        lp = loci[partner]  # type: ignore[index]
        at = lp.at(v_last) if v_last is not None else None
        if at is not None and at[1] > config.max_partner_damping_ratio:
            out.append(
                _not_applicable(
                    mode,
                    partner,
                    v_f,
                    (
                        f"not applicable: partner mode {partner} of mode {mode} is predicted at "
                        f"damping {100 * at[1]:.0f} % at {v_last:.1f} m/s EAS, more than the "
                        f"{100 * config.max_partner_damping_ratio:.0f} % the identification resolves"
                    ),
                )
            )
            continue
        if (
            at is not None
            and band_hz is not None
            and not (band_hz[0] <= at[0] / (2 * math.pi) <= band_hz[1])
        ):
            out.append(
                _not_applicable(
                    mode,
                    partner,
                    v_f,
                    (
                        f"not applicable: partner mode {partner} of mode {mode} is predicted at "
                        f"{at[0] / (2 * math.pi):.2f} Hz, outside the identification band "
                        f"{band_hz[0]:g}-{band_hz[1]:g} Hz"
                    ),
                )
            )
            continue
        a = check_flutter_margin(
            history,
            (mode, partner),
            next_eas_m_s,
            config,
            quality,
            loci,
            how="predicted_coalescence",
        )
        if a is not None:
            out.append(a)
    return out


def check_flutter_margin(
    history: Sequence[Sequence[ModePoint]],
    pair: tuple[int, int] | None,
    next_eas_m_s: float | None,
    config: FlutterMarginConfig,
    quality: QualityConfig,
    loci: Mapping[int, PredictedLocus] | None = None,
    how: str = "configured",
) -> Assessment | None:
    """Assess the ZW flutter margin of ``pair`` (or of :func:`choose_pair`'s pair if None).

    Parameters
    ----------
    history : per test point (oldest first), that test point's mode points
    next_eas_m_s : EAS of the next planned test point [m/s], or None (use the latest EAS)

    Returns None when no pair qualifies or it was measured together at too few test points.
    """
    hist = list(history)[-config.window_points :] if config.window_points else list(history)
    if pair is None:
        pair = choose_pair(hist, config.min_points, loci)
        how = "predicted_coalescence" if loci is not None else "measured_approach"
        if pair is None:
            return None
    a, b = pair
    common = _pairs_by_test_point(hist, a, b)
    if len(common) < config.min_points:
        return None
    q = np.array([pa.dynamic_pressure_pa for pa, _ in common])
    if np.unique(q).size < 2:
        return None
    f = np.array(
        [
            flutter_margin_of_modes(
                pa.frequency_hz, pa.damping_ratio, pb.frequency_hz, pb.damping_ratio
            )
            for pa, pb in common
        ]
    )
    fs = np.array([flutter_margin_std(pa, pb) for pa, pb in common])
    flags: list[str] = [
        fl for pa, pb in common for fl in (*point_quality(pa, quality), *point_quality(pb, quality))
    ]
    if not np.all(np.isfinite(f)):
        flags.append("undefined_margin")
        keep = np.isfinite(f)
        common = [c for c, k in zip(common, keep) if k]
        q, f, fs = q[keep], f[keep], fs[keep]
        if len(common) < config.min_points or np.unique(q).size < 2:
            return None
    ex = extrapolate_margin(q, f, fs, next_eas_m_s, config)
    last_a, last_b = common[-1]
    flags += ex.flags
    if len(common) < quality.few_points:
        flags.append("few_points")
    evidence: dict[str, object] = {
        "pair": [a, b],
        "pair_choice": how,
        **ex.evidence,
        "applicable": True,
    }
    alarm = None
    if ex.level is not None:
        alarm = Alarm(
            level=ex.level,
            kind="flutter_margin",
            mode=(a, b),
            airspeed_eas_m_s=last_a.airspeed_eas_m_s,
            time_ns=max(last_a.time_ns, last_b.time_ns),
            message=(
                f"modes {a}-{b}: Zimmerman-Weissenburger margin ({evidence['fit']} in q, "
                f"{len(common)} test points): "
                + "; ".join(ex.reasons)
                + f" (check speed {ex.check_eas_m_s:.1f} m/s EAS)"
            ),
            evidence=evidence,
            quality=tuple(dict.fromkeys(flags)),
        )
    return Assessment("flutter_margin", (a, b), alarm, evidence)
