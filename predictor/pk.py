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

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl
from scipy.optimize import linear_sum_assignment

from flutterwatch.predictor.aero.wagner import theodorsen
from flutterwatch.predictor.loci import Crossing, Loci, shape_indices
from flutterwatch.predictor.model import Model
from flutterwatch.predictor.poles import modal_parameters
from flutterwatch.predictor.statespace import Aeroelastic
from flutterwatch.predictor.structure import vibration_frequencies
from flutterwatch.predictor.tracking import mac


def harmonic_aero(
    ae: Aeroelastic, speed: float, density: float, omega: float, c_of_k=theodorsen
) -> np.ndarray:
    """G F(i omega) Phi (n_q, n_q) complex, with C(k) per strip from ``c_of_k``."""
    a, f = ae.aic, ae.form
    s, c = a.area, a.b_ref
    v, rho = float(speed), float(density)
    q = 0.5 * rho * v * v
    iw = 1j * omega
    k_j = omega / (v * a.inv_b)
    cj = c_of_k(np.maximum(k_j, 1e-9))
    lag = 0.5 * rho * v * s * (a.c_hb * (cj - 1.0)[None, :]) @ (iw * a.h + v * a.w_over_v)
    full = (
        (q * s / c) * a.c_hs
        + 0.5 * rho * v * s * iw * a.c_hdh
        + 0.5 * rho * s * c * iw**2 * a.c_hd2h
        + lag
    )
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


@dataclass(frozen=True, slots=True)
class PkRoot:
    """One p-k solution: the pole, its unit eigenvector (n_q,), whether |Im p - w| met the
    tolerance, and the number of quadratic eigenproblems solved."""

    pole: complex
    vector: np.ndarray
    converged: bool
    iterations: int


def _pk_root(
    ae: Aeroelastic,
    v: float,
    rho: float,
    ref: complex,
    ref_vec: np.ndarray | None,
    tol: float,
    max_iter: int,
) -> PkRoot:
    """The p-k root at speed v continuing the pole ``ref`` (and eigenvector ``ref_vec``).

    The matching condition w = Im p(w) is solved as r(w) = Im p(w) - w = 0: a fixed-point step
    first, then secant steps on r (superlinear where the fixed point contracts slowly, e.g. a
    heavily damped mode whose Im p depends strongly on w), each step limited to half of w; a
    secant step that does not reduce |r| is replaced by a relaxed fixed-point step. Never raises
    for non-convergence: the best iterate (smallest |r|) is returned with ``converged=False``.
    """
    f = ae.form
    w = max(abs(ref.imag), 1e-6)
    best: tuple[float, complex, np.ndarray] | None = None
    w_old = r_old = None
    relax = 1.0
    for it in range(1, max_iter + 1):
        qa = harmonic_aero(ae, max(v, 1e-6), rho, w)
        p, vec = _quadratic_poles(f.ms, f.cs - qa.imag / w, f.ks - qa.real)
        up = p.imag >= -1e-9 * np.abs(p)
        if not np.any(up):
            break  # no root in the upper half plane: reported as not converged
        p, vec = p[up], vec[:, up]
        vn = vec / np.linalg.norm(vec, axis=0)
        # continuity with the mode's pole at the previous speed (not only its frequency),
        # so that a heavily damped mode does not jump onto a neighbour's root
        cost = np.abs(p - ref) / max(abs(ref), 1e-9)
        if ref_vec is not None:
            cost = cost + (1.0 - mac(np.asarray(ref_vec)[:, None], vn)[0])
        k = int(np.argmin(cost))
        p_sel, v_sel = complex(p[k]), vn[:, k]
        r = p_sel.imag - w
        if p_sel.imag <= 1e-6:  # the pair has become real (zero frequency): no matching condition
            return PkRoot(p_sel, v_sel, True, it)
        if abs(r) <= tol * w:
            return PkRoot(p_sel, v_sel, True, it)
        if best is None or abs(r) < best[0]:
            best = (abs(r), p_sel, v_sel)
        elif r_old is not None and abs(r) >= abs(r_old):
            relax *= 0.5  # the last step made things worse: damp the next one
        step = r  # fixed point: w <- Im p
        if w_old is not None and r_old is not None and r != r_old and relax == 1.0:
            step = -r * (w - w_old) / (r - r_old)  # secant on r(w)
        step = relax * float(np.clip(step, -0.5 * w, 0.5 * w))
        w_old, r_old = w, r
        w = max(w + step, 1e-6)
    if best is None:
        return PkRoot(
            complex(ref),
            np.asarray(ref_vec) if ref_vec is not None else np.zeros(f.n_q),
            False,
            max_iter,
        )
    return PkRoot(best[1], best[2], False, max_iter)


