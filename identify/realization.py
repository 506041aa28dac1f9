"""Block Hankel matrices and the state-space realisation at a range of model orders.

Covariance-driven SSI [1]: the block Hankel (Toeplitz) matrix of output covariances factorises as
``H = O G`` (observability times reversed controllability, [1]); its SVD gives ``O`` up to a
similarity, ``C`` is the first block row of ``O`` and ``A`` solves the shift equation
``O_up A = O_down`` in least squares [1].
ERA [4]: the Hankel matrix of free-decay samples ``H(0)`` and its one-step shift ``H(1)`` give
``A = S^-1/2 U^T H(1) V S^-1/2``, ``C`` = first block row of ``U S^1/2`` [4].
Discrete poles become continuous ones and frequency/damping through ``flutterwatch.predictor.poles`` only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from flutterwatch.predictor.errors import ComputationError
from flutterwatch.predictor.poles import (
    ModalParameters,
    continuous_from_discrete,
    modal_parameters,
)


@dataclass(frozen=True, slots=True)
class OrderPoles:
    """The oscillatory poles of the model of one order (upper half-plane only).

    Attributes
    ----------
    order : model order n (state dimension)
    poles : continuous-time poles lambda, shape (k,) [rad/s]
    frequency_hz : damped frequency |Im lambda| / 2 pi, shape (k,) [Hz]
    damping_ratio : -Re lambda / |lambda|, shape (k,) [-]
    shapes : mode shapes ``C psi`` at the output channels, shape (p, k), unnormalised
    energy : ERA only: each mode's share of the energy of ``H(0)``, shape (k,), else None
    eigenvalues : all discrete eigenvalues ``mu`` of the realised ``A``, shape (n,), or None
    real_eigenvectors : its right eigenvectors in LAPACK's real form (``eig_real``: the pair of
        ``Im mu_j > 0`` is ``vr[:, j] +- i vr[:, j+1]``), shape (n, n), in the state basis of the
        realisation (SSI: ``O = U_n S_n^1/2``), or None
    kept : the indices into ``eigenvalues`` of ``poles``, shape (k,), or None
    """

    order: int
    poles: NDArray[np.complex128]
    frequency_hz: NDArray[np.float64]
    damping_ratio: NDArray[np.float64]
    shapes: NDArray[np.complex128]
    energy: NDArray[np.float64] | None = None
    eigenvalues: NDArray[np.complex128] | None = None
    real_eigenvectors: NDArray[np.float64] | None = None
    kept: NDArray[np.intp] | None = None

    @property
    def eigenvectors(self) -> NDArray[np.complex128] | None:
        """All right eigenvectors ``psi`` as complex columns (shape (n, n)), or None."""
        if self.real_eigenvectors is None or self.eigenvalues is None:
            return None
        return complex_eigenvectors(self.real_eigenvectors, self.eigenvalues)


def block_hankel(r: NDArray, rows: int, first_lag: int = 1) -> NDArray[np.float64]:
    """Block Hankel matrix with block (a, b) = ``r[a + b + first_lag]``. [1]

    Parameters
    ----------
    r : shape (n_lags + 1, p, q), a sequence of (p, q) blocks (covariances or free-decay samples)
    rows : number of block rows (and block columns)

    Returns
    -------
    H : shape (rows * p, rows * q)
    """
    need = 2 * rows - 2 + first_lag
    if need >= len(r):
        raise ComputationError(f"block Hankel with {rows} rows needs lag {need}, have {len(r) - 1}")
    idx = np.arange(rows)[:, None] + np.arange(rows)[None, :] + first_lag
    blocks = r[idx]  # (rows, rows, p, q)
    p, q = r.shape[1], r.shape[2]
    return blocks.transpose(0, 2, 1, 3).reshape(rows * p, rows * q)


def svd(h: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """Economy SVD ``h = U diag(s) Vt`` (LAPACK gesdd, falling back to gesvd if it fails)."""
    try:
        return scipy.linalg.svd(h, full_matrices=False, lapack_driver="gesdd")
    except np.linalg.LinAlgError:
        return scipy.linalg.svd(h, full_matrices=False, lapack_driver="gesvd")


_GEEV, _GEEV_LWORK, _TRTRS = scipy.linalg.get_lapack_funcs(
    ("geev", "geev_lwork", "trtrs"), dtype=np.float64
)
_LWORK: dict[int, int] = {}
_MODAL_FIELDS = tuple(ModalParameters.__dataclass_fields__)


def eig_real(a: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """Eigenvalues ``mu`` of a real square matrix and LAPACK's real right eigenvectors ``vr``.

    LAPACK ``geev`` called directly (``numpy.linalg.eig`` costs ~20-40 us more a call, mostly
    checks and the complex copy of all eigenvectors): the eigenvector of a complex pair
    ``mu_j, mu_{j+1} = conj(mu_j)`` (``Im mu_j > 0``) is ``vr[:, j] + i vr[:, j+1]`` (the
    conjugate for ``j+1``), as numpy assembles them; a real eigenvalue's is ``vr[:, j]``.
    Raises ``numpy.linalg.LinAlgError`` for non-finite input or when the QR algorithm fails.
    """
    n = a.shape[0]
    if not np.isfinite(a).all():
        raise np.linalg.LinAlgError("eigenvalues of a matrix with infs or NaNs")
    lwork = _LWORK.get(n)
    if lwork is None:
        work, info = _GEEV_LWORK(n, compute_vl=0, compute_vr=1)
        lwork = _LWORK[n] = max(int(work.real), 4 * n, 1) if info == 0 else max(4 * n, 1)
    wr, wi, _, vr, info = _GEEV(a, compute_vl=0, compute_vr=1, lwork=lwork)
    if info != 0:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (geev info {info})")
    return wr + 1j * wi, vr


def solve_triangular(r: NDArray, b: NDArray, lower: bool = False, trans: bool = False) -> NDArray:
    """``r^-1 b`` (``r^-T b`` with ``trans``) for a triangular ``r``: LAPACK ``trtrs`` called
    directly (``scipy.linalg.solve_triangular``'s checks cost ~20 us a call).
    ComputationError when ``r`` is singular."""
    x, info = _TRTRS(r, b, lower=int(lower), trans=int(trans))
    if info != 0:
        raise ComputationError(f"triangular solve failed (trtrs info {info})")
    return x


def complex_eigenvectors(vr: NDArray[np.float64], mu: NDArray[np.complex128]) -> NDArray:
    """All right eigenvectors as complex columns from ``eig_real``'s real form (as numpy's)."""
    psi = vr.astype(complex)
    j = np.flatnonzero(mu.imag > 0)
    psi[:, j] = vr[:, j] + 1j * vr[:, j + 1]
    psi[:, j + 1] = vr[:, j] - 1j * vr[:, j + 1]
    return psi


def _poles(
    order: int,
    a: NDArray,
    c: NDArray,
    dt: float,
    obs: NDArray | None = None,
    ctrb: NDArray | None = None,
) -> OrderPoles:
    mu, vr = eig_real(a)
    kept = np.flatnonzero(mu.imag > 0)  # one of each conjugate pair; real poles do not oscillate
    lam = continuous_from_discrete(mu[kept], dt)
    energy = None
    if obs is not None and ctrb is not None:
        psi = complex_eigenvectors(vr, mu)
        # H(0) = O Q = sum_k (O psi_k)(psi^-1 Q)_k: the rank-one term of each mode   [4]
        amp = np.linalg.solve(psi, ctrb)
        e = np.sum(np.abs(obs @ psi) ** 2, axis=0) * np.sum(np.abs(amp) ** 2, axis=1)
        energy = e[kept] / max(e.sum(), np.finfo(float).tiny) * 2  # a pair counts twice
    return _order_poles(order, mu, vr, kept, lam, modal_parameters(lam), c, energy)


def _order_poles(
    order: int,
    mu: NDArray,
    vr: NDArray,
    kept: NDArray,
    lam: NDArray,
    mp: ModalParameters,
    c: NDArray,
    energy: NDArray | None = None,
) -> OrderPoles:
    return OrderPoles(
        order=order,
        poles=lam,
        frequency_hz=mp.frequency_rad_s / (2 * np.pi),
        damping_ratio=mp.damping_ratio,
        shapes=(c @ vr[:, kept]) + 1j * (c @ vr[:, kept + 1]),  # C psi, as real products
        energy=energy,
        eigenvalues=mu,
        real_eigenvectors=vr,
        kept=kept,
    )


def numerical_rank(s: NDArray, shape: tuple[int, int]) -> int:
    """Singular values above ``max(shape) * eps * s[0]`` (as ``numpy.linalg.matrix_rank``)."""
    if len(s) == 0 or s[0] == 0:
        return 0
    return int(np.sum(s > max(shape) * np.finfo(float).eps * s[0]))


def realize_ssi(
    u: NDArray, s: NDArray, p: int, orders: tuple[int, ...], dt: float
) -> list[OrderPoles]:
    """Poles at each order from the SVD of a covariance Hankel matrix. [1]

    Parameters
    ----------
    u, s : left singular vectors (p * rows, k) and singular values (k,)
    p : number of output channels
    orders : model orders (each <= k)
    dt : sample interval [s]
    """
    out = []
    if not orders:
        return out
    top = max(orders)
    full = u[:, :top] * np.sqrt(s[:top])  # O = U1 S1^1/2 of the largest order   [1]
    # all orders from one QR of the shifted observability matrix [3]: the columns of O_n are
    # the first n of O_top, so O_up,n = Q_n R_n with Q_n, R_n the leading parts of O_up's QR,
    # and the least-squares A_n = R_n^-1 (Q^T O_down)[:n, :n]
    q, r = scipy.linalg.qr(full[:-p], mode="economic")
    rhs = q.T @ full[p:]
    diag = np.abs(np.diag(r))
    tiny = max(full.shape) * np.finfo(float).eps * (diag.max() if diag.size else 0.0)
    found = []
    for n in orders:
        obs = full[:, :n]
        if np.all(diag[:n] > tiny):
            a = solve_triangular(r[:n, :n], rhs[:n, :n])  # R_n A = (Q^T O_down)_n   [1, 3]
        else:  # (numerically) rank-deficient: the minimum-norm least squares
            a = scipy.linalg.lstsq(obs[:-p], obs[p:], lapack_driver="gelsy")[0]  # [1]
        mu, vr = eig_real(a)
        found.append((n, mu, vr, np.flatnonzero(mu.imag > 0)))  # (upper half-plane poles)
    # every order's poles through the pole conversion at once (~30 us a call saved per order)
    lam = continuous_from_discrete(np.concatenate([mu[kept] for _, mu, _, kept in found]), dt)
    mp = modal_parameters(lam)
    at = 0
    for n, mu, vr, kept in found:
        part = slice(at, at + len(kept))
        at += len(kept)
        mp_n = ModalParameters(*(getattr(mp, f)[part] for f in _MODAL_FIELDS))
        out.append(_order_poles(n, mu, vr, kept, lam[part], mp_n, full[:p, :n]))  # C   [1]
    return out


def realize_era(
    u: NDArray, s: NDArray, vt: NDArray, h1: NDArray, p: int, orders: tuple[int, ...], dt: float
) -> list[OrderPoles]:
    """Poles at each order by ERA from ``H(0) = U S Vt`` and the shifted ``H(1)``. [4]"""
    out = []
    top = max(orders) if orders else 0
    core = u[:, :top].T @ (h1 @ vt[:top].T)  # U^T H(1) V, once for all orders
    for n in orders:
        isq = 1.0 / np.sqrt(s[:n])
        a = (isq[:, None] * core[:n, :n]) * isq[None, :]  # [4]
        sq = np.sqrt(s[:n])
        obs = u[:, :n] * sq
        out.append(_poles(n, a, obs[:p], dt, obs, sq[:, None] * vt[:n]))
    return out
