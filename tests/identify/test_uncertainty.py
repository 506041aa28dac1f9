"""Uncertainty: the jackknife formula on a statistic with a known variance, and calibration."""

import numpy as np
import pytest

from flutterwatch.identify.ssi import identify
from flutterwatch.identify.uncertainty import jackknife_std
from tests.identify.synthetic import simulate_modal


def test_jackknife_of_a_weighted_mean_is_the_standard_error():
    """For the mean of groups of unequal size the formula is exact: d_j = w_j (m - x_j)/(1 - w_j)."""
    rng = np.random.default_rng(0)
    n_j = rng.integers(50, 150, size=12)
    data = [rng.standard_normal(k) for k in n_j]
    x = np.concatenate(data)
    w = n_j / n_j.sum()
    loo = np.array([np.concatenate(data[:j] + data[j + 1 :]).mean() for j in range(12)])
    got = jackknife_std(loo - x.mean(), w)
    # analytic: var(mean) estimated from group means, var(x_j) ~ s^2 / n_j
    gm = np.array([d.mean() for d in data])
    want = np.sqrt(np.sum(w * (gm - x.mean()) ** 2) / (12 - 1))
    assert got == pytest.approx(want, rel=1e-12)
    # equal groups: the classical jackknife (n-1)/n sum d^2
    d = rng.standard_normal(10)
    assert jackknife_std(d, np.full(10, 0.1)) == pytest.approx(np.sqrt(0.9 * np.sum(d**2)))
    assert np.isnan(jackknife_std(d[:1], np.ones(1)))


@pytest.mark.slow
def test_two_sigma_intervals_cover_the_truth_in_90_percent_of_trials():
    """60 seeds of a 2-mode, 3-channel system, 300 s each: |estimate - truth| <= 2 sigma.

    With 15 sub-blocks the standardised error is ~ Student t with 14 degrees of freedom, for which
    P(|t| <= 2) = 0.935; the requirement is >= 90 %. The test also bounds the mean standardised
    error (bias) by 0.5 and its spread to [0.7, 1.4] (a sigma inflated to pass coverage fails).
    """
    fn, zeta = np.array([5.0, 12.0]), np.array([0.02, 0.01])
    shapes = [[1.0, 0.5], [0.7, -0.8], [-0.5, 1.0]]
    z_f, z_z = [], []
    for seed in range(60):
        y, truth = simulate_modal(fn, zeta, shapes, 100.0, 300.0, seed=1000 + seed)
        modes = identify(y, 100.0, band=(1.0, 20.0)).modes
        for k in range(2):
            hits = [m for m in modes if abs(m.frequency_hz - truth.frequency_hz[k]) < 0.3]
            assert len(hits) == 1, (seed, [m.frequency_hz for m in modes])
            m = hits[0]
            z_f.append((m.frequency_hz - truth.frequency_hz[k]) / m.frequency_hz_std)
            z_z.append((m.damping_ratio - zeta[k]) / m.damping_ratio_std)
    for z in (np.array(z_f), np.array(z_z)):
        assert np.mean(np.abs(z) <= 2) >= 0.90
        assert abs(np.mean(z)) < 0.5
        assert 0.7 < np.std(z) < 1.4
