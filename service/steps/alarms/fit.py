"""Weighted least-squares polynomial fits with a confidence band and level crossings.

Shared by the damping trend (damping vs EAS) and the flutter-margin extrapolation (F vs dynamic
pressure). The fit is done in a centred and scaled variable ``u = (x - x_c) / x_s`` for
conditioning; coefficients are reported in powers of ``x`` itself.

Weighted least squares [1, Sec. 15.4]: with ``A_ij = u_i^j``, ``W = diag(1 / sigma_i^2)``,
``c = (A^T W A)^-1 A^T W y`` and ``Cov(c) = (A^T W A)^-1``; the fitted mean at ``x`` has variance
``a(x)^T Cov a(x)``. When ``chi^2 / dof > 1`` the covariance may be inflated by that ratio (the
sigmas were too optimistic; the Birge ratio [2]).

[1] W. H. Press et al., Numerical Recipes, 3rd ed., Cambridge University Press, 2007.
[2] R. T. Birge, "The calculation of errors by the method of least squares", Phys. Rev. 40 (1932).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from flutterwatch.service.errors import DataError


@dataclass(frozen=True, slots=True)
class PolyFit:
    """A weighted polynomial fit ``y(x) = sum_j coefficients[j] x^j``.

    Attributes
    ----------
    degree : 1 (linear) or 2 (quadratic)
    coefficients : shape (degree + 1,), ascending powers of x
    covariance : shape (degree + 1, degree + 1), of ``coefficients`` (after any chi^2 scaling)
    chi2 : weighted sum of squared residuals
    dof : n_points - (degree + 1)
    scale : factor applied to the covariance (1, or chi2 / dof when inflated)
    x_center, x_scale : the fit's internal variable is ``u = (x - x_center) / x_scale``
    u_coefficients, u_covariance : the fit in ``u`` (used for well-conditioned evaluation)
    """

    degree: int
    coefficients: NDArray[np.float64]
    covariance: NDArray[np.float64]
    chi2: float
    dof: int
    scale: float
    x_center: float
    x_scale: float
    u_coefficients: NDArray[np.float64]
    u_covariance: NDArray[np.float64]

    @property
    def reduced_chi2(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    def _u(self, x: ArrayLike) -> NDArray[np.float64]:
        return (np.asarray(x, dtype=float) - self.x_center) / self.x_scale

    def predict(self, x: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Fitted mean and its standard deviation at ``x``, each of the shape of ``x``."""
        u = self._u(x)
        a = np.stack([u**j for j in range(self.degree + 1)], axis=-1)
        mean = a @ self.u_coefficients
        var = np.einsum("...i,ij,...j->...", a, self.u_covariance, a)
        return mean, np.sqrt(np.maximum(var, 0.0))

    def derivative(self, x: ArrayLike) -> NDArray[np.float64]:
        """d y / d x at ``x``."""
        return np.asarray(P.polyval(self._u(x), P.polyder(self.u_coefficients)) / self.x_scale)

    def first_crossing(self, level: float, x_from: float) -> float | None:
        """Smallest ``x >= x_from`` with ``mean(x) <= level``; ``x_from`` if already there.

        None when the fitted mean stays above ``level`` for every ``x >= x_from``.
        """
        m0 = float(self.predict(x_from)[0])
        if m0 <= level:
            return float(x_from)
        shifted = self.u_coefficients.copy()
        shifted[0] -= level
        u0 = float(self._u(x_from))
        roots = P.polyroots(shifted)
        real = sorted(
            float(r.real)
            for r in roots
            if abs(r.imag) <= 1e-9 * max(1.0, abs(r.real)) and r.real > u0
        )
        if not real:
            return None
        return float(real[0] * self.x_scale + self.x_center)

    def crossing_std(self, x_cross: float) -> float:
        """Delta-method standard deviation of a crossing abscissa: ``sigma_y / |dy/dx|``."""
        slope = abs(float(self.derivative(x_cross)))
        sd = float(self.predict(x_cross)[1])
        return sd / slope if slope > 0 else math.inf

    def first_band_crossing(
        self, level: float, z: float, x_from: float, x_to: float, n_grid: int = 256
    ) -> float | None:
        """Smallest ``x`` in ``[x_from, x_to]`` where ``mean - z * std <= level``, or None."""
        if x_to < x_from:
            return None
        grid = np.linspace(x_from, x_to, n_grid + 1)
        mean, sd = self.predict(grid)
        lower = mean - z * sd - level
        below = np.flatnonzero(lower <= 0)
        if below.size == 0:
            return None
        k = int(below[0])
        if k == 0:
            return float(x_from)

        def g(x: float) -> float:
            m, s = self.predict(x)
            return float(m - z * s - level)

        return float(brentq(g, grid[k - 1], grid[k], xtol=1e-9 * max(1.0, abs(grid[k]))))


