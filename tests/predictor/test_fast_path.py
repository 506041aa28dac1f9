"""The fast transient path (batched state matrices, eigenvalues only, eigenvalue-distance
tracking, eigenvectors from Eq. 77) gives the same loci as the eigenvector tracker."""

import numpy as np
import pytest

from flutterwatch.predictor.eigen import mode_vectors, solve_dense, solve_dense_batch
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.statespace import Aeroelastic, state_matrix
from flutterwatch.predictor.tracking import mac, track


@pytest.mark.parametrize("name", ["bah", "goland"])
def test_state_matrices_batch_equals_per_speed(name, request):
    model = request.getfixturevalue(name)
    ae = Aeroelastic(model)
    v = np.array([0.0, 1.0, 333.3, 1419.8, 2500.0])
    batch = ae.state_matrices(v, 0.9 * model.reference.density)
    for k, x in enumerate(v):
        one = state_matrix(ae.matrices(x, 0.9 * model.reference.density))
        # the same sums in another order: rounding of the largest entries only
        np.testing.assert_allclose(batch[k], one, rtol=0, atol=1e-13 * np.abs(one).max())


def test_mode_vectors_are_the_dense_eigenvectors(bah):
    ae = Aeroelastic(bah)
    for v in (300.0, 1150.0, 1500.0):  # below flutter, near it, above divergence (real poles)
        sol = solve_dense(ae.matrices(v))
        keep = sol.poles.imag >= 0
        x = mode_vectors(ae, np.full(keep.sum(), v), sol.poles[keep])
        # null vectors of T(gamma) of Eq. (77) vs the q partition of Eq. (53)'s eigenvectors
        np.testing.assert_allclose(np.diag(mac(sol.vectors[:, keep], x.T)), 1.0, atol=1e-8)


@pytest.mark.parametrize(
    "name, v",
    [
        ("bah", np.arange(50.0, 2500.0 + 1e-9, 10.0)),
        ("bah", np.linspace(1380.0, 1480.0, 400)),
        ("goland", np.arange(5.0, 700.0 + 1e-9, 5.0)),
    ],
)
def test_fast_tracking_equals_eigenvector_tracking(name, v, request):
    # Through the BAH wing's hard spots (close modes 4 and 5 near 1200 ft/s, mode 1's pair
    # meeting on the real axis at 1431.7 ft/s and rejoining a complex pair at 1432.3 ft/s) and
    # the Goland wing's 40 lag roots: the same speeds (refinements included) and the same poles
    # as tracking every step by eigenvectors; poles agree to rounding (eigvals vs eig: 1e-12).
    model = request.getfixturevalue(name)
    fast = compute_loci(model, v)
    ae = Aeroelastic(model)

    def solve_at(x):
        return solve_dense(ae.matrices(x))

    slow = track(solve_dense_batch([ae.matrices(x) for x in v]), solve_at)
    np.testing.assert_array_equal(fast.speeds, slow.speeds)
    np.testing.assert_allclose(fast.poles, slow.poles, rtol=1e-9, atol=1e-9)
    assert len(fast.real_roots) == len(slow.real_roots)
    for a, b in zip(fast.real_roots, slow.real_roots):
        np.testing.assert_allclose(
            a, b, rtol=1e-9, atol=1e-9
        )  # the divergence root passes through 0
    # shapes at the kept shape speeds = the eigenvector tracker's
    i = np.searchsorted(slow.speeds, fast.shape_speeds)
    for j in range(fast.poles.shape[0]):
        h_slow = slow.vectors[j, i] @ ae.form.phi.T
        h_fast = fast.shapes_by_speed[j]
        m = np.abs(np.einsum("ia,ia->i", h_slow.conj(), h_fast)) ** 2 / (
            np.einsum("ia,ia->i", h_slow.conj(), h_slow).real
            * np.einsum("ia,ia->i", h_fast.conj(), h_fast).real
        )
        assert m.min() > 1 - 1e-8
