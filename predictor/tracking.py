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

from flutterwatch.predictor.eigen import Eigensolution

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
    n_real: int = 0  # real candidates at the last accepted speed (tracked or not)


def _assign(state: _State, v: float, sol: Eigensolution, opt: TrackingOptions):
    g, vec = candidates(sol)
    if (
        state.prev_gamma is not None
        and state.prev_speed is not None
        and state.speed[0] != state.prev_speed
    ):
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
    ok &= ~_pair_forming(state, g, cols, assigned, opt)
    real_left = g[~assigned & _is_real(g)].real
    return g[cols], vec[:, cols], conf, bool(ok.all()), np.sort(real_left)


def _pair_forming(
    state: _State, g: np.ndarray, cols: np.ndarray, assigned: np.ndarray, opt: TrackingOptions
) -> np.ndarray:
    """Tracked real (zero-frequency) modes next to a complex pair that formed within the step
    (two real candidates fewer than at the last speed): the step is refined until the pair is
    caught where it forms, close enough for :func:`_rejoin_oscillation` to carry the mode on it.
    Without this the outcome depended on the grid (whether a grid speed fell just after the
    pair formed): the BAH wing's mode 1 rejoined on a 10 ft/s grid but not on a 0.82 ft/s one."""
    out = np.zeros(cols.size, bool)
    if state.n_real - int(_is_real(g).sum()) < 2:
        return out
    free_osc = np.flatnonzero(~assigned & ~_is_real(g))
    for j in np.flatnonzero(_is_real(state.gamma) & _is_real(g[cols])):
        d = np.abs(g[free_osc] - state.gamma[j]) / max(abs(state.gamma[j]), 1e-9)
        out[j] = bool(np.any(d <= 2 * opt.max_relative_jump))
    return out


def _rejoin_oscillation(
    state: _State, g: np.ndarray, cols: np.ndarray, opt: TrackingOptions
) -> np.ndarray:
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


class _Tracker:
    """The sequential tracker: state of the tracked modes and the accepted steps so far."""

    def __init__(self, first: Eigensolution, n_modes: int | None, opt: TrackingOptions):
        self.opt = opt
        g0, v0 = candidates(first)
        osc = np.flatnonzero(~_is_real(g0))
        osc = osc[np.argsort(g0[osc].imag)]
        if n_modes is not None:
            osc = osc[:n_modes]
        self.nm = osc.size
        self.n_q = v0.shape[0]
        self.state = _State(np.full(self.nm, first.speed), g0[osc], None, None, v0[:, osc])
        self.has_vec = True
        self.speeds = [first.speed]
        self.poles = [g0[osc]]
        self.vecs: list[np.ndarray | None] = [v0[:, osc].T]
        self.confs = [np.ones(self.nm)]
        assigned0 = np.zeros(g0.size, bool)
        assigned0[osc] = True
        self.reals = [np.sort(g0[~assigned0 & _is_real(g0)].real)]
        self.state.n_real = int(_is_real(g0).sum())
        self.refined: list[float] = []

    def _accept(
        self,
        v: float,
        g: np.ndarray,
        vec: np.ndarray | None,
        conf: np.ndarray,
        real_left: np.ndarray,
    ) -> None:
        st = self.state
        st.prev_speed, st.prev_gamma = st.speed[0], st.gamma
        switched = _is_real(st.gamma) != _is_real(g)
        if switched.any():
            # a mode that left or joined the real axis in this step: no secant through the switch
            # (the jump onto a newly formed pair is not a rate of change to extrapolate)
            st.prev_gamma = np.where(switched, g, st.gamma)
        st.speed = np.full(self.nm, v)
        st.gamma = g
        st.n_real = int(real_left.size + _is_real(g).sum())
        if vec is not None:
            st.vec = vec
        self.has_vec = vec is not None
        self.speeds.append(v)
        self.poles.append(g)
        self.vecs.append(None if vec is None else vec.T)
        self.confs.append(conf)
        self.reals.append(real_left)

    def advance(
        self,
        v: float,
        sol: Eigensolution,
        solve_at: Callable[[float], Eigensolution],
        depth: int = 0,
    ) -> None:
        """One step to speed v with eigenvectors (joint assignment), bisected while ambiguous."""
        res = _assign(self.state, v, sol, self.opt)
        if res is not None and (res[3] or depth >= self.opt.max_bisections):
            g, vec, conf, _, real_left = res
            self._accept(v, g, vec, conf, real_left)
            return
        vm = 0.5 * (self.state.speed[0] + v)
        self.refined.append(vm)
        self.advance(vm, solve_at(vm), solve_at, depth + 1)
        self.advance(v, sol, solve_at, depth + 1)

    def attach_vectors(self, sol: Eigensolution) -> None:
        """Eigenvectors of the tracked modes at the last accepted speed, from a solution there."""
        g, vec = candidates(sol)
        idx = np.array([int(np.argmin(np.abs(g - x))) for x in self.state.gamma], int)
        self.state.vec = vec[:, idx]
        self.vecs[-1] = vec[:, idx].T
        self.has_vec = True

    def result(self) -> Tracked:
        nm = self.nm
        n_v = len(self.speeds)
        vecs = np.full((n_v, nm, self.n_q), np.nan + 0j)
        for i, x in enumerate(self.vecs):
            if x is not None:
                vecs[i] = x
        return Tracked(
            speeds=np.array(self.speeds),
            poles=np.array(self.poles).T if nm else np.zeros((0, n_v), complex),
            vectors=vecs.transpose(1, 0, 2),
            confidence=np.array(self.confs).T if nm else np.zeros((0, n_v)),
            real_roots=tuple(self.reals),
            refined=np.array(sorted(self.refined)),
        )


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
    tr = _Tracker(solutions[0], n_modes, options or TrackingOptions())
    for sol in solutions[1:]:
        tr.advance(sol.speed, sol, solve_at)
    return tr.result()


