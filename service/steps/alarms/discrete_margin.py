"""Discrete-time flutter margin (Matsuzaki-Torii): stability of the response's AR polynomial.

A subspace identification of a test point's response is a stochastic state-space (ARMA) model;
its autoregressive part has the characteristic polynomial ``P(z) = prod_k (z - z_k)`` over the
identified poles ``z_k = exp(lambda_k dt)`` of all its modes (each mode a conjugate pair). Jury's
stability criterion [2] asks, besides ``P(1) > 0`` and ``P(-1) > 0``, for the inner determinants
of ``X_{m-1} +/- Y_{m-1}`` to be positive (``X`` the lower-triangular Toeplitz matrix of
``1, a_1, ..., a_{m-2}``, ``Y`` the anti-triangular one of ``a_m, ..., a_2``, for
``P = z^m + a_1 z^{m-1} + ... + a_m``). Matsuzaki and Torii [1] take the one that vanishes when a
conjugate pair reaches the unit circle, normalised, as the flutter margin of a discrete-time
system:

    F_z = det(X_{m-1} - Y_{m-1}) / (1 - a_m)^2 = prod_{i<j} (1 - z_i z_j) / (1 - prod_i z_i)^2

(the product form is the Schur-Cohn analogue of Orlando's formula; tested against the
determinant). For stable poles F_z > 0; it is 0 exactly when a pair has ``|z| = 1``: at flutter,
whichever mode it is. It is the Zimmerman-Weissenburger margin's discrete counterpart, but needs
no pair: it is computed from every mode identified at all test points of the fit, so it applies
where the flutter partner cannot be identified (the BAH wing's mode 1). Like F, it is fitted in
dynamic pressure and extrapolated to zero (q_F, EAS, delta-method sigma; sigma_Fz from the
estimates' sigmas, central differences).

The sampling interval sets the scale of F_z (not its zero): it is fixed per assessment,
``dt = 1 / (4 f_max)`` with ``f_max`` the highest frequency among the modes used at the first test
point of the fit, so every test point of one fit is evaluated alike.

[1] Y. Matsuzaki, H. Torii: flutter margin of discrete-time (ARMA) models of the response,
    J. Aircraft (1990s); H. Torii, Y. Matsuzaki, "Flutter margin evaluation for discrete-time
    systems", J. Aircraft 38(1), 2001.
[2] E. I. Jury, Theory and Application of the z-Transform Method, Wiley, 1964 (inner
    determinants); E. I. Jury, Inners and Stability of Dynamic Systems, Wiley, 1974.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Collection, Sequence

import numpy as np
from numpy.typing import ArrayLike

from flutterwatch.service.config import DiscreteMarginConfig, QualityConfig
from flutterwatch.service.steps.alarms.margin_fit import extrapolate_margin
from flutterwatch.service.steps.alarms.threshold import point_quality
from flutterwatch.service.steps.alarms.types import Alarm, Assessment, ModePoint


def discrete_poles(frequency_hz: ArrayLike, damping_ratio: ArrayLike, dt_s: float) -> np.ndarray:
    """The conjugate pairs ``exp(lambda dt)`` of modes given by damped frequency [Hz] and zeta."""
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    z = np.atleast_1d(np.asarray(damping_ratio, dtype=float))
    wd = 2 * np.pi * f
    wn = wd / np.sqrt(1.0 - np.minimum(z**2, 1.0 - 1e-12))
    lam = -z * wn + 1j * wd
    p = np.exp(lam * dt_s)
    return np.concatenate([p, p.conj()])


def jury_inner_matrices(coefficients: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(X_{m-1}, Y_{m-1})`` of the monic polynomial ``[1, a_1, ..., a_m]``."""
    a = np.asarray(coefficients, dtype=float)
    m = a.size - 1
    k = m - 1
    x = np.zeros((k, k))
    y = np.zeros((k, k))
    for i in range(k):
        for j in range(k):
            if i >= j:
                x[i, j] = a[i - j]
            if i + j >= k - 1:
                y[i, j] = a[m - (i + j - (k - 1))]
    return x, y


