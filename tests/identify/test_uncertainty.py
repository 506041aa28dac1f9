"""Uncertainty: the jackknife formula on a statistic with a known variance, and calibration."""

import numpy as np
import pytest

from flutterwatch.identify.result import damping_sigma_bound
from flutterwatch.identify.ssi import SSICov, identify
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


def test_damping_sigma_bound_is_the_asymptotic_bound():
    # sqrt(zeta / (2 pi f T)); zeta taken at least 0.5 % (and by magnitude)
    b = damping_sigma_bound(np.array([3.2, 3.2, 3.2]), np.array([0.015, 0.001, -0.02]), 20.0)
    np.testing.assert_allclose(
        b, np.sqrt(np.array([0.015, 0.005, 0.02]) / (2 * np.pi * 3.2 * 20.0)), rtol=1e-14
    )


def _windows(bound_off: bool, monkeypatch):
    """Mode 3.2 Hz, zeta 1.5 %, 4 channels, 50 Hz, 600 s, 20 s sliding windows every 5 s."""
    import flutterwatch.identify.result as result

    if bound_off:
        monkeypatch.setattr(result, "damping_sigma_bound", lambda f, z, t: np.zeros(len(f)))
    y, truth = simulate_modal([3.2], [0.015], [[1.0], [0.7], [-0.5], [0.3]], 50.0, 600.0, 1)
    est = SSICov(50.0, band=(1.6, 6.4), window_s=20.0)
    rows = []
    for k in range(0, len(y), 250):
        est.partial_fit(y[k : k + 250])
        if k + 250 < 20 * 50:
            continue
        r = est.estimate()
        near = [m for m in r.modes if abs(m.frequency_hz - 3.2) < 0.2]
        if not near:  # (a 20 s window may find nothing: 7 of these 117)
            continue
        m = near[0]
        rows.append((m.damping_ratio, m.damping_ratio_std, m.frequency_hz, r.duration_s, m.quality))
    return rows, float(truth.damping_ratio[0])


def test_a_short_window_is_never_surer_than_the_bound(monkeypatch):
    # 20 s windows cut into >= 8 sub-blocks of <= 2.5 s, shorter than the mode's correlation
    # time 1 / (2 pi zeta f) = 3.3 s: the jackknife's replicates are correlated and its sigma
    # comes out small in some windows (measured, floor off: 0.14 % at the least, against a
    # scatter of 0.62 % over the 110 windows and a bound of ~0.6 %; coverage of +-2 sigma 88 %).
    # With the floor every sigma is at least the bound (equal where flagged) and +-2 sigma
    # covers the truth in 95 % of the windows
    rows, z_true = _windows(False, monkeypatch)
    assert len(rows) >= 100
    z, s, f, t = (np.array([r[i] for r in rows]) for i in range(4))
    bound = np.array(
        [damping_sigma_bound(f[k : k + 1], z[k : k + 1], t[k])[0] for k in range(len(z))]
    )
    assert np.all(s >= bound * (1 - 1e-12))
    flagged = np.array(["sigma_floor" in r[4] for r in rows])
    np.testing.assert_allclose(s[flagged], bound[flagged], rtol=1e-12)
    assert 0.2 < flagged.mean() < 0.8  # the floor is what many of these windows report
    # 110 windows (overlapping: ~28 independent): a calibrated sigma covers 95 %
    assert np.mean(np.abs(z - z_true) <= 2 * s) >= 0.9
    assert s.min() > 0.5 * z.std()
    # the same windows without the floor: some sigma far below the scatter
    rows0, _ = _windows(True, monkeypatch)
    s0 = np.array([r[1] for r in rows0])
    assert s0.min() < 0.3 * z.std()
