"""Automatic selection of physical poles: stability across orders, then clustering.

1. A pole at order ``n_k`` is *stable* in frequency, damping and shape when the closest pole at the
   previous order ``n_{k-1}`` differs by less than the tolerances (relative frequency, relative
   damping, MAC) -- the classical stabilisation diagram [1, 7]. Given the record length ``T``, the
   damping tolerance is at least ``damping_sigmas`` times the damping's statistical standard
   deviation ``SCATTER_C sqrt(zeta / (2 pi f T))`` (docs/identify.md "Accuracy scaling"): the
   damping of one mode moves between model orders by a fraction of its statistical error, so a
   fixed 5 % (0.0018 at zeta = 3.6 %) against a sigma of 0.007 (90 s at 3.3 Hz) decided stability
   by noise and lost well-measured modes of short records; on long records the 5 % governs.
2. Candidates: poles stable in all three, inside the band, with damping in the admissible range
   and modal phase collinearity above ``min_mpc``.
3. Candidates are clustered hierarchically (``scipy.cluster.hierarchy``, average linkage) with the
   distance ``|f_i - f_j| / max(f_i, f_j) + (1 - MAC_ij)`` [7]; a cluster that holds poles from at
   least ``min_orders_fraction`` of the orders (and at least 3) is a physical mode. One pole per
   order is kept (the one nearest the cluster's median frequency); the mode's frequency and damping
   are the means over those poles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.hierarchy import linkage
from scipy.spatial.distance import squareform

from flutterwatch.identify.realization import OrderPoles
from flutterwatch.identify.shapes import mac_of_units, mpc, unit_columns
from flutterwatch.predictor.errors import ConfigError

#: c of the damping ratio's statistical scatter ``c sqrt(zeta / (2 pi f T))`` of one mode from a
#: record of length T (c = 1: the efficiency bound; measured c = 1.1-1.8 for this estimator,
#: docs/identify.md "Accuracy scaling" and "BAH wing")
SCATTER_C = 1.5


@dataclass(frozen=True, slots=True)
class StabilityCriteria:
    """Tolerances of the automatic pole selection (defaults after [1, 7]).

    Attributes
    ----------
    frequency_tol : relative frequency change between consecutive orders [-]
    damping_tol : relative damping change between consecutive orders [-] ...
    damping_abs_tol : ... or this absolute change [-], whichever is larger
    mac_min : minimum MAC between the shapes at consecutive orders [-]
    damping_range : admissible damping ratios (lo, hi) [-]; slightly negative values are kept so
        that a mode near zero damping is not biased upward by truncation
    min_mpc : minimum modal phase collinearity (0 keeps complex, e.g. aeroelastic, shapes)
    cluster_distance : cut height of the hierarchical clustering [-]
    min_orders_fraction : a mode must appear at this fraction of the orders [-]
    damping_sigmas : with the record length known, the damping tolerance is at least this many
        statistical standard deviations of the pole's damping (0: the fixed tolerances only)
    """

    frequency_tol: float = 0.01
    damping_tol: float = 0.05
    damping_abs_tol: float = 0.002
    mac_min: float = 0.98
    damping_range: tuple[float, float] = (-0.02, 0.2)
    min_mpc: float = 0.0
    cluster_distance: float = 0.04
    min_orders_fraction: float = 0.3
    damping_sigmas: float = 1.0

    def __post_init__(self) -> None:
        for name in ("frequency_tol", "damping_tol", "damping_abs_tol", "cluster_distance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        if not (
            isinstance(self.damping_sigmas, (int, float))
            and math.isfinite(self.damping_sigmas)
            and self.damping_sigmas >= 0
        ):
            raise ConfigError(
                f"damping_sigmas must be a finite number >= 0, got {self.damping_sigmas!r}"
            )
        for name in ("mac_min", "min_mpc", "min_orders_fraction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                raise ConfigError(f"{name} must be in [0, 1], got {v!r}")
        lo, hi = self.damping_range
        if not (-1 < lo < hi < 1):
            raise ConfigError(
                f"damping_range must satisfy -1 < lo < hi < 1, got {self.damping_range}"
            )


@dataclass(frozen=True, slots=True)
class DiagramOrder:
    """One row of the stabilisation diagram: the poles of one model order.

    Attributes
    ----------
    order : model order
    frequency_hz, damping_ratio, mpc : shape (k,) [Hz], [-], [-]
    stable_frequency, stable_damping, stable_shape : shape (k,) bool, against the previous order
    mode : shape (k,) int, index of the selected mode the pole belongs to, or -1
    """

    order: int
    frequency_hz: NDArray[np.float64]
    damping_ratio: NDArray[np.float64]
    mpc: NDArray[np.float64]
    stable_frequency: NDArray[np.bool_]
    stable_damping: NDArray[np.bool_]
    stable_shape: NDArray[np.bool_]
    mode: NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class StabilisationDiagram:
    """All poles of all orders with their stability flags, for plotting."""

    rows: tuple[DiagramOrder, ...]
    band_hz: tuple[float, float]

    @property
    def orders(self) -> tuple[int, ...]:
        return tuple(r.order for r in self.rows)


@dataclass(frozen=True, slots=True)
class ModeMembers:
    """The poles (order index into the realised list, pole index) that make up one mode."""

    members: tuple[tuple[int, int], ...]
    frequency_hz: float
    damping_ratio: float
    representative: tuple[int, int]


def damping_scatter(
    frequency_hz: NDArray, damping_ratio: NDArray, duration_s: float, c: float = SCATTER_C
) -> NDArray[np.float64]:
    """Expected statistical standard deviation ``c sqrt(zeta / (2 pi f T))`` of a damping ratio
    from ``duration_s`` of data (``c = 1``: the asymptotic bound, ``result.damping_sigma_bound``)."""
    f = np.maximum(np.abs(frequency_hz), np.finfo(float).tiny)
    return c * np.sqrt(np.abs(damping_ratio) / (2 * np.pi * f * duration_s))


def _stability(
    cur: OrderPoles,
    prev: OrderPoles | None,
    c: StabilityCriteria,
    duration_s: float | None = None,
    units: tuple[NDArray, NDArray] | None = None,
) -> tuple[NDArray, NDArray, NDArray]:
    """Stability flags of ``cur``'s poles against ``prev``'s; ``units``: both orders' shapes
    from ``shapes.unit_columns`` (else computed here)."""
    k = len(cur.frequency_hz)
    if prev is None or len(prev.frequency_hz) == 0 or k == 0:
        z = np.zeros(k, dtype=bool)
        return z, z.copy(), z.copy()
    a, b = units if units is not None else (unit_columns(cur.shapes), unit_columns(prev.shapes))
    sf, sd, sm = _matched_flags(
        cur.frequency_hz[None],
        cur.damping_ratio[None],
        a[None],
        prev.frequency_hz[None],
        prev.damping_ratio[None],
        b[None],
        c,
        duration_s,
    )
    return sf[0], sd[0], sm[0]


def _matched_flags(
    f: NDArray,
    z: NDArray,
    u: NDArray,
    f_prev: NDArray,
    z_prev: NDArray,
    u_prev: NDArray,
    c: StabilityCriteria,
    duration_s: float | None,
) -> tuple[NDArray, NDArray, NDArray]:
    """The stability flags of poles against the previous order's, for a stack of order pairs.

    ``f``, ``z`` (b, k): frequencies and dampings, ``u`` (b, p, k) unit shapes; ``*_prev`` the
    previous orders' (b, k'). Padding (NaN frequency and damping, zero shape) matches nothing
    and is flagged unstable. Each pole is matched to the previous order's pole minimising
    relative frequency change + (1 - MAC).
    """
    df = np.abs(f[:, :, None] - f_prev[:, None, :]) / f[:, :, None]
    m = mac_of_units(u, u_prev)
    score = df + (1 - m)
    best = np.argmin(np.where(np.isnan(score), np.inf, score), axis=2)[:, :, None]
    sf = np.take_along_axis(df, best, 2)[:, :, 0] < c.frequency_tol
    dz = np.abs(z - np.take_along_axis(z_prev, best[:, :, 0], 1))
    tol = np.maximum(c.damping_tol * np.abs(z), c.damping_abs_tol)
    if duration_s is not None and duration_s > 0 and c.damping_sigmas > 0:
        tol = np.maximum(tol, c.damping_sigmas * damping_scatter(f, z, duration_s))
    sd = dz < tol
    sm = np.take_along_axis(m, best, 2)[:, :, 0] > c.mac_min
    return sf, sd, sm


def _orders_flags(
    realised: list[OrderPoles],
    c: StabilityCriteria,
    duration_s: float | None,
    units: list[NDArray],
) -> list[tuple[NDArray, NDArray, NDArray, NDArray]]:
    """``_stability`` of every order against the one before, and the MPC of its shapes, for
    all orders at once: the orders' poles padded to the largest count and stacked (one call
    per order cost ~60 us in small numpy operations, a third of a sub-band's selection)."""
    ks = [len(op.frequency_hz) for op in realised]
    top = max(ks, default=0)
    n_o = len(realised)
    if top == 0 or n_o == 0:
        return [(e, e.copy(), e.copy(), np.zeros(0)) for e in (np.zeros(k, bool) for k in ks)]
    p = units[0].shape[0]
    f = np.full((n_o, top), np.nan)
    z = np.full((n_o, top), np.nan)
    u = np.zeros((n_o, p, top), dtype=complex)
    for i, (op, k) in enumerate(zip(realised, ks)):
        f[i, :k], z[i, :k], u[i, :, :k] = op.frequency_hz, op.damping_ratio, units[i]
    pc = mpc(np.moveaxis(u, 1, 0))  # (padding: 0)
    none = np.zeros((1, top), dtype=bool)
    if n_o > 1:
        sf, sd, sm = _matched_flags(f[1:], z[1:], u[1:], f[:-1], z[:-1], u[:-1], c, duration_s)
        sf, sd, sm = (np.concatenate([none, a]) for a in (sf, sd, sm))
    else:
        sf, sd, sm = none, none.copy(), none.copy()
    return [(sf[i, :k], sd[i, :k], sm[i, :k], pc[i, :k]) for i, k in enumerate(ks)]


