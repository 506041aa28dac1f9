"""Issue 11, second part: the first-order jackknife changes, the record-length damping tolerance,
the cores cut by modes not followed.

Tier (a) analytic checks where the answer is exact, tier (c) synthetic identification where the
first-order changes are compared with re-realising every replicate on a record with known modes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import flutterwatch.identify.ssi as ssi
from flutterwatch.identify.bands import predicted_bands
from flutterwatch.identify.linearized import _eigenvectors
from flutterwatch.identify.realization import OrderPoles
from flutterwatch.identify.shapes import mpc, unit_columns
from flutterwatch.identify.stabilisation import (
    SCATTER_C,
    StabilityCriteria,
    _orders_flags,
    _stability,
    damping_scatter,
)
from tests.identify.synthetic import simulate_modal


def _poles(f_hz: float, zeta: float) -> OrderPoles:
    w = 2 * math.pi * f_hz / math.sqrt(1 - zeta**2)  # damped frequency f_hz
    lam = np.array([complex(-zeta * w, w * math.sqrt(1 - zeta**2))])
    return OrderPoles(4, lam, np.array([f_hz]), np.array([zeta]), np.ones((3, 1), complex))


def test_damping_tolerance_is_at_least_one_statistical_sigma_of_the_record():
    # a 3.3 Hz mode at zeta 3.6 % whose damping moves by 0.004 between two orders: unstable
    # against 5 % (0.0018) or 0.002, stable against one sigma of 90 s of data,
    # 1.5 sqrt(0.040 / (2 pi 3.3 90)) = 0.006945 (exact arithmetic)
    prev, cur = _poles(3.3, 0.036), _poles(3.3, 0.040)
    crit = StabilityCriteria()
    sigma = SCATTER_C * math.sqrt(0.040 / (2 * math.pi * 3.3 * 90.0))
    assert damping_scatter(np.array([3.3]), np.array([0.040]), 90.0)[0] == pytest.approx(
        sigma, rel=1e-12
    )
    assert sigma == pytest.approx(0.0069447, abs=1e-7)
    assert not _stability(cur, prev, crit)[1][0]  # no record length: 5 % / 0.002
    assert _stability(cur, prev, crit, 90.0)[1][0]  # 0.004 < 0.00694
    # a long record: sigma 1.5 sqrt(0.04 / (2 pi 3.3 3000)) = 0.00121 < 0.004: unstable again
    assert not _stability(cur, prev, crit, 3000.0)[1][0]
    # damping_sigmas = 0 turns the floor off
    assert not _stability(cur, prev, StabilityCriteria(damping_sigmas=0.0), 90.0)[1][0]


def test_all_orders_flags_equal_the_pairwise_ones():
    """``select_modes`` flags every order at once (padded and stacked): the same flags and MPC
    as ``_stability`` order by order, also for orders with no pole and uneven pole counts."""
    rng = np.random.default_rng(11)
    base_f, base_z = np.array([2.0, 3.3, 7.1]), np.array([0.02, 0.01, 0.05])
    base_phi = rng.standard_normal((6, 3)) + 0.1j * rng.standard_normal((6, 3))
    realised = []
    for order, count in enumerate([3, 0, 5, 5, 2, 7, 1, 3, 3]):
        k = rng.integers(0, 3, size=count)  # which mode each pole is near (some spurious)
        f = base_f[k] * (1 + rng.normal(0, 0.004, count)) + rng.uniform(0, 5) * (k == 2)
        z = base_z[k] * (1 + rng.normal(0, 0.03, count))
        phi = base_phi[:, k] + rng.normal(0, 0.05, (6, count))
        realised.append(OrderPoles(2 * order + 2, f.astype(complex), f, z, phi))
    crit = StabilityCriteria()
    units = [unit_columns(op.shapes) for op in realised]
    together = _orders_flags(realised, crit, 120.0, units)
    stable = 0
    for i, op in enumerate(realised):
        prev = realised[i - 1] if i else None
        one = _stability(op, prev, crit, 120.0, (units[i], units[i - 1]) if i else None)
        for a, b in zip(one, together[i][:3]):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(together[i][3], mpc(units[i]), rtol=1e-14, atol=0)
        stable += int(np.sum(one[0] & one[1] & one[2]))
    assert stable >= 5  # (the comparison covers stable poles, not only unstable ones)


def test_inverse_iteration_gives_the_eigenvectors_of_known_eigenvalues():
    rng = np.random.default_rng(4)
    a = rng.standard_normal((12, 12))
    mu, psi = np.linalg.eig(a)
    pick = np.flatnonzero(mu.imag > 0)[:3]
    right, left = _eigenvectors(a, mu[pick])
    for q, k in enumerate(pick):
        # A v = mu v and w A = mu w to rounding; w v = 1 by construction
        assert np.linalg.norm(a @ right[:, q] - mu[k] * right[:, q]) < 1e-9 * np.linalg.norm(
            right[:, q]
        )
        assert np.linalg.norm(left[q] @ a - mu[k] * left[q]) < 1e-9 * np.linalg.norm(left[q])
        assert left[q] @ right[:, q] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("seed", [7, 9])
def test_first_order_changes_equal_the_derivative_of_re_realised_replicates(seed):
    """2 modes (5 Hz zeta 2 %, 12 Hz zeta 1 %), 3 channels, 300 s at 50 Hz, band 1-20 Hz.

    Reference: every replicate re-realised (SVD, shift least squares, eigenvalues, pole matching
    over all the mode's orders) at ``H + eps (H_(-j) - H)`` with eps = 0.02, divided by eps: the
    numerical derivative the first-order changes must equal. Agreement of the standard deviations
    within 10 % (measured 1-6 %: the first order keeps the coupling with the leading ``max_order``
    singular vectors only, and the reference's pole matching and eps = 0.02 add their own few %).
    (The full delete-one replicates differ from both by up to 28 % in frequency on these records:
    their non-linear part, which the first-order propagation of [2, 3] leaves out.)
    """
    from flutterwatch.identify.linearized import first_order_deltas
    from flutterwatch.identify.realization import block_hankel, realize_ssi, svd
    from flutterwatch.identify.uncertainty import mode_deltas, stds

    y, truth = simulate_modal(
        [5.0, 12.0], [0.02, 0.01], [[1.0, 0.5], [0.7, -0.8], [-0.5, 1.0]], 50.0, 300.0, seed=seed
    )
    est = ssi.SSICov(50.0, band=(1.0, 20.0))
    est.partial_fit(y)
    nom = est.nominal()
    g = nom.groups.merged_pairs()  # half as many, twice as long sub-blocks (as the estimate)
    modes = [
        m for m in nom.modes if min(abs(m.frequency_hz / f - 1) for f in truth.frequency_hz) < 0.01
    ]
    assert len(modes) == 2
    dt = 1.0 / est.rate_out_hz_
    df, dz = first_order_deltas(
        g, est.block_rows_, nom.vt, nom.realised, modes, est.n_channels_, dt, max(nom.orders)
    )
    eps, r0 = 0.02, g.covariances(None)

    def replicate(j, need):
        u, s, _ = svd(block_hankel(r0 + eps * (g.covariances(j) - r0), est.block_rows_))
        return {op.order: op for op in realize_ssi(u, s, est.n_channels_, need, dt)}

    rf, rz = mode_deltas(nom.realised, modes, replicate, g.n_groups)
    w = g.n / g.n.sum()
    np.testing.assert_allclose(stds(df, w)[0], stds(rf / eps, w)[0], rtol=0.10)
    np.testing.assert_allclose(stds(dz, w)[0], stds(rz / eps, w)[0], rtol=0.10)


def test_order_by_order_fallback_gives_the_batched_changes(monkeypatch):
    """The vectors of every order are solved at once (padded, stacked); when a solve is singular
    the orders are taken one by one (``_order_vectors``), and without LAPACK eigenvectors by
    inverse iteration. All three give the same changes, to rounding."""
    import dataclasses

    from flutterwatch.identify import linearized
    from flutterwatch.identify.linearized import first_order_deltas

    y, _ = simulate_modal(
        [5.0, 12.0], [0.02, 0.01], [[1.0, 0.5], [0.7, -0.8], [-0.5, 1.0]], 50.0, 300.0, seed=3
    )
    est = ssi.SSICov(50.0, band=(1.0, 20.0))
    nom = est.partial_fit(y).nominal()
    assert len(nom.modes) >= 2
    args = (nom.groups, est.block_rows_, nom.vt)
    rest = (nom.modes, est.n_channels_, 1.0 / est.rate_out_hz_, max(nom.orders))
    batched = first_order_deltas(*args, nom.realised, *rest)
    assert np.isfinite(batched[1]).all() and np.ptp(batched[1], axis=1).min() > 0
    monkeypatch.setattr(linearized, "_all_order_vectors", lambda *a, **k: None)
    one_by_one = first_order_deltas(*args, nom.realised, *rest)
    monkeypatch.undo()
    # no LAPACK eigenvectors: the batched path declines, inverse iteration per order instead
    bare = [dataclasses.replace(op, real_eigenvectors=None) for op in nom.realised]
    iterated = first_order_deltas(*args, bare, *rest)
    for other in (one_by_one, iterated):
        for a, b in zip(batched, other):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-8 * np.abs(a).max())


def test_modes_not_followed_cut_the_cores_at_geometric_midpoints():
    # followed: 3.31 and 7.29 Hz (BAH modes 2, 3 at 700 ft/s); not followed: 2.07 and 11.66 Hz
    (b2, b3) = predicted_bands([3.31, 7.29], 0.5, 80.0, others_hz=[2.07, 11.66, 47.6])
    assert (b2.lo_hz, b2.hi_hz) == pytest.approx((3.31 / 2, 3.31 * 2))
    assert b2.core_lo_hz == pytest.approx(math.sqrt(2.07 * 3.31))  # 2.618 Hz
    assert b2.core_hi_hz == pytest.approx(math.sqrt(3.31 * 7.29))  # the groups' midpoint
    assert b3.core_lo_hz == pytest.approx(math.sqrt(3.31 * 7.29))
    assert b3.core_hi_hz == pytest.approx(math.sqrt(7.29 * 11.66))  # 9.22 Hz, not 14.58
    # without others the cores tile the range as before
    (c2, c3) = predicted_bands([3.31, 7.29], 0.5, 80.0)
    assert c2.core_lo_hz == pytest.approx(3.31 / 2) and c3.core_hi_hz == pytest.approx(7.29 * 2)
