"""Strip-theory transient AICs from load matrices and control-point transforms.

Per strip, with aerodynamic displacements x_a = (h, b*alpha, zeta) (cambered) or (h, b*alpha)
(rigid chord), Eq. (24) writes the Yates-corrected loads (L, M/b, N) of Eqs. (17-21) as

    loads = -pi rho b^2 dy M_nc x_a'' - pi rho V b dy D_nc x_a' + pi rho V^2 dy K_nc x_a
            - c_la rho V b dy e D_c,
    D_c   = q_vel x_a' + (V/b) q_disp x_a - sum_n alpha_n B_n          (Eq. 26)

with e = (1, 2 xi - 1/2, 1/2). The control-point forces are F = T^T loads (Eq. 28, virtual work)
and x_a = T h (Eq. 34), so every AIC of Eq. (15) is T^T (load matrix) T; the interpolation and
differentiation matrices of Eq. (16) are H = q_vel T and W = (V/b) q_disp T (Eqs. 39-40, 45-46).
Positive h is downward at every control point, and F acts in the direction of h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from flutterwatch.predictor.model import Model, Strip

# Eq. (34): (h, b alpha, zeta) from (h1, h2, h3) at 1/4, 1/2, 3/4 chord (parabolic camber, Eqs. 29-33)
T_CAMBERED = np.array([[2.5, -3.0, 1.5], [-1.0, 0.0, 1.0], [-2.0, 4.0, -2.0]])
# rigid chord, control points at 1/4 and 3/4 chord: h = h1, b alpha = h3 - h1
T_RIGID = np.array([[1.0, 0.0], [-1.0, 1.0]])


@dataclass(frozen=True, slots=True)
class StripLoads:
    """The speed-independent matrices of Eq. (24) for one strip (aerodynamic DOFs)."""

    m_nc: np.ndarray  # non-circulatory inertia
    d_nc: np.ndarray  # non-circulatory damping
    k_nc: np.ndarray  # non-circulatory stiffness
    e: np.ndarray  # circulatory load distribution (1, 2 xi - 1/2, 1/2)
    q_vel: np.ndarray  # Eq. (26): velocity row (1, r, 1/2)
    q_disp: np.ndarray  # Eq. (26): displacement row (0, 1, -1), times V/b
    t: np.ndarray  # control-point transform, Eq. (34)


def strip_loads(s: Strip) -> StripLoads:
    """Eq. (24) with Yates' r (Eq. 25), truncated to (h, b alpha) for a rigid chord."""
    r = s.r
    m_nc = np.array([[1.0, 0.5, 0.75], [0.5, 3 / 8, 3 / 8], [0.75, 3 / 8, 7 / 12]])
    d_nc = np.array([[0.0, 1.0, 0.0], [0.0, r, -0.5], [0.0, 1.0, 0.0]])
    k_nc = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.5]])
    e = np.array([1.0, 2 * s.xi - 0.5, 0.5])
    q_vel = np.array([1.0, r, 0.5])
    q_disp = np.array([0.0, 1.0, -1.0])
    if s.chord == "rigid":
        return StripLoads(
            m_nc[:2, :2], d_nc[:2, :2], k_nc[:2, :2], e[:2], q_vel[:2], q_disp[:2], T_RIGID
        )
    return StripLoads(m_nc, d_nc, k_nc, e, q_vel, q_disp, T_CAMBERED)


@dataclass(frozen=True, slots=True)
class StripAIC:
    """Transient AICs of one strip, Eq. (15) normalisation (c_bar = b_r).

    c_hs, c_hdh, c_hd2h : (p, p) static, damping, inertial AICs
    c_hb : (p,) lag AIC column
    h : (p,) interpolation row;  w_over_v : (p,) differentiation row divided by V (W = V * w_over_v)
    """

    c_hs: np.ndarray
    c_hdh: np.ndarray
    c_hd2h: np.ndarray
    c_hb: np.ndarray
    h: np.ndarray
    w_over_v: np.ndarray


def strip_aic(s: Strip, area: float, b_ref: float) -> StripAIC:
    """T^T (load matrix) T for each term of Eq. (15); checked against Eqs. (35-46) in the tests."""
    L = strip_loads(s)
    t = L.t
    b, dy = s.semichord, s.width
    e_t = t.T @ L.e  # control-point distribution of the circulatory load
    c_hs = (2 * b_ref * dy / area) * (
        math.pi * t.T @ L.k_nc @ t - s.cla * np.outer(e_t, L.q_disp @ t)
    )
    c_hdh = -(2 * b * dy / area) * (math.pi * t.T @ L.d_nc @ t + s.cla * np.outer(e_t, L.q_vel @ t))
    c_hd2h = -(2 * math.pi * b**2 * dy / (b_ref * area)) * (t.T @ L.m_nc @ t)
    c_hb = -(2 * s.cla * b * dy / area) * e_t
    return StripAIC(c_hs, c_hdh, c_hd2h, c_hb, L.q_vel @ t, (L.q_disp @ t) / b)


@dataclass(frozen=True, slots=True)
class WingAIC:
    """Assembled AICs over all strips (block diagonal, Eq. 23), in control-point DOF order.

    c_hs, c_hdh, c_hd2h : (n_cp, n_cp);  c_hb : (n_cp, n_strips);  h, w_over_v : (n_strips, n_cp);
    inv_b : (n_strips,) 1 / semichord; area, b_ref : reference area and semichord.
    """

    c_hs: np.ndarray
    c_hdh: np.ndarray
    c_hd2h: np.ndarray
    c_hb: np.ndarray
    h: np.ndarray
    w_over_v: np.ndarray
    inv_b: np.ndarray
    area: float
    b_ref: float


def wing_aic(model: Model) -> WingAIC:
    area, b_ref = model.reference.area, model.reference.semichord
    parts = [strip_aic(s, area, b_ref) for s in model.strips]
    ns = len(parts)
    n = model.n_points
    c_hb = np.zeros((n, ns))
    h = np.zeros((ns, n))
    w = np.zeros((ns, n))
    i = 0
    for j, p in enumerate(parts):
        sl = slice(i, i + p.c_hb.size)
        c_hb[sl, j] = p.c_hb
        h[j, sl] = p.h
        w[j, sl] = p.w_over_v
        i += p.c_hb.size
    out = WingAIC(
        c_hs=block_diag(*[p.c_hs for p in parts]),
        c_hdh=block_diag(*[p.c_hdh for p in parts]),
        c_hd2h=block_diag(*[p.c_hd2h for p in parts]),
        c_hb=c_hb,
        h=h,
        w_over_v=w,
        inv_b=np.array([1.0 / s.semichord for s in model.strips]),
        area=area,
        b_ref=b_ref,
    )
    return out