def select_modes(
    realised: list[OrderPoles],
    criteria: StabilityCriteria,
    band: tuple[float, float],
    eligible: list[NDArray[np.bool_]] | None = None,
    duration_s: float | None = None,
) -> tuple[list[ModeMembers], StabilisationDiagram]:
    """Stable poles clustered into physical modes, and the stabilisation diagram.

    Parameters
    ----------
    realised : poles per order, in increasing order
    criteria : tolerances
    band : (lo, hi) [Hz]; poles outside are never selected
    eligible : optional extra mask per order (e.g. an energy criterion); False poles are shown in
        the diagram but never selected
    duration_s : record length [s], for the damping tolerance's statistical floor (None: none)

    Returns
    -------
    modes : selected modes sorted by frequency
    diagram : every pole with its flags and mode index
    """
    cand: list[tuple[int, int]] = []
    lo_z, hi_z = criteria.damping_range
    units = [unit_columns(op.shapes) for op in realised]  # each order's, once
    flags = _orders_flags(realised, criteria, duration_s, units)
    for i, (op, (sf, sd, sm, pc)) in enumerate(zip(realised, flags)):
        ok = (
            sf
            & sd
            & sm
            & (op.frequency_hz >= band[0])
            & (op.frequency_hz <= band[1])
            & (op.damping_ratio > lo_z)
            & (op.damping_ratio < hi_z)
            & (pc >= criteria.min_mpc)
        )
        if eligible is not None:
            ok &= eligible[i]
        cand.extend((i, int(j)) for j in np.flatnonzero(ok))

    modes = _cluster(realised, cand, criteria, units)
    labels = [np.full(len(op.frequency_hz), -1, dtype=np.int64) for op in realised]
    for m, mode in enumerate(modes):
        for i, j in mode.members:
            labels[i][j] = m
    rows = []
    for op, (sf, sd, sm, pc), lab in zip(realised, flags, labels):
        arrays = [
            op.frequency_hz.copy(),
            op.damping_ratio.copy(),
            np.asarray(pc, float),
            sf,
            sd,
            sm,
            lab,
        ]
        for a in arrays:
            a.flags.writeable = False
        rows.append(DiagramOrder(op.order, *arrays))
    return modes, StabilisationDiagram(tuple(rows), (float(band[0]), float(band[1])))


