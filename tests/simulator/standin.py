"""A stand-in response system with exactly known poles: a modal mass-spring-damper.

``q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = psi_i^T f + g_i^T u_gust`` (unit modal masses),
control-point deflections ``h = Psi q`` (positive down), the same fields as
:class:`flutterwatch.predictor.statespace.ResponseSystem`; state ``x = (q', q)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class StandIn:
    a: np.ndarray
    b_gust: np.ndarray
    b_force: np.ndarray
    c_disp: np.ndarray
    c_vel: np.ndarray
    c_acc: np.ndarray
    d_acc_gust: np.ndarray
    d_acc_force: np.ndarray
    labels: tuple[str, ...]
    speed: float
    density: float
    strip_y: np.ndarray | None = None


def modal_standin(
    omega_rad_s,
    zeta,
    shapes,
    gust_gain=None,
    speed: float = 100.0,
    density: float = 1.0,
    labels=None,
) -> StandIn:
    """Modal system: omega (n,), zeta (n,), shapes (n_cp, n), gust_gain (n, n_strips)."""
    w = np.asarray(omega_rad_s, dtype=float)
    z = np.asarray(zeta, dtype=float)
    psi = np.asarray(shapes, dtype=float)
    n = w.size
    ncp = psi.shape[0]
    gg = np.zeros((n, 1)) if gust_gain is None else np.asarray(gust_gain, dtype=float)
    a = np.zeros((2 * n, 2 * n))
    a[:n, :n] = -np.diag(2 * z * w)
    a[:n, n:] = -np.diag(w**2)
    a[n:, :n] = np.eye(n)
    b_force = np.vstack([psi.T, np.zeros((n, ncp))])
    b_gust = np.vstack([gg, np.zeros_like(gg)])
    c_disp = np.hstack([np.zeros((ncp, n)), psi])
    c_vel = np.hstack([psi, np.zeros((ncp, n))])
    c_acc = psi @ a[:n]
    labels = tuple(labels) if labels is not None else tuple(f"p{i + 1}" for i in range(ncp))
    return StandIn(
        a,
        b_gust,
        b_force,
        c_disp,
        c_vel,
        c_acc,
        psi @ gg,
        psi @ psi.T,
        labels,
        float(speed),
        float(density),
    )


def three_mode(speed: float = 100.0) -> StandIn:
    """2, 5 and 11 Hz modes with 1, 2, 3 % damping, 4 control points, 2 gust strips."""
    w = 2 * np.pi * np.array([2.0, 5.0, 11.0])
    psi = np.array([[1.0, 0.6, 0.3], [0.8, -0.4, 0.5], [0.5, -0.9, -0.6], [0.2, 0.7, -1.0]])
    gg = np.array([[-0.5, -0.3], [0.2, -0.4], [-0.1, 0.3]])
    return modal_standin(w, [0.01, 0.02, 0.03], psi, gg, speed=speed)