# ------------------------------------------------------------------------------------------------
# fast path: eigenvalues only where the continuation is unambiguous

FAST_RATIO = 0.2  # a step is clear if the nearest new pole is 5x nearer than the second nearest
FAST_JUMP = 0.05  # ... moved by at most 5 % of its modulus, and its frequency fell by under 25 %


def candidate_poles(g: np.ndarray) -> np.ndarray:
    """The poles :func:`candidates` keeps (closed upper half plane, real ones exactly real)."""
    real = _is_real(g)
    keep = real | (g.imag > 0)
    return np.where(real, g.real + 0j, g)[keep]


@dataclass(frozen=True, slots=True)
class _Links:
    cand: np.ndarray  # (n_v, n_c) candidate poles per speed, NaN padded
    nearest: np.ndarray  # (n_v, n_c): index at speed i of the continuation of candidate c at i - 1
    clear: np.ndarray  # (n_v, n_c): that continuation is unambiguous (row 0: False)
    conf: np.ndarray  # (n_v, n_c): 1 - d_nearest / d_second
    reals: tuple[np.ndarray, ...]  # sorted real candidates per speed
    real: np.ndarray  # (n_v, n_c): candidate is real


def _links(poles: np.ndarray, rejoin: float, chunk: int = 500) -> _Links:
    """Nearest-neighbour links between consecutive speeds' poles (n_v, n), for all speeds at once."""
    poles = np.asarray(poles, complex)
    real_all = _is_real(poles)
    keep = real_all | (poles.imag > 0)
    order = np.argsort(~keep, axis=1, kind="stable")  # the kept poles first, in their order
    n_keep = keep.sum(axis=1)
    nc = max(2, int(n_keep.max()))
    cand = np.take_along_axis(np.where(real_all, poles.real + 0j, poles), order, axis=1)[:, :nc]
    cand[np.arange(nc)[None, :] >= n_keep[:, None]] = np.nan
    n_v = cand.shape[0]
    nearest = np.zeros((n_v, nc), int)
    clear = np.zeros((n_v, nc), bool)
    conf = np.zeros((n_v, nc))
    cols = np.arange(nc)
    for a in range(1, n_v, chunk):
        b = min(a + chunk, n_v)
        old, new = cand[a - 1 : b - 1], cand[a:b]
        d = np.abs(new[:, None, :] - old[:, :, None])  # (steps, old, new)
        d[np.isnan(d)] = np.inf
        nn = np.argmin(d, axis=2)
        part = np.partition(d, 1, axis=2)
        d1, d2 = part[..., 0], part[..., 1]
        back = np.argmin(d, axis=1)  # nearest old candidate of every new one
        mutual = np.take_along_axis(back, nn, axis=1) == cols[None, :]
        g_new = np.take_along_axis(new, nn, axis=1)
        with np.errstate(invalid="ignore"):
            old_real = np.abs(old.imag) <= REAL_TOL * np.maximum(1.0, np.abs(old))
            new_real = np.abs(new.imag) <= REAL_TOL * np.maximum(1.0, np.abs(new))
            g_new_real = np.take_along_axis(new_real, nn, axis=1)
            osc = ~old_real & ~g_new_real & ~np.isnan(old)
            # a real (zero-frequency) mode stays real unless a complex pair forms next to it,
            # which the eigenvector tracker handles (it carries the mode onto that pair)
            pair_near = ((d <= 2 * rejoin * np.abs(old)[:, :, None]) & ~new_real[:, None, :]).any(
                axis=2
            )
            stays_real = old_real & g_new_real & ~pair_near
            ok = (
                mutual
                & (osc & (g_new.imag >= 0.75 * old.imag) | stays_real)
                & (d1 <= FAST_RATIO * d2)
                & (d1 <= FAST_JUMP * np.abs(old))
            )
        nearest[a:b], clear[a:b] = nn, ok
        conf[a:b] = np.where(np.isfinite(d2), 1.0 - d1 / np.where(np.isfinite(d2), d2, 1.0), 1.0)
    with np.errstate(invalid="ignore"):
        rv = np.sort(np.where(_is_real(cand), cand.real, np.nan), axis=1)  # NaN sorts last
    n_real = (~np.isnan(rv)).sum(axis=1)
    reals = tuple(rv[i, : n_real[i]] for i in range(n_v))
    return _Links(cand, nearest, clear, conf, reals, _is_real(cand))