def _cluster(
    realised: list[OrderPoles],
    cand: list[tuple[int, int]],
    c: StabilityCriteria,
    units: list[NDArray] | None = None,
) -> list[ModeMembers]:
    if not cand:
        return []
    f = np.array([realised[i].frequency_hz[j] for i, j in cand])
    z = np.array([realised[i].damping_ratio[j] for i, j in cand])
    if len(cand) == 1:
        labels = np.array([1])
    else:
        if units is None:
            units = [unit_columns(op.shapes) for op in realised]
        phi = np.column_stack([units[i][:, j] for i, j in cand])
        d = np.abs(f[:, None] - f[None, :]) / np.maximum(f[:, None], f[None, :])
        d = d + (1 - mac_of_units(phi, phi))  # [7]
        np.fill_diagonal(d, 0.0)
        tree = linkage(squareform((d + d.T) / 2, checks=False), method="average")
        labels = _flat_clusters(tree, c.cluster_distance)
    min_orders = max(3, math.ceil(c.min_orders_fraction * len(realised)))
    modes = []
    for lab in np.unique(labels):
        idx = np.flatnonzero(labels == lab)
        med = _median(f[idx])
        per_order: dict[int, int] = {}
        for k in map(int, idx):  # one pole per order: the one nearest the median frequency
            o = cand[k][0]
            if o not in per_order or abs(f[k] - med) < abs(f[per_order[o]] - med):
                per_order[o] = k
        if len(per_order) < min_orders:
            continue
        keep = np.array(sorted(per_order.values()))
        rep = keep[np.argmin(np.abs(f[keep] - _median(f[keep])))]
        modes.append(
            ModeMembers(
                members=tuple(cand[k] for k in keep),
                frequency_hz=float(np.mean(f[keep])),
                damping_ratio=float(np.mean(z[keep])),
                representative=cand[rep],
            )
        )
    modes.sort(key=lambda m: m.frequency_hz)
    return modes


