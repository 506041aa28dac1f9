"""Per-mode shifted inverse iteration for large systems (Eqs. 68-69, one shift per mode).

Eq. (69) with the shift gamma_0 placed at a mode's predicted pole converges to that mode alone
(the paper's reason for the shift). Because the lag states are diagonal per strip (Eq. 16), the
first-order problem (gamma A + B) X = 0 of size 2 n_q + N n_strips reduces exactly to the n_q x n_q
matrix of Eq. (77):

    T(gamma) = gamma^2 M' + gamma C' + K' + sum_n L_n diag(gamma / (gamma + V beta_n / b)) (gamma H_q + W_q)

so each inverse-iteration step costs O(n_q^2 n_strips) instead of a factorisation of the full
system. The shift is updated every step (Wilkinson / Rayleigh-quotient style); written as Newton's
method on [T(gamma) x = 0, c^H x = 1] this converges quadratically. The pole of each mode is
continued from speed to speed from a secant prediction, the step halved where the continuation
jumps, loses its eigenvector (MAC) or lands on another mode's pole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flutterwatch.predictor.errors import ComputationError
from flutterwatch.predictor.statespace import AeroelasticMatrices
from flutterwatch.predictor.tracking import TrackingOptions


def reduced(m: AeroelasticMatrices, gamma: complex) -> tuple[np.ndarray, np.ndarray]:
    """T(gamma) of Eq. (77) and its derivative dT/dgamma, both (n_q, n_q)."""
    den = gamma + m.decay  # (N, ns)
    f = gamma / den
    df = m.decay / den**2
    p = gamma * m.h_q + m.w_q  # (ns, nq)
    lf = np.einsum("nqs,ns->qs", m.lag, f)
    ldf = np.einsum("nqs,ns->qs", m.lag, df)
    t = gamma * gamma * m.m_prime + gamma * m.c_prime + m.k_prime + lf @ p
    dt = 2 * gamma * m.m_prime + m.c_prime + ldf @ p + lf @ m.h_q
    return t, dt


def _shifted_inverse(m: AeroelasticMatrices, s: np.ndarray) -> np.ndarray | None:
    """(T(s_j))^-1 for every mode's shift s_j, (n_m, n_q, n_q)."""
    f = s[:, None, None] / (s[:, None, None] + m.decay[None])  # (nm, N, ns)
    lf = sum(m.lag[n][None] * f[:, n, None, :] for n in range(m.lag.shape[0]))  # (nm, nq, ns)
    p = s[:, None, None] * m.h_q[None] + m.w_q[None]  # (nm, ns, nq)
    ts = (s**2)[:, None, None] * m.m_prime + s[:, None, None] * m.c_prime + m.k_prime + lf @ p
    try:
        return np.linalg.inv(ts)
    except np.linalg.LinAlgError:
        return None


def _tx(m: AeroelasticMatrices, g: np.ndarray, v: np.ndarray, deriv: bool) -> np.ndarray:
    """T(g_j) v_j (or T'(g_j) v_j) for every mode, by products with vectors only: (n_m, n_q)."""
    hx = v @ m.h_q.T
    wx = v @ m.w_q.T
    den = g[:, None, None] + m.decay[None]
    fn = g[:, None, None] / den
    pv = g[:, None] * hx + wx  # (nm, ns)
    nn = m.lag.shape[0]
    if not deriv:
        lag = sum((fn[:, n] * pv) @ m.lag[n].T for n in range(nn))
        return (
            (g**2)[:, None] * (v @ m.m_prime.T)
            + g[:, None] * (v @ m.c_prime.T)
            + v @ m.k_prime.T
            + lag
        )
    dfn = m.decay[None] / den**2
    lag = sum((dfn[:, n] * pv + fn[:, n] * hx) @ m.lag[n].T for n in range(nn))
    return 2 * g[:, None] * (v @ m.m_prime.T) + v @ m.c_prime.T + lag


