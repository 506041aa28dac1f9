"""Vertical atmospheric turbulence: Dryden and von Kármán spectra and shaping filters.

Conventions
-----------
``omega`` is the temporal circular frequency [rad/s] seen by an aircraft flying at true airspeed
``V`` through frozen turbulence (Taylor's hypothesis, spatial frequency ``Omega = omega / V``).
Every PSD here is **one-sided in omega**: ``integral_0^inf Phi_w(omega) d omega = sigma_w^2``
(units (length/time)^2 per rad/s).  A one-sided PSD per Hz, as ``scipy.signal.welch`` returns,
is ``2 pi Phi_w(2 pi f)``.

Spectra, MIL-F-8785C [1] (scale length ``L`` in that document's convention, e.g. 1750 ft above
2000 ft altitude for Dryden, 2500 ft for von Kármán), ``x = L omega / V``::

    Dryden      Phi_w = sigma^2 L/(pi V) (1 + 3 x^2) / (1 + x^2)^2                          [1, Eq. Dryden w]
    von Kármán  Phi_w = sigma^2 L/(pi V) (1 + 8/3 (a x)^2) / (1 + (a x)^2)^(11/6)           [1]
                a = Gamma(1/3) / (sqrt(pi) Gamma(5/6)) = 1.33899 (the "1.339" of [1]; exact
                value used so that the spectrum integrates to sigma^2)

Shaping filters, driven by unit-intensity continuous white noise ``n(t)``
(``E[n(t) n(t')] = delta(t - t')``), whose output ``w`` then has the one-sided PSD
``|H(i omega)|^2 / pi``.  With ``T = L / V``::

    Dryden      H(s) = sigma sqrt(T) (1 + sqrt(3) T s) / (1 + T s)^2                          [2]
    von Kármán  H(s) = sigma sqrt(T) (1 + 2.7478 T s + 0.3398 T^2 s^2)
                       / (1 + 2.9958 T s + 1.9754 T^2 s^2 + 0.1539 T^3 s^3)                   [2]

The Dryden filter is exact.  The von Kármán filter is the rational approximation of
MIL-HDBK-1797 [2] (written there with ``sqrt(2 L_w / (pi V))`` and ``2 L_w / V`` because that
handbook's vertical scale ``L_w`` is half of MIL-F-8785C's; the factor ``sqrt(pi)`` here comes from
the delta-correlated white-noise convention).  Its PSD stays close to the exact von Kármán
spectrum for ``x <= 3`` (1.6 %) and within 5 % for ``x <= 10``, and falls off as ``x^-2`` instead of
``x^-5/3`` above; its variance is 0.962 sigma^2 (both checked in the tests).

Filters are state-space triples in observable canonical form, ``x' = a x + b n``, ``w = c x``
with ``c = [1, 0, ...]``: the first state *is* the gust velocity, so it stays continuous when the
airspeed (hence ``T``) changes between test points.

References
----------
[1] MIL-F-8785C, Military Specification: Flying Qualities of Piloted Airplanes, 1980, §3.7.
[2] MIL-HDBK-1797, Flying Qualities of Piloted Aircraft, 1997, Appendix, §4.9.1 (transfer
    functions of the Dryden and von Kármán forms).
[3] C. F. Van Loan, "Computing integrals involving the matrix exponential", IEEE Trans. Automatic
    Control 23(3), 1978, 395-404 (discrete noise covariance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from flutterwatch.predictor.errors import ComputationError, ConfigError

TurbulenceKind = Literal["dryden", "von_karman"]

#: von Kármán constant a = Gamma(1/3) / (sqrt(pi) Gamma(5/6)) (MIL-F-8785C rounds it to 1.339)
VON_KARMAN_A = math.gamma(1.0 / 3.0) / (math.sqrt(math.pi) * math.gamma(5.0 / 6.0))

# MIL-HDBK-1797 rational approximation of the von Kármán vertical spectrum, in powers of T s
_VK_NUM = (1.0, 2.7478, 0.3398)
_VK_DEN = (1.0, 2.9958, 1.9754, 0.1539)


def _check_positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _check_intensity(sigma_w: float) -> float:
    v = float(sigma_w)
    if not (math.isfinite(v) and v >= 0.0):
        raise ConfigError(f"sigma_w must be a finite number >= 0, got {sigma_w!r}")
    return v


def dryden_psd(
    omega: ArrayLike, sigma_w: float, scale_length: float, airspeed: float
) -> NDArray[np.float64]:
    """One-sided Dryden vertical-gust PSD at temporal frequencies ``omega`` [rad/s].

    Parameters
    ----------
    omega : array (...,) [rad/s], >= 0
    sigma_w : RMS gust velocity [length/time]
    scale_length : Dryden scale length ``L_w`` of MIL-F-8785C [length]
    airspeed : true airspeed ``V`` [length/time]

    Returns
    -------
    array (...,) [(length/time)^2 / (rad/s)], ``sigma^2 L/(pi V) (1+3x^2)/(1+x^2)^2``, x = L w / V
    """
    s = _check_intensity(sigma_w)
    L = _check_positive("scale_length", scale_length)
    V = _check_positive("airspeed", airspeed)
    x2 = (L * np.asarray(omega, dtype=float) / V) ** 2
    return s**2 * L / (math.pi * V) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2


def von_karman_psd(
    omega: ArrayLike, sigma_w: float, scale_length: float, airspeed: float
) -> NDArray[np.float64]:
    """One-sided exact von Kármán vertical-gust PSD at ``omega`` [rad/s] (MIL-F-8785C form).

    ``sigma^2 L/(pi V) (1 + 8/3 (a x)^2) / (1 + (a x)^2)^(11/6)``, ``x = L omega / V``,
    ``a = VON_KARMAN_A``; parameters as :func:`dryden_psd` (``L`` the von Kármán scale length).
    """
    s = _check_intensity(sigma_w)
    L = _check_positive("scale_length", scale_length)
    V = _check_positive("airspeed", airspeed)
    ax2 = (VON_KARMAN_A * L * np.asarray(omega, dtype=float) / V) ** 2
    return s**2 * L / (math.pi * V) * (1.0 + 8.0 / 3.0 * ax2) / (1.0 + ax2) ** (11.0 / 6.0)


@dataclass(frozen=True, slots=True)
class GustFilter:
    """Continuous shaping filter ``x' = a x + b n``, ``w = c x`` (unit white noise ``n``).

    Attributes
    ----------
    a : (g, g) [1/s]
    b : (g,) input column for unit-intensity white noise
    c : (g,) output row (``[1, 0, ...]``: the first state is the gust velocity)
    kind, sigma_w [length/time], scale_length [length], airspeed [length/time]
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    kind: TurbulenceKind
    sigma_w: float
    scale_length: float
    airspeed: float

    @property
    def order(self) -> int:
        return int(self.a.shape[0])

    def psd(self, omega: ArrayLike) -> NDArray[np.float64]:
        """One-sided PSD ``|H(i omega)|^2 / pi`` of the filter output at ``omega`` [rad/s]."""
        w = np.asarray(omega, dtype=float)
        num, den = scipy.signal.ss2tf(self.a, self.b[:, None], self.c[None, :], np.zeros((1, 1)))
        s = 1j * w
        h = np.polyval(num[0], s) / np.polyval(den, s)
        return np.abs(h) ** 2 / math.pi

    def stationary_covariance(self) -> NDArray[np.float64]:
        """State covariance ``P`` of the stationary process: ``a P + P a^T + b b^T = 0``."""
        p = scipy.linalg.solve_continuous_lyapunov(self.a, -np.outer(self.b, self.b))
        return 0.5 * (p + p.T)

    def variance(self) -> float:
        """Stationary variance of the gust velocity [(length/time)^2]."""
        return float(self.c @ self.stationary_covariance() @ self.c)


