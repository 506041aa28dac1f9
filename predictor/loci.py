"""Frequency-damping loci over airspeed, with flutter, divergence and zero-frequency events."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flutterwatch.predictor.eigen import (
    Eigensolution,
    Method,
    choose_method,
    mode_vectors,
    solve_dense,
)
from flutterwatch.predictor.errors import ComputationError, ConfigError
from flutterwatch.predictor.model import Model
from flutterwatch.predictor.poles import modal_parameters
from flutterwatch.predictor.statespace import Aeroelastic
from flutterwatch.predictor.structure import vibration_frequencies
from flutterwatch.predictor.tracking import (
    Tracked,
    TrackingOptions,
    _is_real,
    follow,
    track,
    track_fast,
)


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
    shapes_by_speed: np.ndarray  # (n_modes, n_shape_speeds, n_cp) complex shapes at shape_speeds
    shape_speeds: (
        np.ndarray
    )  # up to MAX_SHAPE_SPEEDS of ``speeds``, evenly picked, first and last included
    labels: tuple[str, ...]
    flutter: tuple[Crossing, ...]
    divergence: tuple[Divergence, ...]
    zero_frequency: tuple[ZeroFrequency, ...]
    real_roots: tuple[np.ndarray, ...]
    vibration_frequencies_rad_s: np.ndarray
    refined_speeds: np.ndarray
    converged: np.ndarray  # (n_modes, n_speeds) bool: False where a p-k point did not converge

    @property
    def n_unconverged(self) -> int:
        """Points (mode, speed) whose solution did not converge (always 0 for the transient method)."""
        return int((~self.converged).sum())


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


def _shapes_at_points(ae: Aeroelastic, q: np.ndarray) -> np.ndarray:
    """Control-point shapes h = Phi q, largest entry real and 1: q (..., n_q) -> (..., n_cp)."""
    h = q @ ae.form.phi.T
    big = np.take_along_axis(h, np.argmax(np.abs(h), axis=-1)[..., None], axis=-1)
    return np.where(np.abs(big) > 0, h / np.where(np.abs(big) > 0, big, 1.0), h)


MAX_SHAPE_SPEEDS = 200  # shapes are kept (and written) at up to this many speeds


def shape_indices(n_v: int) -> np.ndarray:
    """Indices of the speeds at which mode shapes are kept: up to MAX_SHAPE_SPEEDS, evenly spread."""
    return np.unique(np.linspace(0, n_v - 1, min(n_v, MAX_SHAPE_SPEEDS)).round().astype(int))


def _fill_vectors(
    ae: Aeroelastic, rho: float, tr: Tracked, zeta: np.ndarray, pick: np.ndarray
) -> None:
    """Eigenvectors where they are used and the tracker left them out (NaN): at the shape speeds,
    and at the lower end of every damping-sign change and real-axis transition (the events are
    refined from there). In place, one batch (flutterwatch.predictor.eigen.mode_vectors)."""
    if not tr.vectors.size:
        return
    need = np.zeros(tr.poles.shape, bool)
    need[:, pick] = True
    real = _is_real(tr.poles)
    need[:, :-1] |= ((zeta[:, :-1] > 0) & (zeta[:, 1:] <= 0)) | (real[:, :-1] != real[:, 1:])
    need &= np.isnan(tr.vectors[..., 0].real)
    if need.any():
        j, i = np.nonzero(need)
        tr.vectors[j, i] = mode_vectors(ae, tr.speeds[i], tr.poles[j, i], rho)


def _dense(
    ae: Aeroelastic,
    rho: float,
    speeds: np.ndarray,
    solve_at: Callable[[float], Eigensolution],
    n_modes: int | None,
    options: TrackingOptions | None,
    progress,
) -> Tracked:
    """All poles by LAPACK: eigenvalues only, batched over speeds (the state matrices built at
    once, Aeroelastic.state_matrices); tracking by eigenvalue distance where that is unambiguous
    and by eigenvectors (dense solves) where it is not; the tracked modes' eigenvectors are formed
    where they are used (:func:`_fill_vectors`), from the reduced matrix of Eq. (77)."""
    chunk = 500
    poles = np.zeros((speeds.size, ae.n_states), complex)
    try:
        for i in range(0, speeds.size, chunk):
            poles[i : i + chunk] = np.linalg.eigvals(ae.state_matrices(speeds[i : i + chunk], rho))
            if progress:
                progress(min(i + chunk, speeds.size), speeds.size)
    except ComputationError:  # singular M': generalized eigenproblems with vectors, one by one
        sols = [solve_at(float(v)) for v in speeds]
        if progress:
            progress(speeds.size, speeds.size)
        return track(sols, solve_at, n_modes=n_modes, options=options)
    return track_fast(speeds, poles, solve_at, n_modes=n_modes, options=options)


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
        tr = _dense(ae, rho, speeds, solve_at, n_modes, options, progress)
    mp = modal_parameters(tr.poles)
    pick = shape_indices(tr.speeds.size)
    _fill_vectors(ae, rho, tr, mp.damping_ratio, pick)
    flutter = _flutter(tr, mp.damping_ratio, solve_at)
    zero = _zero_frequency(tr, solve_at)
    div = _divergence(ae, rho, tr)
    by_speed = _shapes_at_points(ae, tr.vectors[:, pick])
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
        shape_speeds=tr.speeds[pick],
        labels=model.labels,
        flutter=flutter,
        divergence=div,
        zero_frequency=zero,
        real_roots=tr.real_roots,
        vibration_frequencies_rad_s=wv,
        refined_speeds=tr.refined,
        converged=np.ones(tr.poles.shape, bool),
    )


def _continued(
    ae: Aeroelastic,
    rho: float,
    speeds: np.ndarray,
    n_modes: int | None,
    options: TrackingOptions | None,
    progress,
) -> Tracked:
    """Large systems: modes from one dense solution at the first speed, then per-mode shifted
    inverse iteration (flutterwatch.predictor.continuation) through the speeds."""
    from flutterwatch.predictor.continuation import continue_modes
    from flutterwatch.predictor.tracking import candidates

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
    return Tracked(
        c.speeds, c.poles, c.vectors, c.confidence, tuple(np.zeros(0) for _ in c.speeds), c.refined
    )


def _flutter(
    tr: Tracked, zeta: np.ndarray, solve_at: Callable[[float], Eigensolution]
) -> tuple[Crossing, ...]:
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


def _zero_frequency(
    tr: Tracked, solve_at: Callable[[float], Eigensolution]
) -> tuple[ZeroFrequency, ...]:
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
                out.append(
                    ZeroFrequency(j + 1, start if start is not None else float(tr.speeds[0]), edge)
                )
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
        confirmed = bool(before.size and after.size and np.sum(before > 0) < np.sum(after > 0))
        out.append(Divergence(v, float(q), confirmed))
    return tuple(out)
