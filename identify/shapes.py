"""Mode-shape measures: MAC, modal phase collinearity, mean phase deviation, normalisation.

References
----------
[5] Allemang & Brown (1982), "A correlation coefficient for modal vector analysis" (MAC).
[6] Pappa, Elliott & Schenk (1993), "Consistent-mode indicator for the eigensystem realization
    algorithm", J. Guid. Control Dyn. 16(5) (MPC); written here in the equivalent form
    |phi^T phi|^2 / (phi^H phi)^2.
[7] Reynders, Houbrechts & De Roeck (2012), "Fully automated (operational) modal analysis",
    Mech. Syst. Signal Process. 29 (MPD).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def mac_matrix(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Modal assurance criterion between every column of ``a`` and every column of ``b``. [5]

    Parameters
    ----------
    a : complex array, shape (n_points, k1) or (n_points,)
    b : complex array, shape (n_points, k2) or (n_points,)

    Returns
    -------
    mac : shape (k1, k2), values in [0, 1]; ``|a^H b|^2 / ((a^H a)(b^H b))``
    """
    a2, b2 = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    a2 = a2.reshape(len(a2), -1)
    b2 = b2.reshape(len(b2), -1)
    num = np.abs(a2.conj().T @ b2) ** 2
    den = np.outer(_squared_norms(a2), _squared_norms(b2))
    # a zero column has num = 0 too (Cauchy-Schwarz: num <= den), so it gets MAC 0; num > den
    # only by rounding
    return np.minimum(num / np.maximum(den, np.finfo(float).tiny), 1.0)


def _squared_norms(a: NDArray[np.complex128]) -> NDArray[np.float64]:
    """``sum |a|^2`` over axis 0 (as real squares: no complex ``abs``)."""
    return np.sum(a.real**2 + a.imag**2, axis=0)


def unit_columns(a: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Columns scaled to unit norm (a zero column stays zero), for ``mac_of_units``: the norms
    once per set of shapes instead of once per pair of sets."""
    norm = np.sqrt(_squared_norms(a))
    return a / np.where(norm > 0, norm, 1.0)


def mac_of_units(a: NDArray[np.complex128], b: NDArray[np.complex128]) -> NDArray[np.float64]:
    """``mac_matrix`` of columns already scaled by ``unit_columns``: ``|a^H b|^2`` [5]; of
    stacks of them too, ``a`` (..., p, k) and ``b`` (..., p, k') -> (..., k, k')."""
    return np.minimum(np.abs(np.swapaxes(a, -1, -2).conj() @ b) ** 2, 1.0)


def mac(a: ArrayLike, b: ArrayLike) -> float:
    """MAC of two shape vectors of shape (n_points,). [5]"""
    return float(mac_matrix(a, b)[0, 0])


def mpc(phi: ArrayLike) -> NDArray[np.float64]:
    """Modal phase collinearity of shapes, 1 for a real (mono-phase) shape, 0 for circular. [6]

    Parameters
    ----------
    phi : complex array, shape (n_points,) or (n_points, k)

    Returns
    -------
    mpc : shape () or (k,)
    """
    p = np.asarray(phi, dtype=complex)
    num = np.abs(np.sum(p * p, axis=0)) ** 2
    den = _squared_norms(p) ** 2
    return num / np.maximum(den, np.finfo(float).tiny)  # a zero shape: 0 (num = 0 too)


def mpd(phi: ArrayLike) -> float:
    """Mean phase deviation [deg] of one shape from its best straight line in the complex plane. [7]

    The line is the first right singular vector of ``[Re phi, Im phi]`` (n_points, 2); each
    component's angle to it is weighted by the component's modulus. 0 for a real shape.
    """
    p = np.asarray(phi, dtype=complex).ravel()
    w = np.abs(p)
    if not np.any(w > 0):
        return 0.0
    _, _, vt = np.linalg.svd(np.column_stack([p.real, p.imag]), full_matrices=False)
    v12, v22 = vt[1, 0], vt[1, 1]  # second right singular vector = normal to the line
    # angle between component and the line: arcsin(|component along the normal| / |phi_i|)
    along_normal = np.abs(p.real * v12 + p.imag * v22)
    with np.errstate(divide="ignore", invalid="ignore"):
        ang = np.arcsin(np.clip(np.where(w > 0, along_normal / np.where(w > 0, w, 1.0), 0.0), 0, 1))
    return float(np.degrees(np.sum(w * ang) / np.sum(w)))


def normalise_shape(phi: ArrayLike) -> NDArray[np.complex128]:
    """Unit 2-norm shape rotated so that its largest-modulus entry is real and positive."""
    p = np.asarray(phi, dtype=complex).ravel()
    n = np.linalg.norm(p)
    if n == 0:
        return p.copy()
    k = int(np.argmax(np.abs(p)))
    return p / n * np.exp(-1j * np.angle(p[k]))
