"""Structural forms and state-space variants give the same eigenvalues (exact equivalences)."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sl
from scipy.optimize import linear_sum_assignment

from flutterwatch.predictor.eigen import (
    frequency_decay_from_lambda,
    solve_dense,
    solve_shift_invert,
)
from flutterwatch.predictor.model import Structure
from flutterwatch.predictor.poles import modal_parameters
from flutterwatch.predictor.statespace import Aeroelastic, first_order, response_system


def same_poles(a, b, rtol):
    a, b = np.asarray(a), np.asarray(b)
    assert a.size == b.size
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    scale = np.maximum(np.abs(a[r]), 1.0)
    assert np.max(cost[r, c] / scale) < rtol, np.max(cost[r, c] / scale)


def stiffness_model(model):
    s = model.structure
    k = np.linalg.inv(s.flexibility)
    return dataclasses.replace(model, structure=Structure("stiffness", mass=s.mass, stiffness=k))


@pytest.mark.parametrize("v", [300.0, 1000.0, 1400.0])
def test_sic_form_equals_stiffness_form(bah, v):
    # Eq. (57) restrained (h0 = 0) premultiplied by a is Eq. (47) with K = a^-1: same poles.
    p_sic = solve_dense(Aeroelastic(bah).matrices(v)).poles
    p_k = solve_dense(Aeroelastic(stiffness_model(bah)).matrices(v)).poles
    same_poles(p_sic, p_k, 1e-8)  # cond(a) ~ 1e3: the two routes differ by rounding only


def test_modal_form_with_all_modes_equals_physical(bah):
    # Eq. (81) with the complete set of modes is only a change of coordinates.
    s = bah.structure
    k = np.linalg.inv(s.flexibility)
    w2, phi = sl.eigh(k, s.mass)
    gm = np.diag(phi.T @ s.mass @ phi)
    modal = dataclasses.replace(
        bah,
        structure=Structure(
            "modal",
            frequencies_rad_s=np.sqrt(w2),
            generalized_mass=gm,
            damping_ratio=np.zeros(10),
            shapes=phi,
        ),
    )
    for v in (500.0, 1200.0):
        same_poles(
            solve_dense(Aeroelastic(modal).matrices(v)).poles,
            solve_dense(Aeroelastic(bah).matrices(v)).poles,
            1e-8,
        )


def test_free_free_sic_form_equals_unrestrained_stiffness(bah):
    # Build an unrestrained structure with known rigid-body modes (plunge, pitch), restrain it
    # statically determinately at strip 1's two control points to get SICs (null rows/columns at
    # the supports, ref. footnote ++), and compare Eqs. (57-64) with Eq. (47) on K_u.
    n = bah.n_points
    x = np.concatenate([[-s.semichord / 2, s.semichord / 2] for s in bah.strips])
    hr = np.column_stack([np.ones(n), x])
    m = np.asarray(bah.structure.mass)
    p = np.eye(n) - hr @ np.linalg.solve(hr.T @ m @ hr, hr.T @ m)
    ku = p.T @ np.linalg.inv(bah.structure.flexibility) @ p
    ku = 0.5 * (ku + ku.T)
    a = np.zeros((n, n))
    a[2:, 2:] = np.linalg.inv(ku[2:, 2:])
    free_sic = dataclasses.replace(
        bah, structure=Structure("flexibility", mass=m, flexibility=a, rigid_body_modes=hr)
    )
    unrestrained = dataclasses.replace(bah, structure=Structure("stiffness", mass=m, stiffness=ku))
    for v in (200.0, 800.0):
        pa = solve_dense(Aeroelastic(free_sic).matrices(v)).poles
        pb = solve_dense(Aeroelastic(unrestrained).matrices(v)).poles
        big = lambda p: p[np.abs(p) > 1e-6 * np.abs(p).max()]
        same_poles(big(pa), big(pb), 1e-6)


@pytest.mark.parametrize("v", [0.0, 700.0, 1431.5])
def test_eq53_generalized_equals_explicit_and_response_form(bah, v):
    ae = Aeroelastic(bah)
    m = ae.matrices(v)
    a, b = first_order(m)
    w = sl.eigvals(-b, a)
    w = w[np.isfinite(w)]
    ref = solve_dense(m).poles
    if v > 0:  # at V = 0 the lag roots are a defective cluster at 0: compare the others
        same_poles(w, ref, 1e-7)
        same_poles(np.linalg.eigvals(response_system(bah, v, system=ae).a), ref, 1e-7)
    else:
        osc = lambda p: p[np.abs(p.imag) > 1]
        same_poles(osc(w), osc(ref), 1e-9)


def test_shift_invert_and_eqs_73_74(bah):
    ae = Aeroelastic(bah)
    m = ae.matrices(900.0)
    dense = solve_dense(m).poles
    shift = 43j  # the paper's omega_0 = (omega_1 + omega_4)/2
    si = solve_shift_invert(m, shift, k=6)
    nearest = dense[np.argsort(np.abs(dense - shift))[:6]]
    # ARPACK's tol = 1e-10 is on lambda = 1/(gamma_0 - gamma); a pole far from the shift
    # (small |lambda|) gets up to |gamma_0 - gamma|^2 / |gamma| * 1e-10 ~ 1e-8 relative error
    same_poles(si.poles, nearest, 1e-7)
    mp = modal_parameters(si.poles)
    for g, w, gs in zip(si.poles, mp.frequency_rad_s, mp.decay_coefficient):
        lam = 1.0 / (shift - g)  # Eq. (68)
        w73, gs74 = frequency_decay_from_lambda(lam, shift)
        if g.imag > 1e-6 * abs(g):  # oscillatory: a real root's gamma_s is +-inf (its tiny
            # ARPACK imaginary part makes it arbitrary), so Eq. (74) is compared on the others
            assert w73 == pytest.approx(w, rel=1e-12)
            assert gs74 == pytest.approx(gs, rel=1e-10)


def test_continuation_equals_dense_on_a_large_modal_model():
    # Per-mode shifted inverse iteration (the large-system path) must give the dense poles.
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_predict import synthetic

    from flutterwatch.predictor.continuation import reduced
    from flutterwatch.predictor.loci import compute_loci

    model = synthetic(30, 12)
    v = np.linspace(5, 150, 25)
    a = compute_loci(model, v, method="shift-invert")
    b = compute_loci(model, v, method="dense")
    common = np.isin(a.speeds, b.speeds)
    np.testing.assert_allclose(a.poles[:, common], b.poles, rtol=1e-8)  # convergence tol 1e-10
    # and each continued pole makes the reduced matrix of Eq. (77) singular
    m = Aeroelastic(model).matrices(v[-1])
    for g in a.poles[:, -1]:
        sv = np.linalg.svd(reduced(m, g)[0], compute_uv=False)
        assert sv[-1] / sv[0] < 1e-8
