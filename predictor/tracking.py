"""Mode tracking across airspeed by eigenvalue and eigenvector continuity.

At each new speed the tracked modes are assigned to candidate poles (upper half plane and real
axis) by minimising, jointly over all modes (scipy.optimize.linear_sum_assignment),

    cost = |gamma_c - gamma_hat| / |gamma_prev| + (1 - MAC(q_prev, q_c))

where gamma_hat is the linear extrapolation of the mode's last two poles and MAC the modal
assurance criterion of the displacement partitions (cf. Eldred et al., the eigenmode correlation
of GXBeam's ``correlate_eigenmodes``). A step whose assignment is ambiguous (a close second
candidate, a large jump or a low MAC) is bisected until it is clear or the step reaches its
minimum; each step's confidence is kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from predictor.eigen import Eigensolution

REAL_TOL = 1e-7  # |Im gamma| <= REAL_TOL * max(1, |gamma|) counts as a real pole


@dataclass(frozen=True, slots=True)
class TrackingOptions:
    max_relative_jump: float = 0.25  # refine if |gamma - gamma_hat| / |gamma_prev| exceeds this
    min_mac: float = 0.6  # refine if the assigned MAC is below this
    min_confidence: float = 0.5  # refine if 1 - cost/second_cost is below this ...
    clear_cost: float = 0.05  # ... unless the assigned cost is itself below this
    max_bisections: int = 8  # minimum step = step / 2**max_bisections


@dataclass(frozen=True, slots=True)
class Tracked:
    """Tracked modes over the speeds (requested grid plus refinement points, ascending).

    poles (n_modes, n_v) complex, upper half plane (real for a zero-frequency mode);
    vectors (n_modes, n_v, n_q) complex: eigenvector displacement partitions (unit norm);
    confidence (n_modes, n_v): 1 - cost/second-best cost of each step (1 at the first speed);
    real_roots: per speed, the real poles not assigned to a mode (aerodynamic lag roots and the
    divergence root); refined: speeds inserted by refinement.
    """

    speeds: np.ndarray
    poles: np.ndarray
    vectors: np.ndarray
    confidence: np.ndarray
    real_roots: tuple[np.ndarray, ...]
    refined: np.ndarray


def _is_real(g: np.ndarray) -> np.ndarray:
    return np.abs(g.imag) <= REAL_TOL * np.maximum(1.0, np.abs(g))


def candidates(sol: Eigensolution) -> tuple[np.ndarray, np.ndarray]:
    """Poles in the closed upper half plane (real ones made exactly real) and their vectors."""
    g = sol.poles
    real = _is_real(g)
    keep = real | (g.imag > 0)
    g = np.where(real, g.real + 0j, g)[keep]
    return g, sol.vectors[:, keep]


def mac(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """MAC between columns of a (n, p) and b (n, r) -> (p, r); columns unit norm."""
    return np.abs(a.conj().T @ b) ** 2


@dataclass(slots=True)
class _State:
    speed: np.ndarray  # (n_modes,) last two speeds kept as arrays below
    gamma: np.ndarray  # (n_modes,)
    prev_speed: float | None
    prev_gamma: np.ndarray | None
    vec: np.ndarray  # (n_q, n_modes)


def _assign(state: _State, v: float, sol: Eigensolution, opt: TrackingOptions):
    g, vec = candidates(sol)
    if state.prev_gamma is not None and state.prev_speed is not None and state.speed[0] != state.prev_speed:
        slope = (state.gamma - state.prev_gamma) / (state.speed[0] - state.prev_speed)
        g_hat = state.gamma + slope * (v - state.speed[0])
    else:
        g_hat = state.gamma
    scale = np.maximum(np.abs(state.gamma), 1e-9)[:, None]
    jump = np.abs(g[None, :] - g_hat[:, None]) / scale
    m = mac(state.vec, vec)
    cost = jump + (1.0 - m)
    if cost.shape[1] < cost.shape[0]:
        return None
    rows, cols = linear_sum_assignment(cost)
    cols = _rejoin_oscillation(state, g, cols, opt)
    c1 = cost[rows, cols]
    masked = cost.copy()
    masked[rows, cols] = np.inf
    c2 = masked.min(axis=1) if masked.shape[1] > 1 else np.full(rows.size, np.inf)
    conf = np.clip(np.where(np.isfinite(c2), 1.0 - c1 / np.maximum(c2, 1e-300), 1.0), 0.0, 1.0)
    was_osc = ~_is_real(state.gamma)
    # a frequency predicted to halve within the step: approach to the real axis, go finer
    diving = was_osc & (g_hat.imag < 0.5 * state.gamma.imag)
    ok = (
        ~diving
        & (jump[rows, cols] <= opt.max_relative_jump)
        & (m[rows, cols] >= opt.min_mac)
        & ((conf >= opt.min_confidence) | (c1 <= opt.clear_cost))
    )
    assigned = np.zeros(g.size, bool)
    assigned[cols] = True
    real_left = g[~assigned & _is_real(g)].real
    return g[cols], vec[:, cols], conf, bool(ok.all()), np.sort(real_left)


def _rejoin_oscillation(state: _State, g: np.ndarray, cols: np.ndarray, opt: TrackingOptions) -> np.ndarray:
    """A mode on the real axis continues as a newly formed nearby complex pair, if there is one.

    When a pair of poles coalesces on the real axis (frequency -> 0) and one of the real poles
    then meets another real pole, the new complex pair carries the mode on (its frequency rises
    again, as the BAH wing's first mode does just above divergence).
    """
    cols = cols.copy()
    free = np.ones(g.size, bool)
    free[cols] = False
    for j in np.flatnonzero(_is_real(state.gamma)):
        if not _is_real(g[cols[j : j + 1]])[0]:
            continue
        cand = np.flatnonzero(free & ~_is_real(g))
        if cand.size == 0:
            continue
        d = np.abs(g[cand] - state.gamma[j]) / max(abs(state.gamma[j]), 1e-9)
        k = int(np.argmin(d))
        if d[k] <= opt.max_relative_jump:
            free[cols[j]] = True
            cols[j] = cand[k]
            free[cand[k]] = False
    return cols


def track(
    solutions: list[Eigensolution],
    solve_at: Callable[[float], Eigensolution],
    n_modes: int | None = None,
    options: TrackingOptions | None = None,
) -> Tracked:
    """Track the oscillatory modes of the lowest speed through ascending speeds.

    ``solutions`` are the eigen-solutions at the requested speeds (ascending); ``solve_at`` solves
    at any other speed, for refinement. Modes are numbered by ascending frequency at the lowest
    speed; ``n_modes`` keeps only the first ones.
    """
    opt = options or TrackingOptions()
    first = solutions[0]
    g0, v0 = candidates(first)
    osc = np.flatnonzero(~_is_real(g0))
    osc = osc[np.argsort(g0[osc].imag)]
    if n_modes is not None:
        osc = osc[:n_modes]
    nm = osc.size
    state = _State(np.full(nm, first.speed), g0[osc], None, None, v0[:, osc])
    speeds = [first.speed]
    poles = [g0[osc]]
    vecs = [v0[:, osc].T]
    confs = [np.ones(nm)]
    assigned0 = np.zeros(g0.size, bool)
    assigned0[osc] = True
    reals = [np.sort(g0[~assigned0 & _is_real(g0)].real)]
    refined: list[float] = []

    def advance(v: float, sol: Eigensolution, depth: int) -> None:
        res = _assign(state, v, sol, opt)
        if res is not None and (res[3] or depth >= opt.max_bisections):
            g, vec, conf, _, real_left = res
            state.prev_speed, state.prev_gamma = state.speed[0], state.gamma
            state.speed = np.full(nm, v)
            state.gamma, state.vec = g, vec
            speeds.append(v)
            poles.append(g)
            vecs.append(vec.T)
            confs.append(conf)
            reals.append(real_left)
            return
        vm = 0.5 * (state.speed[0] + v)
        refined.append(vm)
        advance(vm, solve_at(vm), depth + 1)
        advance(v, sol, depth + 1)

    for sol in solutions[1:]:
        advance(sol.speed, sol, 0)
    return Tracked(
        speeds=np.array(speeds),
        poles=np.array(poles).T if nm else np.zeros((0, len(speeds)), complex),
        vectors=np.array(vecs).transpose(1, 0, 2) if nm else np.zeros((0, len(speeds), v0.shape[0]), complex),
        confidence=np.array(confs).T if nm else np.zeros((0, len(speeds))),
        real_roots=tuple(reals),
        refined=np.array(sorted(refined)),
    )


def follow(sol: Eigensolution, gamma: complex, vec: np.ndarray) -> tuple[complex, np.ndarray]:
    """The candidate pole of ``sol`` continuing a mode last seen at (gamma, vec)."""
    g, v = candidates(sol)
    cost = np.abs(g - gamma) / max(abs(gamma), 1e-9) + (1.0 - mac(vec[:, None], v)[0])
    i = int(np.argmin(cost))
    return g[i], v[:, i]
