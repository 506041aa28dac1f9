"""Dryden / von Kármán spectra, shaping filters and gust series (analytic and statistical tiers)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal
import scipy.stats

from flutterwatch.predictor.errors import ConfigError
from flutterwatch.simulator.turbulence import (
    VON_KARMAN_A,
    Turbulence,
    discrete_noise,
    dryden_filter,
    dryden_psd,
    gust_series,
    von_karman_filter,
    von_karman_psd,
)

SIGMA, L, V = 2.0, 100.0, 200.0  # ft/s, ft, ft/s: T = L/V = 0.5 s


def test_von_karman_constant_is_mil_f_8785c_value():
    # MIL-F-8785C prints a = 1.339 (rounded); ours is exact Gamma(1/3)/(sqrt(pi) Gamma(5/6))
    assert abs(VON_KARMAN_A - 1.339) < 5e-4


@pytest.mark.parametrize("psd", [dryden_psd, von_karman_psd])
def test_spectra_integrate_to_variance(psd):
    # one-sided in omega: integral_0^inf Phi d omega = sigma^2 (quadrature error << 1e-7)
    val, _ = scipy.integrate.quad(lambda w: psd(w, SIGMA, L, V), 0, np.inf, limit=200)
    assert val == pytest.approx(SIGMA**2, rel=1e-7)


def test_dryden_filter_is_exact():
    f = dryden_filter(SIGMA, L, V)
    w = np.logspace(-3, 3, 50)
    # |H|^2/pi against the closed form: only rounding differs
    np.testing.assert_allclose(f.psd(w), dryden_psd(w, SIGMA, L, V), rtol=1e-12)
    assert f.variance() == pytest.approx(SIGMA**2, rel=1e-12)
    assert f.c[0] == 1.0 and np.all(f.c[1:] == 0)  # first state is the gust velocity


def test_von_karman_rational_approximation_accuracy():
    # Properties of the MIL-HDBK-1797 coefficients (a wrong digit in any of them breaks these):
    # within 1.6 % of the exact spectrum for L w / V <= 3 and 5 % for <= 10.
    f = von_karman_filter(SIGMA, L, V)
    x = np.logspace(-3, 1, 400)
    w = x * V / L
    ratio = f.psd(w) / von_karman_psd(w, SIGMA, L, V)
    assert np.all(np.abs(ratio[x <= 3] - 1) < 0.016)
    assert np.all(np.abs(ratio - 1) < 0.05)
    # at low frequency both are sigma^2 L / (pi V): the approximation's DC gain is exact
    assert ratio[0] == pytest.approx(1.0, abs=1e-5)
    # its variance: Lyapunov equation against quadrature of |H|^2/pi (independent methods)
    q, _ = scipy.integrate.quad(lambda w: float(f.psd(w)), 0, np.inf, limit=400)
    assert f.variance() == pytest.approx(q, rel=1e-7)
    assert f.variance() / SIGMA**2 == pytest.approx(0.962, abs=1e-3)


def test_discrete_noise_matches_quadrature():
    f = dryden_filter(SIGMA, L, V)
    dt = 0.05
    phi, q = discrete_noise(f.a, f.b, dt)
    np.testing.assert_allclose(phi, scipy.linalg.expm(f.a * dt), rtol=1e-13, atol=1e-15)

    def integrand(s, i, j):
        e = scipy.linalg.expm(f.a * s) @ f.b
        return e[i] * e[j]

    for i in range(2):
        for j in range(2):
            ref, _ = scipy.integrate.quad(integrand, 0, dt, args=(i, j), epsabs=1e-14)
            assert q[i, j] == pytest.approx(ref, rel=1e-9, abs=1e-14)


def _welch_check(series, fs, nperseg, reference_one_sided_hz, f_max):
    """PSD of ``series`` (Welch, Hann, no overlap) against the folded analytic reference.

    Tolerances from the estimator's distribution: each bin of an average of K independent Hann
    periodograms of a Gaussian process is P chi^2_{2K} / (2K) (segments >> correlation time).
    (1) per bin, Bonferroni over M bins at total level 1e-4 (valid whatever the bin correlation);
    (2) the mean ratio over the M bins of a sub-band has variance (1/(K M)) (1 + 2 (4/9) + 2/36)
        for Hann (periodogram correlation rho^2 = 4/9 with the adjacent bin, 1/36 two bins
        away), and must lie within 4 standard deviations of 1.
    """
    f, p = scipy.signal.welch(
        series, fs=fs, window="hann", nperseg=nperseg, noverlap=0, detrend=False
    )
    k_avg = series.size // nperseg
    sel = (np.arange(f.size) >= 3) & (f <= f_max)  # bins 0-2 see the window's DC leakage
    fb, ratio = f[sel], p[sel] / reference_one_sided_hz(f[sel])
    m = ratio.size
    lo = scipy.stats.chi2.ppf(0.5e-4 / m, 2 * k_avg) / (2 * k_avg)
    hi = scipy.stats.chi2.ppf(1 - 0.5e-4 / m, 2 * k_avg) / (2 * k_avg)
    assert np.all((ratio > lo) & (ratio < hi)), (ratio.min(), ratio.max(), lo, hi)
    edges = np.geomspace(fb[0], fb[-1] * 1.0001, 5)
    for a, b in itertools.pairwise(edges):
        r = ratio[(fb >= a) & (fb < b)]
        sd = math.sqrt((1 + 8 / 9 + 1 / 18) / (k_avg * r.size))
        assert abs(r.mean() - 1) < 4 * sd, (a, b, r.mean(), sd)


def _folded(phi_one_sided_omega, fs):
    """One-sided PSD per Hz of the sampled process: sum_k P(|f + k fs|) (Poisson summation)."""
    k = np.arange(-4000, 4001)

    def ref(f):
        ff = np.abs(f[:, None] + k[None, :] * fs)
        return (2 * np.pi * phi_one_sided_omega(2 * np.pi * ff)).sum(axis=1)

    return ref


@pytest.mark.parametrize("kind", ["dryden", "von_karman"])
def test_gust_series_has_requested_spectrum(kind):
    fs, nperseg, k_avg = 8.0, 1024, 200  # resolution 7.8 mHz << corner V/(2 pi L) = 0.32 Hz
    turb = Turbulence(kind, SIGMA, L)
    filt = turb.filter(V)
    x = gust_series(filt, nperseg * k_avg, fs, np.random.default_rng(11))
    # Dryden: the exact spectrum; von Kármán: the spectrum the rational filter realises (its
    # distance to the exact von Kármán spectrum is the separate accuracy test above)
    phi = (lambda w: dryden_psd(w, SIGMA, L, V)) if kind == "dryden" else filt.psd
    _welch_check(x, fs, nperseg, _folded(phi, fs), f_max=3.0)
    # the variance of the series: K_eff ~ N dt / (2 T) ~ 1e5 independent samples -> ~1 % sd
    assert x.var() == pytest.approx(filt.variance(), rel=0.06)


def test_gust_series_is_reproducible_and_seeded():
    f = dryden_filter(SIGMA, L, V)
    a = gust_series(f, 1000, 20.0, np.random.default_rng(3))
    b = gust_series(f, 1000, 20.0, np.random.default_rng(3))
    c = gust_series(f, 1000, 20.0, np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: dryden_filter(-1.0, L, V), "sigma_w must be"),
        (lambda: dryden_filter(SIGMA, 0.0, V), "scale_length must be"),
        (lambda: von_karman_filter(SIGMA, L, float("nan")), "airspeed must be"),
        (lambda: Turbulence("kaimal", SIGMA, L), "turbulence kind"),
        (
            lambda: gust_series(dryden_filter(SIGMA, L, V), -3, 10.0, np.random.default_rng()),
            "n_samples",
        ),
    ],
)
def test_turbulence_errors(call, match):
    with pytest.raises(ConfigError, match=match):
        call()