def pk_loci(
    model: Model,
    speeds: np.ndarray,
    density: float | None = None,
    n_modes: int | None = None,
    tol: float = 1e-9,
    max_iter: int = 100,
    progress: Callable[[int, int], None] | None = None,
) -> Loci:
    """p-k loci with the exact Theodorsen function, same output as the transient loci.

    Each mode is continued from low speed (a coarse run-up below the first requested speed is
    added when that speed is high), so that its identity is kept by pole and eigenvector
    continuity; each solve starts from the linear extrapolation of the mode's last two converged
    poles. A point where the matching condition does not converge in ``max_iter`` iterations is
    kept (its best iterate) and flagged in ``Loci.converged``; the next speed continues from the
    last converged pole. Nothing is raised for non-convergence.
    """
    ae = Aeroelastic(model)
    rho = model.reference.density if density is None else float(density)
    f = ae.form
    wv = vibration_frequencies(model)
    w_modes = wv[wv > 0][: n_modes or None]
    nm = w_modes.size
    speeds = np.asarray(speeds, float)
    runup = (
        np.linspace(0.0, speeds[0], 25, endpoint=False)[1:]
        if speeds[0] > 0.05 * speeds[-1]
        else np.zeros(0)
    )
    all_v = np.concatenate([runup, speeds])
    poles = np.zeros((nm, all_v.size), complex)
    conv = np.ones((nm, all_v.size), bool)
    by_speed = np.zeros((nm, all_v.size, f.phi.shape[0]), complex)
    for j in range(nm):
        if progress:  # (done, total) speeds x modes, after each mode: the caller shows it
            progress(j * all_v.size, nm * all_v.size)
        hist: list[tuple[float, complex]] = []  # last converged (speed, pole) pairs
        vec: np.ndarray | None = None
        for i, v in enumerate(all_v):
            if not hist:
                ref = 1j * w_modes[j]
            elif len(hist) == 1 or hist[-1][0] == hist[-2][0]:
                ref = hist[-1][1]
            else:  # secant prediction from the neighbouring converged speeds
                (v1, g1), (v2, g2) = hist[-2], hist[-1]
                ref = g2 + (g2 - g1) * (v - v2) / (v2 - v1)
            root = _pk_root(ae, v, rho, ref, vec, tol, max_iter)
            poles[j, i], conv[j, i] = root.pole, root.converged
            if root.converged:
                vec = root.vector
                hist = (hist + [(float(v), root.pole)])[-2:]
            h = f.phi @ root.vector
            m = int(np.argmax(np.abs(h)))
            by_speed[j, i] = h * np.conj(h[m]) / abs(h[m]) ** 2 if abs(h[m]) > 0 else h
    poles, conv, by_speed = poles[:, runup.size :], conv[:, runup.size :], by_speed[:, runup.size :]
    mp = modal_parameters(poles)
    flutter = _pk_flutter(ae, rho, speeds, poles, conv, mp, tol, max_iter)
    from flutterwatch.predictor.loci import (
        _divergence,  # the same static divergence as the transient method
    )
    from flutterwatch.predictor.tracking import Tracked

    if progress:
        progress(nm * all_v.size, nm * all_v.size)
    tr = Tracked(
        speeds,
        poles,
        np.zeros((nm, speeds.size, f.n_q), complex),
        np.ones((nm, speeds.size)),
        tuple(np.zeros(0) for _ in speeds),
        np.zeros(0),
    )
    pick = shape_indices(speeds.size)
    return Loci(
        model.name,
        "pk",
        rho,
        speeds,
        poles,
        mp.frequency_rad_s,
        mp.damping_ratio,
        mp.decay_coefficient,
        np.ones((nm, speeds.size)),
        by_speed[:, 0],
        by_speed[:, pick],
        speeds[pick],
        model.labels,
        flutter,
        _divergence(ae, rho, tr),
        (),
        tr.real_roots,
        wv,
        np.zeros(0),
        conv,
    )


def _pk_flutter(
    ae: Aeroelastic,
    rho: float,
    speeds: np.ndarray,
    poles: np.ndarray,
    conv: np.ndarray,
    mp,
    tol: float,
    max_iter: int,
) -> tuple[Crossing, ...]:
    """Zero-damping crossings refined by regula falsi on re-solved p-k roots (exact harmonic
    aerodynamics at zeta = 0). A bracket is searched between converged points only: a
    non-converged point in between is skipped over, not trusted."""
    out = []
    for j in range(poles.shape[0]):
        ok = np.flatnonzero(conv[j])
        z = mp.damping_ratio[j, ok]
        wf = mp.frequency_rad_s[j, ok]
        for ic in np.flatnonzero((z[:-1] > 0) & (z[1:] <= 0) & (wf[1:] > 0)):
            a, b = ok[ic], ok[ic + 1]
            lo, hi, zl, zh = speeds[a], speeds[b], z[ic], z[ic + 1]
            g: complex = complex(poles[j, a])
            vec: np.ndarray | None = None
            v = lo
            for _ in range(40):
                v = lo - zl * (hi - lo) / (zh - zl)
                root = _pk_root(ae, v, rho, g, vec, tol, max_iter)
                g, vec = root.pole, root.vector
                zz = -g.real / abs(g)
                if abs(zz) < 1e-10 or hi - lo < 1e-9 * hi:
                    break
                lo, zl, hi, zh = (v, zz, hi, zh) if zz > 0 else (lo, zl, v, zz)
            out.append(Crossing(j + 1, float(v), float(g.imag)))
    return tuple(sorted(out, key=lambda c: c.speed))


def k_method(
    model: Model,
    k: np.ndarray | None = None,
    density: float | None = None,
    n_modes: int | None = None,
) -> VgCurves:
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
            cost = np.abs(z[None, :] - prev_z[:, None]) / np.abs(prev_z[:, None]) + (
                1 - mac(prev_v, vec)
            )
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