def weighted_polyfit(
    x: ArrayLike, y: ArrayLike, sigma: ArrayLike, degree: int, scale_by_chi2: bool = True
) -> PolyFit:
    """Weighted (1/sigma^2) least-squares polynomial of ``degree`` through points ``(x, y)``.

    Parameters
    ----------
    x, y, sigma : shape (n,); sigma > 0 and finite; needs n >= degree + 1 distinct x
    degree : 1 or 2
    scale_by_chi2 : inflate the covariance by chi^2/dof when that exceeds 1 (needs dof > 0)
    """
    xa = np.asarray(x, dtype=float).ravel()
    ya = np.asarray(y, dtype=float).ravel()
    sa = np.asarray(sigma, dtype=float).ravel()
    if degree not in (1, 2):
        raise DataError(f"degree must be 1 or 2, got {degree!r}")
    if not (xa.shape == ya.shape == sa.shape):
        raise DataError(f"x, y, sigma must have one shape, got {xa.shape}, {ya.shape}, {sa.shape}")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise DataError("x and y must be finite")
    if not np.all((sa > 0) & np.isfinite(sa)):
        raise DataError(f"sigma must be finite and > 0, got {sa.tolist()}")
    if np.unique(xa).size < degree + 1:
        raise DataError(
            f"a degree-{degree} fit needs >= {degree + 1} distinct x, got {np.unique(xa).size}"
        )
    xc = float(np.mean(xa))
    xs = float(np.max(np.abs(xa - xc)))
    xs = xs if xs > 0 else 1.0
    u = (xa - xc) / xs
    a = np.stack([u**j for j in range(degree + 1)], axis=-1)
    w = 1.0 / sa
    aw, yw = a * w[:, None], ya * w
    q, r = np.linalg.qr(aw)
    cu = np.linalg.solve(r, q.T @ yw)
    rinv = np.linalg.inv(r)
    cov_u = rinv @ rinv.T
    resid = yw - aw @ cu
    chi2 = float(resid @ resid)
    dof = xa.size - (degree + 1)
    scale = 1.0
    if scale_by_chi2 and dof > 0 and chi2 / dof > 1.0:
        scale = chi2 / dof
    cov_u = cov_u * scale
    # u = (x - xc) / xs  ->  powers of x: column j of T is the x-polynomial of u^j
    t = np.zeros((degree + 1, degree + 1))
    base = np.array([-xc / xs, 1.0 / xs])
    for j in range(degree + 1):
        pj = P.polypow(base, j) if j > 0 else np.array([1.0])
        t[: pj.size, j] = pj
    return PolyFit(
        degree=degree,
        coefficients=t @ cu,
        covariance=t @ cov_u @ t.T,
        chi2=chi2,
        dof=dof,
        scale=scale,
        x_center=xc,
        x_scale=xs,
        u_coefficients=cu,
        u_covariance=cov_u,
    )


def fit_auto(
    x: ArrayLike,
    y: ArrayLike,
    sigma: ArrayLike,
    fit: str,
    quadratic_min_points: int,
    quadratic_significance: float,
    scale_by_chi2: bool = True,
) -> PolyFit:
    """Linear or quadratic fit as configured (``fit`` = "linear", "quadratic" or "auto").

    "auto": quadratic from ``quadratic_min_points`` distinct x on, kept only if its curvature is
    significant, ``|c_2| > quadratic_significance * sigma(c_2)`` (a Wald test on the quadratic
    coefficient); otherwise linear. A quadratic needs 3 distinct x: with 2, the fit is linear.
    """
    n_distinct = int(np.unique(np.asarray(x, dtype=float)).size)
    if fit == "linear" or n_distinct < 3:
        return weighted_polyfit(x, y, sigma, 1, scale_by_chi2)
    if fit == "quadratic":
        return weighted_polyfit(x, y, sigma, 2, scale_by_chi2)
    if n_distinct < quadratic_min_points:
        return weighted_polyfit(x, y, sigma, 1, scale_by_chi2)
    quad = weighted_polyfit(x, y, sigma, 2, scale_by_chi2)
    c2, sd2 = abs(float(quad.u_coefficients[2])), math.sqrt(float(quad.u_covariance[2, 2]))
    if c2 > quadratic_significance * sd2:
        return quad
    return weighted_polyfit(x, y, sigma, 1, scale_by_chi2)
