"""Standard deviations of identified frequencies and damping ratios from independent sub-blocks.

Following [2, 3], the covariance of the Hankel matrix is estimated from ``n_b`` sub-block estimates
``H_j`` (each from its own, nearly independent, stretch of data):

    cov(vec H) ~ 1/(n_b (n_b - 1)) sum_j (vec H_j - vec H)(vec H_j - vec H)^T ,

and propagated to a modal parameter ``theta`` to first order, ``var theta = J cov(vec H) J^T``.
Instead of the analytic sensitivity ``J`` (which [2, 3] derive through the SVD and the eigenproblem)
we evaluate it numerically by the delete-one-group jackknife: with ``H_(-j)`` the Hankel matrix of
all data but sub-block ``j``, ``H_(-j) - H = -(w_j / (1 - w_j)) (H_j - H)`` where ``w_j = N_j / N``,
so ``d_j = theta(H_(-j)) - theta(H) = -(w_j / (1 - w_j)) J (H_j - H)`` to first order and the
perturbation variance above (written for unequal sub-blocks, ``var H_j ~ 1/N_j``) becomes

    var theta = 1/(n_b - 1) * sum_j (1 - w_j)^2 / w_j * d_j^2 ,

which for equal sub-blocks is the classical jackknife ``(n_b - 1)/n_b sum_j d_j^2``. The whole
non-linear chain (SVD, shift least squares, eigenvalues, ln, pole selection) is differentiated
implicitly, with the same code that produced the estimate.

Within a replicate, a mode's poles are found again at each of the orders that formed it (nearest in
frequency, damping and MAC to the full-data pole); the replicate's value is the mode's value plus
the median change over the orders found, so a pole missing at one order, or split in two at a high
order, does not bias the replicate (the changes at different orders are nearly equal, being driven
by the same perturbation of the Hankel matrix).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from flutterwatch.identify.realization import OrderPoles
from flutterwatch.identify.shapes import mac_matrix
from flutterwatch.identify.stabilisation import ModeMembers

#: a replicate pole must lie within this relative frequency of the full-data pole ...
MATCH_FREQUENCY_TOL = 0.05
#: ... and have at least this MAC with it
MATCH_MAC_MIN = 0.8


def jackknife_std(deltas: NDArray[np.float64], weights: NDArray[np.float64]) -> float:
    """First-order standard deviation from delete-one-group changes. [2, 3]

    Parameters
    ----------
    deltas : shape (n_b,), ``theta(H_(-j)) - theta(H)``
    weights : shape (n_b,), ``w_j = N_j / N`` of each deleted sub-block

    Returns
    -------
    std : ``sqrt(1/(n_b - 1) sum (1 - w_j)^2 / w_j d_j^2)``; nan with fewer than 2 groups
    """
    n = len(deltas)
    if n < 2:
        return float("nan")
    return float(np.sqrt(np.sum((1 - weights) ** 2 / weights * deltas**2) / (n - 1)))


def mode_deltas(
    realised: Sequence[OrderPoles],
    modes: Sequence[ModeMembers],
    replicate: Callable[[int, tuple[int, ...]], dict[int, OrderPoles]],
    n_groups: int,
) -> tuple[NDArray, NDArray]:
    """Changes of each mode's frequency and damping when each group is deleted.

    Parameters
    ----------
    realised : full-data poles per order (indexed as in ``ModeMembers.members``)
    modes : selected modes
    replicate : ``replicate(j, orders)`` -> poles per order with group ``j`` deleted
    n_groups : number of groups

    Returns
    -------
    df, dz : shape (n_modes, n_groups) [Hz], [-]; nan where the mode was not found again
        (found at fewer than half of its orders)
    """
    df = np.full((len(modes), n_groups), np.nan)
    dz = np.full((len(modes), n_groups), np.nan)
    orders = tuple(sorted({realised[i].order for m in modes for i, _ in m.members}))
    if not orders:
        return df, dz
    for j in range(n_groups):
        rep = replicate(j, orders)
        for m, mode in enumerate(modes):
            dfs, dzs = [], []
            for i, k in mode.members:
                full = realised[i]
                r = rep[full.order]
                if len(r.frequency_hz) == 0:
                    continue
                f0 = full.frequency_hz[k]
                rel = np.abs(r.frequency_hz - f0) / f0
                mm = mac_matrix(r.shapes, full.shapes[:, k])[:, 0]
                dzk = np.abs(r.damping_ratio - full.damping_ratio[k])
                best = int(np.argmin(rel + (1 - mm) + dzk))
                if rel[best] < MATCH_FREQUENCY_TOL and mm[best] > MATCH_MAC_MIN:
                    dfs.append(r.frequency_hz[best] - f0)
                    dzs.append(r.damping_ratio[best] - full.damping_ratio[k])
            if 2 * len(dfs) >= len(mode.members):
                df[m, j] = np.median(dfs)
                dz[m, j] = np.median(dzs)
    return df, dz


def stds(deltas: NDArray[np.float64], weights: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Per-mode standard deviation and the count of groups that failed, from (n_modes, n_b)."""
    out = np.full(deltas.shape[0], np.nan)
    failed = np.zeros(deltas.shape[0], dtype=int)
    for m in range(deltas.shape[0]):
        ok = np.isfinite(deltas[m])
        failed[m] = int((~ok).sum())
        out[m] = jackknife_std(deltas[m, ok], weights[ok])
    return out, failed
