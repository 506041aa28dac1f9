"""The conventional solutions on the same strips: p-k (exact Theodorsen) and the k-method (V-g).

Harmonic aerodynamics: with the exact Theodorsen function per strip, C_j = C(k_j), k_j = omega b_j/V,
the control-point forces at s = i omega are (the transient AICs with Wagner's lag replaced by C)

    F(i w) = [(qS/c) C_hs + 1/2 rho V S C_hDh (i w) + 1/2 rho S c C_hD2h (i w)^2
              + 1/2 rho V S C_hB diag(C_j - 1) (i w H + W)] h

(1/2 rho V S C_hB (i w H + W) h is the quasi-steady circulatory part already inside C_hs and C_hDh;
the last term swaps it for the lagged one.) Eq. (11) with C_j = 1 - sum alpha_n / (1 - i beta_n/k_j)
gives back the transient method exactly on the imaginary axis.

p-k: G F(i w) Phi = Q_R + i Q_I, approximated off the axis by Q_R + (p / w) Q_I; for each mode
solve p^2 Ms + p (Cs - Q_I/w) + (Ks - Q_R) = 0 and iterate w = Im p to convergence.
k-method: at fixed k, G F Phi = w^2 A(k); (Ms + A(k)) q = Z Ks q with Z = (1 + i g)/w^2 gives the
required structural damping g and V = w b_r / k (paper, Fig. 5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl
from scipy.optimize import linear_sum_assignment

from predictor.aero.wagner import theodorsen
from predictor.errors import ComputationError
from predictor.loci import Crossing, Loci
from predictor.model import Model
from predictor.poles import modal_parameters
from predictor.statespace import Aeroelastic
from predictor.structure import vibration_frequencies
from predictor.tracking import mac


def harmonic_aero(ae: Aeroelastic, speed: float, density: float, omega: float,
                  c_of_k=theodorsen) -> np.ndarray:
    """G F(i omega) Phi (n_q, n_q) complex, with C(k) per strip from ``c_of_k``."""
    a, f = ae.aic, ae.form
    s, c = a.area, a.b_ref
    v, rho = float(speed), float(density)
    q = 0.5 * rho * v * v
    iw = 1j * omega
    k_j = omega / (v * a.inv_b)
    cj = c_of_k(np.maximum(k_j, 1e-9))
    lag = 0.5 * rho * v * s * (a.c_hb * (cj - 1.0)[None, :]) @ (iw * a.h + v * a.w_over_v)
    full = (q * s / c) * a.c_hs + 0.5 * rho * v * s * iw * a.c_hdh + 0.5 * rho * s * c * iw**2 * a.c_hd2h + lag
    return f.g @ full @ f.phi


def _quadratic_poles(ms, cs, ks):
    n = ms.shape[0]
    z, i = np.zeros((n, n)), np.eye(n)
    a = np.block([[i, z], [z, ms]])
    b = np.block([[z, i], [-ks, -cs]])
    w, v = sl.eig(b, a)
    ok = np.isfinite(w)
    return w[ok], v[:n, ok]


@dataclass(frozen=True, slots=True)
class VgCurves:
    """k-method results per mode over the reduced-frequency grid: arrays (n_modes, n_k)."""

    k: np.ndarray
    speed: np.ndarray
    frequency_rad_s: np.ndarray
    g: np.ndarray


def _pk_root(ae: Aeroelastic, v: float, rho: float, ref: complex, ref_vec: np.ndarray | None,
             tol: float, max_iter: int, mode: int) -> tuple[complex, np.ndarray]:
    """Converged p-k root continuing the pole ``ref`` (and eigenvector ``ref_vec``) at speed v."""
    f = ae.form
    w = max(abs(ref.imag), 1e-6)
    for _ in range(max_iter):
        qa = harmonic_aero(ae, max(v, 1e-6), rho, w)
        p, vec = _quadratic_poles(f.ms, f.cs - qa.imag / w, f.ks - qa.real)
        up = p.imag >= -1e-9 * np.abs(p)
        if not np.any(up):
            raise ComputationError(f"p-k: no root in the upper half plane for mode {mode} at V={v:g}")
        p, vec = p[up], vec[:, up]
        vn = vec / np.linalg.norm(vec, axis=0)
        # continuity with the mode's pole at the previous speed (not only its frequency),
        # so that a heavily damped mode does not jump onto a neighbour's root
        cost = np.abs(p - ref) / max(abs(ref), 1e-9)
        if ref_vec is not None:
            cost = cost + (1.0 - mac(np.asarray(ref_vec)[:, None], vn)[0])
        k = int(np.argmin(cost))
        p_sel, v_sel = p[k], vn[:, k]
        if abs(p_sel.imag - w) <= tol * w or p_sel.imag <= 1e-6:
            return complex(p_sel), v_sel
        w = float(p_sel.imag)
    raise ComputationError(f"p-k: mode {mode} did not converge at V={v:g} in {max_iter} iterations")


def pk_loci(model: Model, speeds: np.ndarray, density: float | None = None, n_modes: int | None = None,
            tol: float = 1e-9, max_iter: int = 100) -> Loci:
    """p-k loci with the exact Theodorsen function, same output as the transient loci.

    Each mode is continued from low speed (a coarse run-up below the first requested speed is
    added when that speed is high), so that its identity is kept by pole and eigenvector continuity.
    """
    ae = Aeroelastic(model)
    rho = model.reference.density if density is None else float(density)
    f = ae.form
    wv = vibration_frequencies(model)
    w_modes = wv[wv > 0][: n_modes or None]
    nm = w_modes.size
    speeds = np.asarray(speeds, float)
    runup = np.linspace(0.0, speeds[0], 25, endpoint=False)[1:] if speeds[0] > 0.05 * speeds[-1] else np.zeros(0)
    all_v = np.concatenate([runup, speeds])
    poles = np.zeros((nm, all_v.size), complex)
    vecs: list[np.ndarray | None] = [None] * nm
    by_speed = np.zeros((nm, all_v.size, f.phi.shape[0]), complex)
    for i, v in enumerate(all_v):
        for j in range(nm):
            ref = poles[j, i - 1] if i > 0 else 1j * w_modes[j]
            poles[j, i], vecs[j] = _pk_root(ae, v, rho, ref, vecs[j], tol, max_iter, j + 1)
            h = f.phi @ vecs[j]
            m = int(np.argmax(np.abs(h)))
            by_speed[j, i] = h * np.conj(h[m]) / abs(h[m]) ** 2
    poles = poles[:, runup.size :]
    by_speed = by_speed[:, runup.size :]
    mp = modal_parameters(poles)
    flutter = []
    for j in range(nm):
        z = mp.damping_ratio[j]
        for ic in np.flatnonzero((z[:-1] > 0) & (z[1:] <= 0) & (mp.frequency_rad_s[j, 1:] > 0)):
            lo, hi, zl, zh = speeds[ic], speeds[ic + 1], z[ic], z[ic + 1]
            g: complex = complex(poles[j, ic])
            vec: np.ndarray | None = None
            for _ in range(40):  # regula falsi on zeta(V) = 0 (exact harmonic aerodynamics at zeta = 0)
                v = lo - zl * (hi - lo) / (zh - zl)
                g, vec = _pk_root(ae, v, rho, g, vec, tol, max_iter, j + 1)
                zz = -g.real / abs(g)
                if abs(zz) < 1e-10:
                    break
                lo, zl, hi, zh = (v, zz, hi, zh) if zz > 0 else (lo, zl, v, zz)
            flutter.append(Crossing(j + 1, float(v), float(g.imag)))
    from predictor.loci import _divergence  # the same static divergence as the transient method
    from predictor.tracking import Tracked

    tr = Tracked(speeds, poles, np.zeros((nm, speeds.size, f.n_q), complex), np.ones((nm, speeds.size)),
                 tuple(np.zeros(0) for _ in speeds), np.zeros(0))
    return Loci(model.name, "pk", rho, speeds, poles, mp.frequency_rad_s, mp.damping_ratio,
                mp.decay_coefficient, np.ones((nm, speeds.size)), by_speed[:, 0], by_speed, model.labels,
                tuple(sorted(flutter, key=lambda c: c.speed)), _divergence(ae, rho, tr), (), tr.real_roots,
                wv, np.zeros(0))


def k_method(model: Model, k: np.ndarray | None = None, density: float | None = None,
             n_modes: int | None = None) -> VgCurves:
    """V-g curves: required structural damping g vs speed for each mode, k descending."""
    ae = Aeroelastic(model)
    rho = model.reference.density if density is None else float(density)
    f, a = ae.form, ae.aic
    br = a.b_ref
    k = np.geomspace(3.0, 0.01, 300) if k is None else np.asarray(k, float)
    wv = vibration_frequencies(model)
    nm = int((wv > 0).sum()) if n_modes is None else n_modes
    sp, fr, gg = (np.full((nm, k.size), np.nan) for _ in range(3))
    prev_z: np.ndarray | None = None
    prev_v: np.ndarray | None = None
    for i, kk in enumerate(k):
        # A(k) = G F(i w) Phi / w^2, evaluated at w = 1 with V = b_r / k
        amat = harmonic_aero(ae, br / kk, rho, 1.0)
        z, vec = sl.eig(f.ms + amat, f.ks)
        ok = np.isfinite(z) & (z.real > 0)
        z, vec = z[ok], vec[:, ok]
        vec = vec / np.linalg.norm(vec, axis=0)
        if prev_z is None or prev_v is None:
            order = np.argsort(-z.real)[:nm]  # largest Z = lowest frequency
        else:
            cost = np.abs(z[None, :] - prev_z[:, None]) / np.abs(prev_z[:, None]) + (1 - mac(prev_v, vec))
            if cost.shape[1] < nm:
                break
            _, order = linear_sum_assignment(cost)
        z, vec = z[order], vec[:, order]
        w = 1.0 / np.sqrt(z.real)
        sp[:, i] = w * br / kk
        fr[:, i] = w
        gg[:, i] = z.imag / z.real
        prev_z, prev_v = z, vec
    return VgCurves(k, sp, fr, gg)
