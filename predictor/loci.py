"""Frequency-damping loci over airspeed, with flutter, divergence and zero-frequency events."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from predictor.eigen import Eigensolution, Method, choose_method, solve_dense, solve_dense_batch
from predictor.errors import ConfigError
from predictor.model import Model
from predictor.poles import modal_parameters
from predictor.statespace import Aeroelastic
from predictor.structure import vibration_frequencies
from predictor.tracking import Tracked, TrackingOptions, _is_real, follow, track


@dataclass(frozen=True, slots=True)
class Crossing:
    """A mode's damping crossing zero (flutter onset) at ``speed`` with ``frequency_rad_s``."""

    mode: int
    speed: float
    frequency_rad_s: float


@dataclass(frozen=True, slots=True)
class Divergence:
    speed: float
    dynamic_pressure: float
    root_crossing_confirmed: bool  # a real root of Eq. (53) was seen crossing zero there


@dataclass(frozen=True, slots=True)
class ZeroFrequency:
    """Speeds between which a mode's pair of poles is real (its frequency vanishes)."""

    mode: int
    start_speed: float
    end_speed: float | None  # None: still real at the last speed


@dataclass(frozen=True, slots=True)
class Loci:
    """Tracked modes with derived modal parameters; arrays (n_modes, n_speeds)."""

    model_name: str
    method: str
    density: float
    speeds: np.ndarray
    poles: np.ndarray
    frequency_rad_s: np.ndarray
    damping_ratio: np.ndarray
    decay_coefficient: np.ndarray
    confidence: np.ndarray
    shapes: np.ndarray  # (n_modes, n_cp) complex control-point shapes at the lowest speed
    shapes_by_speed: np.ndarray  # (n_modes, n_speeds, n_cp) complex control-point shapes
    labels: tuple[str, ...]
    flutter: tuple[Crossing, ...]
    divergence: tuple[Divergence, ...]
    zero_frequency: tuple[ZeroFrequency, ...]
    real_roots: tuple[np.ndarray, ...]
    vibration_frequencies_rad_s: np.ndarray
    refined_speeds: np.ndarray