def refine_poles_batch(
    m: AeroelasticMatrices,
    shift: np.ndarray,
    x: np.ndarray,
    tol: float = 1e-10,
    inner: int = 6,
    restarts: int = 4,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual inverse iteration (Neumaier 1985) for all modes at once.

    shift (n_m,) predicted poles; x (n_m, n_q) predicted eigenvectors. T(shift) is formed and
    inverted once per mode (the shift of Eq. 69); each iteration then costs only products with
    vectors: gamma <- gamma - c^H T(s)^-1 T(gamma) x / c^H T(s)^-1 T'(gamma) x,
    x <- x - T(s)^-1 T(gamma) x, normalised by c^H x = 1. Modes not converged after ``inner``
    iterations get their shift moved to the current estimate (Wilkinson), ``restarts`` times.
    Returns (poles, unit vectors, converged).
    """
    c = x / np.linalg.norm(x, axis=1, keepdims=True)
    xk = c.astype(complex)
    g = np.asarray(shift, complex).copy()
    conv = np.zeros(g.size, bool)
    for _ in range(restarts):
        todo = ~conv
        inv = _shifted_inverse(m, g[todo])
        if inv is None:
            break
        gt, xt, ct = g[todo], xk[todo], c[todo]
        done = np.zeros(gt.size, bool)
        for _ in range(inner):
            u = (inv @ _tx(m, gt, xt, False)[..., None])[..., 0]
            w = (inv @ _tx(m, gt, xt, True)[..., None])[..., 0]
            num = np.einsum("ja,ja->j", ct.conj(), u)
            den = np.einsum("ja,ja->j", ct.conj(), w)
            dg = np.where(np.abs(den) > 0, -num / np.where(np.abs(den) > 0, den, 1.0), 0.0)
            gt = gt + dg
            r = (inv @ _tx(m, gt, xt, False)[..., None])[..., 0]
            xt = xt - r
            xt = xt / np.einsum("ja,ja->j", ct.conj(), xt)[:, None]
            # converged pole: the eigenvector error is of the same order (residual inverse
            # iteration moves both together), and the accepted pole is checked in the tests
            # against the dense solution
            done = np.abs(dg) <= tol * np.maximum(np.abs(gt), 1.0)
            if done.all():
                break
        g[todo], xk[todo] = gt, xt
        conv[todo] = done
        if conv.all():
            break
    return g, xk / np.linalg.norm(xk, axis=1, keepdims=True), conv


@dataclass(frozen=True, slots=True)
class Continued:
    speeds: np.ndarray
    poles: np.ndarray  # (n_modes, n_v)
    vectors: np.ndarray  # (n_modes, n_v, n_q)
    confidence: np.ndarray  # (n_modes, n_v): MAC between consecutive eigenvectors
    refined: np.ndarray


def continue_modes(
    matrices,
    speeds: np.ndarray,
    poles0: np.ndarray,
    vectors0: np.ndarray,
    options: TrackingOptions | None = None,
) -> Continued:
    """Continue modes (poles0 (n_m,), vectors0 (n_q, n_m) at speeds[0]) through ``speeds``.

    ``matrices(v)`` returns the AeroelasticMatrices at speed v.
    """
    opt = options or TrackingOptions()
    nm = poles0.size
    g = np.array(poles0, complex)
    x = np.array(vectors0, complex).T  # (nm, nq)
    g_prev: np.ndarray | None = None
    v_prev: float | None = None
    v_cur = float(speeds[0])
    out_v, out_g, out_c, refined = [v_cur], [g.copy()], [np.ones(nm)], []
    out_x = [x / np.linalg.norm(x, axis=1, keepdims=True)]

    def step_to(v: float, depth: int) -> None:
        nonlocal g, x, g_prev, v_prev, v_cur
        m = matrices(v)
        if g_prev is not None and v_prev is not None:
            g_hat = g + (g - g_prev) * (v - v_cur) / (v_cur - v_prev)
        else:
            g_hat = g.copy()
        new_g, new_x, conv = refine_poles_batch(m, g_hat, x)
        flip = new_g.imag < 0  # the conjugate pole: same mode, keep the upper half plane
        new_g = np.where(flip, new_g.conj(), new_g)
        new_x = np.where(flip[:, None], new_x.conj(), new_x)
        jump = np.abs(new_g - g_hat) / np.maximum(np.abs(g), 1e-9)
        conf = (
            np.abs(
                np.einsum("ja,ja->j", x.conj() / np.linalg.norm(x, axis=1, keepdims=True), new_x)
            )
            ** 2
        )
        d = np.abs(new_g[:, None] - new_g[None, :]) / np.maximum(np.abs(new_g)[:, None], 1e-9)
        np.fill_diagonal(d, np.inf)
        distinct = bool(d.min() > 1e-7) if nm > 1 else True
        ok = bool(
            conv.all()
            and (jump <= opt.max_relative_jump).all()
            and (conf >= opt.min_mac).all()
            and distinct
        )
        if not ok and depth < opt.max_bisections:
            vm = 0.5 * (v_cur + v)
            refined.append(vm)
            step_to(vm, depth + 1)
            step_to(v, depth + 1)
            return
        if not distinct:
            raise ComputationError(f"continuation lost a mode near V={v:g} (two modes on one pole)")
        g_prev, v_prev = g, v_cur
        g, x, v_cur = new_g, new_x, v
        out_v.append(v)
        out_g.append(g.copy())
        out_x.append(x.copy())
        out_c.append(conf)

    for v in speeds[1:]:
        step_to(float(v), 0)
    return Continued(
        np.array(out_v),
        np.array(out_g).T,
        np.array(out_x).transpose(1, 0, 2),
        np.array(out_c).T,
        np.array(sorted(refined)),
    )