def _observable_form(num: tuple[float, ...], den: tuple[float, ...], t: float, gain: float):
    """Observable canonical (a, b, c) of ``gain * N(T s) / D(T s)`` (powers ascending)."""
    g = len(den) - 1
    lead = den[-1] * t**g  # coefficient of s^g
    # monic denominator s^g + d1 s^(g-1) + ... + dg, numerator b1 s^(g-1) + ... + bg
    d = [den[g - k] * t ** (g - k) / lead for k in range(1, g + 1)]
    nfull = list(num) + [0.0] * (g - len(num))
    bcoef = [gain * nfull[g - k] * t ** (g - k) / lead for k in range(1, g + 1)]
    a = np.zeros((g, g))
    a[:, 0] = -np.asarray(d)
    a[: g - 1, 1:] = np.eye(g - 1)
    c = np.zeros(g)
    c[0] = 1.0
    return a, np.asarray(bcoef), c


def dryden_filter(sigma_w: float, scale_length: float, airspeed: float) -> GustFilter:
    """Exact Dryden shaping filter ``sigma sqrt(T) (1 + sqrt(3) T s)/(1 + T s)^2``, T = L/V [2]."""
    s = _check_intensity(sigma_w)
    L = _check_positive("scale_length", scale_length)
    V = _check_positive("airspeed", airspeed)
    t = L / V
    a, b, c = _observable_form((1.0, math.sqrt(3.0)), (1.0, 2.0, 1.0), t, s * math.sqrt(t))
    return GustFilter(a, b, c, "dryden", s, L, V)


def von_karman_filter(sigma_w: float, scale_length: float, airspeed: float) -> GustFilter:
    """MIL-HDBK-1797 third-order rational approximation of the von Kármán filter [2]."""
    s = _check_intensity(sigma_w)
    L = _check_positive("scale_length", scale_length)
    V = _check_positive("airspeed", airspeed)
    t = L / V
    a, b, c = _observable_form(_VK_NUM, _VK_DEN, t, s * math.sqrt(t))
    return GustFilter(a, b, c, "von_karman", s, L, V)


