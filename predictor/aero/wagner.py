"""Wagner-function approximations and the Theodorsen function.

Eq. (10): Phi(s) = 1 - sum_n alpha_n exp(-beta_n s),  s = V t / b.
Eq. (11): its Fourier transform gives C(k) ~ 1 - sum_n alpha_n / (1 - i beta_n / k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, special

from flutterwatch.predictor.errors import ComputationError


def theodorsen(k: ArrayLike) -> NDArray[np.complex128]:
    """Exact incompressible Theodorsen function C(k) = H1(2)(k) / (H1(2)(k) + i H0(2)(k)), k > 0."""
    k = np.asarray(k, dtype=float)
    h1 = special.hankel2(1, k)
    h0 = special.hankel2(0, k)
    return h1 / (h1 + 1j * h0)


def wagner_c(k: ArrayLike, alpha: ArrayLike, beta: ArrayLike) -> NDArray[np.complex128]:
    """C(k) implied by an exponential Wagner approximation, Eq. (11)."""
    k = np.asarray(k, dtype=float)[..., None]
    a = np.asarray(alpha, dtype=float)
    b = np.asarray(beta, dtype=float)
    return 1.0 - np.sum(a / (1.0 - 1j * b / k), axis=-1)


def wagner_phi(s: ArrayLike, alpha: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
    """Phi(s) of Eq. (10), s = V t / b (semichords travelled)."""
    s = np.asarray(s, dtype=float)[..., None]
    return 1.0 - np.sum(np.asarray(alpha) * np.exp(-np.asarray(beta) * s), axis=-1)


@dataclass(frozen=True, slots=True)
class WagnerFit:
    alpha: tuple[float, ...]
    beta: tuple[float, ...]
    name: str
    max_error: float  # max |C_fit(k) - C(k)| over the fitted points


def _basis(k: NDArray, beta: NDArray) -> NDArray:
    # columns: d C / d alpha_n = -1 / (1 - i beta_n / k)
    return -1.0 / (1.0 - 1j * beta[None, :] / k[:, None])


def _alpha_for(beta: NDArray, k: NDArray, c: NDArray, w: NDArray, c_inf: float | None) -> NDArray:
    """Linear least squares for alpha given beta (variable projection), optional sum constraint."""
    g = _basis(k, beta) * w[:, None]
    y = (c - 1.0) * w
    a_mat = np.vstack([g.real, g.imag])
    rhs = np.concatenate([y.real, y.imag])
    if c_inf is None:
        return np.linalg.lstsq(a_mat, rhs, rcond=None)[0]
    # sum(alpha) = 1 - C(inf): eliminate the last alpha
    s = 1.0 - c_inf
    a_red = a_mat[:, :-1] - a_mat[:, -1:]
    r_red = rhs - a_mat[:, -1] * s
    head = np.linalg.lstsq(a_red, r_red, rcond=None)[0] if a_red.shape[1] else np.zeros(0)
    return np.append(head, s - head.sum())


def fit_wagner(
    terms: int,
    k: ArrayLike | None = None,
    c: ArrayLike | None = None,
) -> WagnerFit:
    """Fit alpha_n, beta_n of Eq. (10) to C(k) through Eq. (11).

    Without ``k``/``c`` the exact incompressible Theodorsen function is fitted on
    k in [1e-3, 10] (log-spaced, 240 points) with sum(alpha) = 1/2 imposed (Phi(0) = 1/2, the
    exact Wagner initial value); with a table (e.g. compressible C(k) at a Mach number) it is fitted
    as given, unconstrained. The error measure is |C_fit - C| weighted uniformly; beta > 0 via a
    log parameterisation; several starts, the best kept.
    """
    if k is None:
        kk = np.logspace(-3, 1, 240)
        cc = theodorsen(kk)
        c_inf: float | None = 0.5
        name = f"{terms}-term fit to the exact Theodorsen function (Eq. 11)"
    else:
        kk = np.asarray(k, dtype=float)
        cc = np.asarray(c, dtype=complex)
        c_inf = None
        name = f"{terms}-term fit to tabulated C(k) (Eq. 11)"
    w = np.ones_like(kk)

    def resid(logb: NDArray) -> NDArray:
        b = np.exp(logb)
        a = _alpha_for(b, kk, cc, w, c_inf)
        r = wagner_c(kk, a, b) - cc
        return np.concatenate([r.real, r.imag])

    best = None
    rng = np.random.default_rng(12345)
    lo, hi = np.log(max(kk.min(), 1e-4) * 0.5), np.log(kk.max() * 2.0)
    starts = [np.linspace(lo + 0.2 * (hi - lo), hi - 0.3 * (hi - lo), terms)]
    starts += [np.sort(rng.uniform(lo, hi, terms)) for _ in range(7)]
    for x0 in starts:
        sol = optimize.least_squares(
            resid, x0, bounds=(lo - 4.0, hi + 4.0), method="trf", max_nfev=3000
        )
        cost = float(np.sum(sol.fun**2))
        if best is None or cost < best[0]:
            best = (cost, sol.x)
    assert best is not None
    b = np.exp(best[1])
    a = _alpha_for(b, kk, cc, w, c_inf)
    order = np.argsort(b)
    a, b = a[order], b[order]
    if not np.all(np.isfinite(a)) or np.any(b <= 0):
        raise ComputationError(f"Wagner fit with {terms} terms failed (non-finite coefficients)")
    err = float(np.max(np.abs(wagner_c(kk, a, b) - cc)))
    return WagnerFit(tuple(map(float, a)), tuple(map(float, b)), name, err)