def _flat_clusters(tree: NDArray[np.float64], height: float) -> NDArray[np.intp]:
    """Flat clusters of a monotonic linkage cut at ``height``: the observations joined by merges
    at most that high (``scipy.cluster.hierarchy.fcluster(tree, height, "distance")``, whose
    checks of the linkage cost ~0.5 ms a call, as many as the rest of the selection of a
    sub-band). Average linkage is monotonic, so a merge at most ``height`` high joins clusters
    whose own merges are too. Labels are 0 .. k-1, in no particular order."""
    n = len(tree) + 1
    parent = np.arange(2 * n - 1)
    low = np.flatnonzero(tree[:, 2] <= height)
    parent[tree[low, 0].astype(np.intp)] = n + low
    parent[tree[low, 1].astype(np.intp)] = n + low
    # every node's root by pointer jumping (depth halves each pass)
    while True:
        up = parent[parent]
        if np.array_equal(up, parent):
            break
        parent = up
    return np.unique(parent[:n], return_inverse=True)[1]


def _median(x: NDArray[np.float64]) -> float:
    """``numpy.median`` of a short 1-D array (the same value, without its ~50 us of overhead)."""
    s = np.sort(x)
    k = len(s) // 2
    return float(s[k]) if len(s) % 2 else float((s[k - 1] + s[k]) / 2)


def keep_modes(
    modes: list[ModeMembers], diagram: StabilisationDiagram, keep: list[int]
) -> tuple[list[ModeMembers], StabilisationDiagram]:
    """Only the modes at indices ``keep`` (in that order), with the diagram relabelled."""
    new = np.full(len(modes) + 1, -1, dtype=np.int64)  # new[-1] keeps -1 at -1
    new[np.asarray(keep, dtype=np.int64)] = np.arange(len(keep))
    rows = []
    for row in diagram.rows:
        lab = new[row.mode]
        lab.flags.writeable = False
        rows.append(
            DiagramOrder(
                row.order,
                row.frequency_hz,
                row.damping_ratio,
                row.mpc,
                row.stable_frequency,
                row.stable_damping,
                row.stable_shape,
                lab,
            )
        )
    return [modes[k] for k in keep], StabilisationDiagram(tuple(rows), diagram.band_hz)