def parse_speeds(text: str) -> np.ndarray:
    """``START:STOP:STEP`` (inclusive of STOP when it falls on the grid) -> ascending speeds."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ConfigError(f"--speeds must be START:STOP:STEP, got {text!r}")
    try:
        a, b, h = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"--speeds must be numbers START:STOP:STEP, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(h)):
        raise ConfigError(f"--speeds must be finite numbers START:STOP:STEP, got {text!r}")
    if not (a >= 0 and b > a and h > 0):
        raise ConfigError(f"--speeds needs 0 <= START < STOP and STEP > 0, got {text!r}")
    count = (b - a) / h
    if not count < 200_000:
        raise ConfigError(f"--speeds {text!r} gives {count:.3g} speeds; need 2 to 200000")
    n = int(np.floor(count + 1e-9)) + 1
    if n < 2:
        raise ConfigError(f"--speeds gives {n} speeds; need 2 to 200000")
    return a + h * np.arange(n)


def _shape_at_points(ae: Aeroelastic, q: np.ndarray) -> np.ndarray:
    h = ae.form.phi @ q
    i = int(np.argmax(np.abs(h)))
    return h * (np.abs(h[i]) / h[i]) / np.abs(h[i]) if abs(h[i]) > 0 else h


def _bisect(pred: Callable[[float], bool], lo: float, hi: float, tol: float) -> float:
    """Boundary between pred(lo) == False and pred(hi) == True."""
    for _ in range(60):
        if hi - lo <= tol:
            break
        mid = 0.5 * (lo + hi)
        if pred(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def compute_loci(
    model: Model,
    speeds: np.ndarray,
    density: float | None = None,
    method: Method = "auto",
    n_modes: int | None = None,
    options: TrackingOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Loci:
    """Transient (Rodden-Stahl) loci: eigenvalues per speed, tracking, flutter and divergence."""
    speeds = np.asarray(speeds, dtype=float)
    if speeds.ndim != 1 or speeds.size < 2 or np.any(np.diff(speeds) <= 0) or speeds[0] < 0:
        raise ConfigError("speeds must be >= 0, strictly ascending, at least two")
    ae = Aeroelastic(model)
    rho = model.reference.density if density is None else float(density)
    if not rho > 0:
        raise ConfigError(f"density must be > 0, got {rho}")
    wv = vibration_frequencies(model)

    def solve_at(v: float) -> Eigensolution:
        # single solves (refinement, flutter and zero-frequency bisection) are dense at any size:
        # a few per event, and every pole is a candidate for the mode being followed
        return solve_dense(ae.matrices(v, rho))

    if choose_method(2 * ae.n_q + ae.alpha.size * ae.n_strips, method) == "shift-invert":
        tr = _continued(ae, rho, speeds, n_modes, options, progress)
    else:
        sols: list[Eigensolution] = []
        chunk = 250
        for i in range(0, speeds.size, chunk):
            sols += solve_dense_batch([ae.matrices(v, rho) for v in speeds[i : i + chunk]])
            if progress:
                progress(min(i + chunk, speeds.size), speeds.size)
        tr = track(sols, solve_at, n_modes=n_modes, options=options)
    mp = modal_parameters(tr.poles)
    flutter = _flutter(tr, mp.damping_ratio, solve_at)
    zero = _zero_frequency(tr, solve_at)
    div = _divergence(ae, rho, tr)
    by_speed = np.array([[_shape_at_points(ae, q) for q in tr.vectors[j]] for j in range(tr.vectors.shape[0])])
    by_speed = by_speed.reshape(tr.vectors.shape[0], tr.speeds.size, ae.form.phi.shape[0])
    return Loci(
        model_name=model.name,
        method="transient",
        density=rho,
        speeds=tr.speeds,
        poles=tr.poles,
        frequency_rad_s=mp.frequency_rad_s,
        damping_ratio=mp.damping_ratio,
        decay_coefficient=mp.decay_coefficient,
        confidence=tr.confidence,
        shapes=by_speed[:, 0],
        shapes_by_speed=by_speed,
        labels=model.labels,
        flutter=flutter,
        divergence=div,
        zero_frequency=zero,
        real_roots=tr.real_roots,
        vibration_frequencies_rad_s=wv,
        refined_speeds=tr.refined,
    )


def _continued(ae: Aeroelastic, rho: float, speeds: np.ndarray, n_modes: int | None,
               options: TrackingOptions | None, progress) -> Tracked:
    """Large systems: modes from one dense solution at the first speed, then per-mode shifted
    inverse iteration (predictor.continuation) through the speeds."""
    from predictor.continuation import continue_modes
    from predictor.tracking import candidates

    first = solve_dense(ae.matrices(speeds[0], rho))
    g0, v0 = candidates(first)
    osc = np.flatnonzero(~_is_real(g0))
    osc = osc[np.argsort(g0[osc].imag)][: n_modes or None]
    done = [0]

    def mats(v: float):
        done[0] += 1
        if progress and done[0] % 25 == 0:
            progress(min(done[0], speeds.size), speeds.size)
        return ae.matrices(v, rho)

    c = continue_modes(mats, speeds, g0[osc], v0[:, osc], options)
    if progress:
        progress(speeds.size, speeds.size)
    # real roots are not computed along the way (only the modes are continued): divergence
    # comes from the static problem and is confirmed by real-shift solves (Eq. 75) below
    return Tracked(c.speeds, c.poles, c.vectors, c.confidence,
                   tuple(np.zeros(0) for _ in c.speeds), c.refined)


def _flutter(tr: Tracked, zeta: np.ndarray, solve_at: Callable[[float], Eigensolution]) -> tuple[Crossing, ...]:
    out = []
    for j in range(tr.poles.shape[0]):
        for i in np.flatnonzero((zeta[j, :-1] > 0) & (zeta[j, 1:] <= 0)):
            g_lo, g_hi = tr.poles[j, i], tr.poles[j, i + 1]
            if _is_real(np.array([g_lo, g_hi])).any():
                continue  # a real pole going unstable is divergence-like, not flutter
            v_lo, v_hi = tr.speeds[i], tr.speeds[i + 1]
            z_lo, z_hi = zeta[j, i], zeta[j, i + 1]
            vec = tr.vectors[j, i]
            # regula falsi on zeta(V) = 0, following the mode from its lower bracket
            v = v_lo - z_lo * (v_hi - v_lo) / (z_hi - z_lo)
            g = g_lo + (g_hi - g_lo) * (v - v_lo) / (v_hi - v_lo)
            for _ in range(30):
                g, vec = follow(solve_at(v), g, vec)
                z = -g.real / abs(g)
                if abs(z) < 1e-10 or v_hi - v_lo < 1e-9 * v_hi:
                    break
                if z > 0:
                    v_lo, z_lo = v, z
                else:
                    v_hi, z_hi = v, z
                v = v_lo - z_lo * (v_hi - v_lo) / (z_hi - z_lo)
            out.append(Crossing(j + 1, float(v), float(abs(g.imag))))
    return tuple(sorted(out, key=lambda c: c.speed))


def _zero_frequency(tr: Tracked, solve_at: Callable[[float], Eigensolution]) -> tuple[ZeroFrequency, ...]:
    out = []
    for j in range(tr.poles.shape[0]):
        real = _is_real(tr.poles[j])
        edges = np.flatnonzero(np.diff(real.astype(int)) != 0)
        start: float | None = None
        for i in edges:
            lo, hi = tr.speeds[i], tr.speeds[i + 1]
            g_ref, vec = tr.poles[j, i], tr.vectors[j, i]
            becomes_real = bool(real[i + 1])

            def is_real_at(v: float, g_ref=g_ref, vec=vec, want=becomes_real) -> bool:
                g, _ = follow(solve_at(v), g_ref, vec)
                return bool(_is_real(np.array([g]))[0]) == want

            edge = _bisect(is_real_at, lo, hi, tol=1e-6 * max(hi, 1.0))
            if becomes_real:
                start = edge
            else:
                out.append(ZeroFrequency(j + 1, start if start is not None else float(tr.speeds[0]), edge))
                start = None
        if start is not None:
            out.append(ZeroFrequency(j + 1, start, None))
    return tuple(out)


def _divergence(ae: Aeroelastic, rho: float, tr: Tracked) -> tuple[Divergence, ...]:
    out = []
    for q in ae.divergence_dynamic_pressures():
        v = float(np.sqrt(2 * q / rho))
        if not tr.speeds[0] <= v <= tr.speeds[-1]:
            continue
        i = int(np.searchsorted(tr.speeds, v))
        before, after = tr.real_roots[max(i - 1, 0)], tr.real_roots[min(i, len(tr.real_roots) - 1)]
        confirmed = bool(
            before.size and after.size and np.sum(before > 0) < np.sum(after > 0)
        )
        out.append(Divergence(v, float(q), confirmed))
    return tuple(out)
