"""Eigenvalues of Eq. (56), (gamma A + B) X = 0, per airspeed.

- dense: all eigenvalues of the explicit state matrix X' = S X (LAPACK geev), batched over
  speeds; the generalized form (scipy.linalg.eig(-B, A)) when M' is singular;
- shift-invert (Eqs. 68-75): lambda X = (B + gamma_0 A)^-1 A X, whose largest |lambda| are the
  gamma nearest the shift gamma_0 = gamma_1 + i omega_0 (Eq. 71), solved with ARPACK on a sparse LU
  (scipy.sparse.linalg), with gamma = gamma_0 - 1/lambda (Eq. 68).

:func:`choose_method` picks dense or, for large systems, the per-mode shifted inverse iteration
of :mod:`flutterwatch.predictor.continuation` (one shift per mode at its predicted pole).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from flutterwatch.predictor.errors import ComputationError
from flutterwatch.predictor.statespace import (
    Aeroelastic,
    AeroelasticMatrices,
    first_order,
    state_matrix,
)

DENSE_MAX_STATES = 64  # above this the per-mode shifted inverse iteration is used by default

Method = Literal["auto", "dense", "shift-invert"]


@dataclass(frozen=True, slots=True)
class Eigensolution:
    """Poles at one speed and the displacement partition q of their eigenvectors.

    poles (m,) complex; vectors (n_q, m) complex, unit 2-norm columns.
    """

    speed: float
    poles: np.ndarray
    vectors: np.ndarray


def _normalise(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=0)
    n[n == 0] = 1.0
    return v / n


def solve_dense(m: AeroelasticMatrices) -> Eigensolution:
    nq = m.n_q
    try:
        s = state_matrix(m)
        if not np.all(np.isfinite(s)):
            raise ComputationError("non-finite state matrix")
        w, v = np.linalg.eig(s)
    except (ComputationError, np.linalg.LinAlgError):
        a, b = first_order(m)
        w, v = sl.eig(-b, a)
        ok = np.isfinite(w)
        w, v = w[ok], v[:, ok]
    return Eigensolution(m.speed, w, _normalise(v[nq : 2 * nq]))


def solve_dense_batch(mats: list[AeroelasticMatrices]) -> list[Eigensolution]:
    """Dense solutions for many speeds in one batched LAPACK call."""
    if not mats:
        return []
    try:
        stack = np.stack([state_matrix(m) for m in mats])
    except ComputationError:
        return [solve_dense(m) for m in mats]
    w, v = np.linalg.eig(stack)
    nq = mats[0].n_q
    return [Eigensolution(m.speed, w[i], _normalise(v[i, nq : 2 * nq])) for i, m in enumerate(mats)]


def solve_shift_invert(m: AeroelasticMatrices, shift: complex, k: int) -> Eigensolution:
    """The ``k`` poles nearest ``shift`` by Eqs. (68-69) (ARPACK on a sparse LU of B + gamma_0 A)."""
    a, b = first_order(m)
    n = a.shape[0]
    k = int(min(k, n - 2))
    if k < 1:
        raise ComputationError(f"shift-invert needs at least 1 pole of {n} states")
    a_sp = sp.csc_matrix(a).astype(complex)
    lu = spl.splu(sp.csc_matrix(b + shift * a).astype(complex))
    op = spl.LinearOperator((n, n), matvec=lambda x: lu.solve(a_sp @ x), dtype=complex)
    try:
        lam, vec = spl.eigs(op, k=k, which="LM", ncv=min(n, max(2 * k + 1, 20)), tol=1e-10)
    except spl.ArpackNoConvergence as exc:
        if len(exc.eigenvalues) >= max(1, k // 2):  # keep what converged; tracking checks the rest
            lam, vec = exc.eigenvalues, exc.eigenvectors
            return Eigensolution(m.speed, shift - 1.0 / lam, _normalise(vec[m.n_q : 2 * m.n_q]))
        raise ComputationError(
            f"shift-invert at V={m.speed:g}, shift={shift:g} did not converge "
            f"({len(exc.eigenvalues)} of {k} poles)"
        ) from None
    gamma = shift - 1.0 / lam  # Eq. (68)
    nq = m.n_q
    return Eigensolution(m.speed, gamma, _normalise(vec[nq : 2 * nq]))


def frequency_decay_from_lambda(lam: complex, shift: complex) -> tuple[float, float]:
    """Eqs. (72-74): frequency omega and decay coefficient gamma_s from lambda and gamma_0."""
    g1, w0 = shift.real, shift.imag
    d = lam.real**2 + lam.imag**2
    omega = w0 + lam.imag / d  # Eq. (73)
    gamma_s = (g1 - lam.real / d) / omega  # Eq. (74)
    return omega, gamma_s


def choose_method(n_states: int, method: Method = "auto") -> Literal["dense", "shift-invert"]:
    """The solver for a sweep: dense up to DENSE_MAX_STATES states, else the per-mode shifted
    inverse iteration of flutterwatch.predictor.continuation (Eqs. 68-69, one shift per mode)."""
    if method == "auto":
        return "dense" if n_states <= DENSE_MAX_STATES else "shift-invert"
    if method not in ("dense", "shift-invert"):
        raise ComputationError(f"unknown eigen method {method!r}")
    return method


def mode_vectors(
    ae: Aeroelastic,
    speeds: np.ndarray,
    poles: np.ndarray,
    density: float | None = None,
    chunk: int = 2000,
) -> np.ndarray:
    """Displacement eigenvectors q (unit 2-norm) of known poles, (n, n_q), without a full solve.

    Eliminating the lag states (Eq. 16 with B_n = e^{gamma t} ...) leaves the n_q x n_q matrix
    of Eq. (77), T(gamma) = gamma^2 M' + gamma C' + K' + sum_n L_n diag(gamma/(gamma + V beta_n/b))
    (gamma H_q + W_q), singular at every pole; q is its null vector, found by one inverse
    iteration step x = T(gamma)^-1 r from a fixed r (gamma is a pole to rounding, so one step
    suffices). Batched over all (speed, pole) pairs: speeds (n,), poles (n,) complex.
    """
    t = ae.speed_terms(density)
    v_all = np.asarray(speeds, float)
    g_all = np.asarray(poles, complex)
    nq = t.m_prime.shape[0]
    nn, ns = t.decay_1.shape
    # T is linear in the basis matrices below, so one GEMM forms it for all pairs:
    # T = g^2 M' + g Cs - g V C1 + Ks - V^2 K2 + sum_ns V f_ns (g L_n1[:, s] H[s] + V L_n1[:, s] W1[s])
    outer_h = np.einsum("nqs,sp->nsqp", t.lag_1, t.h_q).reshape(nn * ns, nq * nq)
    outer_w = np.einsum("nqs,sp->nsqp", t.lag_1, t.w_1).reshape(nn * ns, nq * nq)
    basis = np.vstack(
        [
            t.m_prime.reshape(1, -1),
            t.c_s.reshape(1, -1),
            -t.c_1.reshape(1, -1),
            t.k_s.reshape(1, -1),
            -t.k_2.reshape(1, -1),
            outer_h,
            outer_w,
        ]
    )
    rhs = (1.0 + 0.37j) * np.cos(np.arange(nq) + 0.5) + 0.3
    out = np.zeros((v_all.size, nq), complex)

    def t_of(v: np.ndarray, g: np.ndarray) -> np.ndarray:
        f = v * g / (g + v * t.decay_1.reshape(1, -1))  # V f_ns, (n, N*ns)
        coef = np.hstack([g * g, g, g * v, np.ones_like(g), (v * v) + 0j, f * g, f * v])
        return (coef.real @ basis + 1j * (coef.imag @ basis)).reshape(-1, nq, nq)  # two real GEMMs

    for a in range(0, v_all.size, chunk):
        v = v_all[a : a + chunk][:, None]
        g = g_all[a : a + chunk][:, None]
        b = np.broadcast_to(rhs, (v.shape[0], nq))[..., None]
        try:
            x = np.linalg.solve(t_of(v, g), b)[..., 0]
        except np.linalg.LinAlgError:
            # T exactly singular in floating point (it happens for real poles): shift every pole
            # by 1e-12 of its modulus; the null vector changes by the same order
            g = g + 1e-12 * np.maximum(np.abs(g), 1.0) * (1 + 1j)
            x = np.linalg.solve(t_of(v, g), b)[..., 0]
        out[a : a + chunk] = x / np.linalg.norm(x, axis=1, keepdims=True)
    return out