def _positions(row: np.ndarray, gamma: np.ndarray) -> np.ndarray | None:
    """Indices in ``row`` of the poles ``gamma`` (same poles from another solver call), or None."""
    d = np.abs(row[None, :] - gamma[:, None])
    d[np.isnan(d)] = np.inf
    idx = np.argmin(d, axis=1)
    tol = 1e-8 * np.maximum(1.0, np.abs(gamma))
    if np.any(d[np.arange(idx.size), idx] > tol) or np.unique(idx).size != idx.size:
        return None
    return idx


def track_fast(
    speeds: np.ndarray,
    poles: np.ndarray,
    solve_at: Callable[[float], Eigensolution],
    n_modes: int | None = None,
    options: TrackingOptions | None = None,
) -> Tracked:
    """:func:`track` from eigenvalues only (``poles`` (n_v, n): all poles at each speed).

    A step where every tracked mode's continuation is unambiguous by eigenvalue distance alone
    (mutual nearest neighbours, the nearest FAST_RATIO times nearer than the second, a small
    jump, no dive toward the real axis) is taken without eigenvectors; any other step goes to
    the eigenvector tracker of :func:`track` (``solve_at`` solves with vectors, bisection as
    usual). ``Tracked.vectors`` is NaN at the steps taken without vectors: fill them with
    :func:`flutterwatch.predictor.eigen.mode_vectors`. Confidence of a fast step: 1 - d_1/d_2 (>= 0.8).
    """
    opt = options or TrackingOptions()
    links = _links(poles, opt.max_relative_jump)
    tr = _Tracker(solve_at(float(speeds[0])), n_modes, opt)
    if tr.nm == 0:
        for i in range(1, speeds.size):
            tr._accept(float(speeds[i]), np.zeros(0, complex), None, np.zeros(0), links.reals[i])
        return tr.result()
    cols = _positions(links.cand[0], tr.state.gamma)
    for i in range(1, speeds.size):
        v = float(speeds[i])
        if cols is not None and links.clear[i, cols].all():
            cols = links.nearest[i, cols]
            g = links.cand[i, cols]
            real_left = links.reals[i]
            if links.real[i, cols].any():  # a tracked zero-frequency mode is not a free real root
                free = np.ones(links.cand.shape[1], bool)
                free[cols] = False
                row = links.cand[i]
                real_left = np.sort(row[free & links.real[i]].real)
            tr._accept(v, g, None, links.conf[i, cols], real_left)
            continue
        if not tr.has_vec:
            tr.attach_vectors(solve_at(tr.speeds[-1]))
        tr.advance(v, solve_at(v), solve_at)
        cols = _positions(links.cand[i], tr.state.gamma)
    return tr.result()


def follow(sol: Eigensolution, gamma: complex, vec: np.ndarray) -> tuple[complex, np.ndarray]:
    """The candidate pole of ``sol`` continuing a mode last seen at (gamma, vec)."""
    g, v = candidates(sol)
    cost = np.abs(g - gamma) / max(abs(gamma), 1e-9) + (1.0 - mac(vec[:, None], v)[0])
    i = int(np.argmin(cost))
    return g[i], v[:, i]