@dataclass(frozen=True, slots=True)
class Turbulence:
    """Turbulence of a flight: spectrum kind, intensity and scale length (airspeed-independent).

    Attributes
    ----------
    kind : "dryden" or "von_karman"
    sigma_w : RMS vertical gust velocity [length/time], >= 0
    scale_length : scale length L_w (MIL-F-8785C convention) [length], > 0
    """

    kind: TurbulenceKind
    sigma_w: float
    scale_length: float

    def __post_init__(self) -> None:
        if self.kind not in ("dryden", "von_karman"):
            raise ConfigError(
                f"turbulence kind must be 'dryden' or 'von_karman', got {self.kind!r}"
            )
        _check_intensity(self.sigma_w)
        _check_positive("scale_length", self.scale_length)

    def filter(self, airspeed: float) -> GustFilter:
        """The shaping filter at true airspeed ``airspeed`` [length/time]."""
        make = dryden_filter if self.kind == "dryden" else von_karman_filter
        return make(self.sigma_w, self.scale_length, airspeed)

    def psd(self, omega: ArrayLike, airspeed: float) -> NDArray[np.float64]:
        """The analytic one-sided spectrum (exact Dryden or exact von Kármán) [rad/s]."""
        spectrum = dryden_psd if self.kind == "dryden" else von_karman_psd
        return spectrum(omega, self.sigma_w, self.scale_length, airspeed)


def discrete_noise(
    a: NDArray[np.float64], g: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact discretisation of ``x' = a x + g n`` (unit white noise ``n``) over ``dt`` [s].

    Returns ``(phi, q)`` with ``phi = expm(a dt)`` and
    ``q = integral_0^dt expm(a s) g g^T expm(a^T s) ds``, by Van Loan's method [3]:
    ``expm([[-a, g g^T], [0, a^T]] dt) = [[., M12], [0, M22]]``, ``phi = M22^T``, ``q = phi M12``.

    Parameters
    ----------
    a : (n, n); g : (n,) or (n, p); dt : > 0
    """
    n = a.shape[0]
    gg = np.atleast_2d(np.asarray(g, dtype=float).reshape(n, -1))
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = gg @ gg.T
    m[n:, n:] = a.T
    e = scipy.linalg.expm(m * dt)
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]
    return phi, 0.5 * (q + q.T)


def covariance_factor(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """A factor ``s`` with ``s s^T = q`` of a symmetric positive semi-definite ``q``.

    Uses the symmetric eigendecomposition (``q`` is often numerically rank deficient, which a
    Cholesky factorisation rejects); eigenvalues below ``-1e-6 max|eig|`` raise ComputationError.
    The bound allows for the rounding of a Lyapunov or Van Loan solution of a stiff system
    (relative errors ~ cond * eps: -1e-8 seen on a 122-state aeroelastic model) while still
    catching a covariance that is really indefinite.
    """
    lam, v = np.linalg.eigh(0.5 * (q + q.T))
    top = float(np.max(np.abs(lam))) if lam.size else 0.0
    if lam.size and lam.min() < -1e-6 * max(top, np.finfo(float).tiny):
        raise ComputationError(
            f"covariance is not positive semi-definite: smallest eigenvalue {lam.min():.3e} "
            f"against largest {top:.3e}"
        )
    return v * np.sqrt(np.clip(lam, 0.0, None))


def gust_series(
    gust_filter: GustFilter,
    n_samples: int,
    fs_hz: float,
    rng: np.random.Generator,
    *,
    stationary_start: bool = True,
) -> NDArray[np.float64]:
    """Samples of the gust velocity ``w(k / fs)``, ``k = 0 .. n_samples-1`` [length/time].

    Exact in distribution: the filter state is propagated with ``phi = expm(a dt)`` and discrete
    noise of covariance ``q`` (:func:`discrete_noise`), so the sampled sequence has exactly the
    autocorrelation of the continuous filter output at lags ``k dt`` (its PSD is the continuous
    one folded about the Nyquist frequency: no anti-alias filter is implied).

    Parameters
    ----------
    gust_filter : the shaping filter
    n_samples : >= 0
    fs_hz : sample rate [Hz]
    rng : numpy Generator (the only source of randomness)
    stationary_start : draw the initial state from the stationary covariance (default) instead of 0

    Returns
    -------
    array (n_samples,)
    """
    if int(n_samples) != n_samples or n_samples < 0:
        raise ConfigError(f"n_samples must be an integer >= 0, got {n_samples!r}")
    fs = _check_positive("fs_hz", fs_hz)
    phi, q = discrete_noise(gust_filter.a, gust_filter.b, 1.0 / fs)
    s = covariance_factor(q)
    g = gust_filter.order
    if stationary_start:
        x = covariance_factor(gust_filter.stationary_covariance()) @ rng.standard_normal(g)
    else:
        x = np.zeros(g)
    drive = rng.standard_normal((int(n_samples), g)) @ s.T
    out = np.empty(int(n_samples))
    c = gust_filter.c
    for k in range(int(n_samples)):
        out[k] = c @ x
        x = phi @ x + drive[k]
    return out
