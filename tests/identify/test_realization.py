"""The realisation's direct LAPACK calls and the selection's flat clusters and median, against the
library functions they stand in for."""

import numpy as np
import pytest
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import pdist

from flutterwatch.identify.realization import complex_eigenvectors, eig_real
from flutterwatch.identify.stabilisation import _flat_clusters


@pytest.mark.parametrize("n", [1, 2, 5, 12, 40])
def test_eig_real_gives_numpys_eigenpairs(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        a = rng.standard_normal((n, n))
        mu, vr = eig_real(a)
        psi = complex_eigenvectors(vr, mu)
        # each pair solves A psi = psi mu (to rounding), and psi is numpy's (same LAPACK routine,
        # the same assembly of complex pairs: equal up to rounding, column by column)
        np.testing.assert_allclose(a @ psi, psi * mu, atol=1e-12 * max(1.0, np.abs(mu).max()))
        mu_np, psi_np = np.linalg.eig(a)
        order, order_np = np.lexsort((mu.imag, mu.real)), np.lexsort((mu_np.imag, mu_np.real))
        np.testing.assert_allclose(mu[order], mu_np[order_np], atol=1e-12)
        np.testing.assert_allclose(np.abs(psi[:, order]), np.abs(psi_np[:, order_np]), atol=1e-9)
        # complex pairs: Im mu_j > 0 is followed by its conjugate, as the real form assumes
        j = np.flatnonzero(mu.imag > 0)
        np.testing.assert_array_equal(mu[j + 1], np.conj(mu[j]))


def test_eig_real_refuses_non_finite_input():
    a = np.eye(3)
    a[1, 2] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        eig_real(a)


def test_flat_clusters_partition_as_fcluster():
    rng = np.random.default_rng(0)
    for trial in range(300):
        n = int(rng.integers(2, 60))
        x = rng.random((n, 2)) * rng.choice([0.05, 0.2, 1.0])
        tree = linkage(pdist(x), method="average")
        height = float(rng.choice([0.01, 0.04, 0.1, 0.3]))
        want = fcluster(tree, t=height, criterion="distance")
        got = _flat_clusters(tree, height)
        # the same partition (the labels' numbering is free): as many pairs as labels each
        assert len(set(zip(want, got))) == len(set(want)) == len(set(got)), trial


def test_median_is_numpys():
    from flutterwatch.identify.stabilisation import _median

    rng = np.random.default_rng(1)
    for n in range(1, 40):
        for _ in range(20):
            x = rng.standard_normal(n) * 10 ** rng.uniform(-3, 3)
            assert _median(x) == np.median(x)  # the same float, odd and even lengths


def test_solve_triangular_is_scipys_and_refuses_a_singular_factor():
    import scipy.linalg

    from flutterwatch.identify.realization import solve_triangular
    from flutterwatch.predictor.errors import ComputationError

    rng = np.random.default_rng(2)
    r = np.triu(rng.standard_normal((6, 6))) + 3 * np.eye(6)
    b = rng.standard_normal((6, 3))
    for lower, trans, m in ((False, False, r), (True, False, r.T), (True, True, r.T)):
        want = scipy.linalg.solve_triangular(m, b, lower=lower, trans=int(trans))
        np.testing.assert_allclose(solve_triangular(m, b, lower, trans), want, rtol=1e-13)
    r[2, 2] = 0.0
    with pytest.raises(ComputationError):
        solve_triangular(r, b)