def discrete_margin_of_poles(poles: ArrayLike) -> float:
    """``F_z`` of a set of poles (conjugate pairs) by the product form (see the module doc).

    One pair alone: ``1 - |z|^2`` (the inner determinant ``1 - a_2`` itself; normalised by
    ``(1 - a_2)^2`` it would not vanish at flutter)."""
    z = np.asarray(poles, dtype=complex)
    num = np.prod([1 - a * b for a, b in itertools.combinations(z, 2)])
    if z.size <= 2:
        return float(num.real)
    den = (1 - np.prod(z)) ** 2
    return float((num / den).real)


def discrete_margin_of_modes(
    frequency_hz: ArrayLike, damping_ratio: ArrayLike, dt_s: float
) -> float:
    return discrete_margin_of_poles(discrete_poles(frequency_hz, damping_ratio, dt_s))


def _margin_std(points: Sequence[ModePoint], dt_s: float) -> float:
    x = np.array([v for p in points for v in (p.frequency_hz, p.damping_ratio)])
    s = np.array([v for p in points for v in (p.frequency_hz_std, p.damping_ratio_std)])

    def fz(v: np.ndarray) -> float:
        return discrete_margin_of_modes(v[0::2], v[1::2], dt_s)

    var = 0.0
    for i in range(x.size):
        if not s[i] > 0:
            continue
        h = 1e-6 * max(abs(x[i]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        var += ((fz(xp) - fz(xm)) / (2 * h) * s[i]) ** 2
    return math.sqrt(var)


def check_discrete_margin(
    history: Sequence[Sequence[ModePoint]],
    next_eas_m_s: float | None,
    config: DiscreteMarginConfig,
    quality: QualityConfig,
    watched: Collection[int] = (),
) -> Assessment | None:
    """Assess F_z over the test points of the fit window (None if it cannot be evaluated: fewer
    than ``min_points`` test points, or no mode identified at all of them). ``watched``: the
    modes predicted to flutter, to which the margin (its alarm, its flutter estimate) belongs."""
    hist = list(history)[-config.window_points :] if config.window_points else list(history)
    if len(hist) < config.min_points:
        return None
    common = set.intersection(*({p.mode for p in tp if p.mode is not None} for tp in hist))
    if not common:
        return None
    modes = sorted(common)
    rows = [[next(p for p in tp if p.mode == m) for m in modes] for tp in hist]
    dt = 1.0 / (4.0 * max(p.frequency_hz for p in rows[0]))
    q = np.array([r[0].dynamic_pressure_pa for r in rows])
    if np.unique(q).size < 2:
        return None
    f = np.array(
        [
            discrete_margin_of_modes([p.frequency_hz for p in r], [p.damping_ratio for p in r], dt)
            for r in rows
        ]
    )
    fs = np.array([_margin_std(r, dt) for r in rows])
    ex = extrapolate_margin(q, f, fs, next_eas_m_s, config, name="F_z")
    flags = [fl for r in rows for p in r for fl in point_quality(p, quality)] + list(ex.flags)
    if len(rows) < quality.few_points:
        flags.append("few_points")
    evidence: dict[str, object] = {"modes": modes, "sample_interval_s": dt, **ex.evidence}
    level = ex.level if config.alarm else None
    # the margin is the mode's that heads for flutter: a mode predicted to flutter (the least
    # damped of them at the latest point), else the least damped mode
    heading = [p for p in rows[-1] if p.mode in watched] or list(rows[-1])
    last = min(heading, key=lambda p: p.damping_ratio)
    evidence["mode"] = last.mode
    alarm = None
    if level is not None:
        alarm = Alarm(
            level=level,
            kind="discrete_margin",
            mode=last.mode,
            airspeed_eas_m_s=last.airspeed_eas_m_s,
            time_ns=last.time_ns,
            message=(
                f"modes {'-'.join(map(str, modes))}: discrete-time flutter margin "
                f"({evidence['fit']} in q, {len(rows)} test points): "
                + "; ".join(ex.reasons)
                + f" (check speed {ex.check_eas_m_s:.1f} m/s EAS)"
            ),
            evidence=evidence,
            quality=tuple(dict.fromkeys(flags)),
        )
    return Assessment("discrete_margin", last.mode, alarm, evidence)
