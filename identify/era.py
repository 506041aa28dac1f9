"""Eigensystem realization (ERA) of free-decay records, e.g. after an exciter cut-off or a rap [4].

A free decay ``y_k = C A^k x_0`` has the form of an impulse response with one input, so ERA applies
directly: block Hankel ``H(0)`` with block (a, b) = ``y_{a+b}``, the shifted ``H(1)`` with
``y_{a+b+1}``; several records (different initial states) are placed side by side as columns.
Poles are selected with the same stabilisation and clustering as SSI, and returned as the same
``Identification`` of ``ModalEstimate`` values.

Uncertainty: with three or more records, the delete-one-record jackknife of
``flutterwatch.identify.uncertainty`` (each record an independent group, equal weights); with fewer, the
standard deviations are nan and the modes carry the flag ``"no_uncertainty"`` -- a single decay
gives no honest measure of its own scatter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flutterwatch.identify.preprocess import ClipTracker, as_block, check_band
from flutterwatch.identify.realization import OrderPoles, numerical_rank, realize_era, svd
from flutterwatch.identify.result import Identification, assemble
from flutterwatch.identify.ssi import blas_limits
from flutterwatch.identify.stabilisation import StabilityCriteria, select_modes
from flutterwatch.identify.uncertainty import mode_deltas
from flutterwatch.predictor.errors import ConfigError, DataError

#: ERA replicates need this many records for a standard deviation
MIN_RECORDS_FOR_STD = 3
#: default limit of the Hankel matrix's row count (block rows x channels)
MAX_HANKEL_ROWS = 300


def _hankel_pair(y: NDArray, rows: int) -> tuple[NDArray, NDArray]:
    """``H(0)`` and ``H(1)``, each (rows * p, n - rows), of one record y of shape (n, p). [4]"""
    n, p = y.shape
    cols = n - rows
    idx = np.arange(rows)[:, None] + np.arange(cols)[None, :]  # (rows, cols)
    h0 = y[idx].transpose(0, 2, 1).reshape(rows * p, cols)
    h1 = y[idx + 1].transpose(0, 2, 1).reshape(rows * p, cols)
    return h0, h1


def era(
    records: ArrayLike | Sequence[ArrayLike],
    rate_hz: float,
    *,
    channels: Sequence[str] | None = None,
    band: tuple[float, float] | None = None,
    max_order: int = 40,
    block_rows: int | None = None,
    criteria: StabilityCriteria | None = None,
    min_energy: float = 1e-3,
    blas_threads: int | None = 1,
) -> Identification:
    """Modes of one or several free-decay records by ERA. [4]

    Parameters
    ----------
    records : one array of shape (n_samples, n_channels), or a sequence of them (same channels;
        lengths may differ), each starting at the cut-off of the excitation
    rate_hz : sample rate [Hz]
    channels : channel names, default ``ch0 ..``
    band : (lo, hi) [Hz] of poles that may be selected; default (0, 0.4 rate_hz). No filtering
        is applied (a filter's transient would be a second free decay).
    max_order : largest model order (even)
    block_rows : block rows of ``H(0)``; default ``max(ceil(max_order / p) + 2, n_min // 3)``
        capped at ``MAX_HANKEL_ROWS / p`` (cost of the SVDs)
    criteria : pole-selection tolerances
    min_energy : a pole whose share of the energy of ``H(0)`` is below this is never selected
        (noise modes fit the residual with tiny amplitude; cf. the modal amplitude coherence of [4])
    blas_threads : BLAS threads (see ``SSICov``)

    Raises
    ------
    DataError : non-finite samples, constant channels, records too short for the Hankel size
    """
    with blas_limits(blas_threads):
        return _era(records, rate_hz, channels, band, max_order, block_rows, criteria, min_energy)


def _era(
    records,
    rate_hz,
    channels,
    band,
    max_order,
    block_rows,
    criteria,  # type: ignore[no-untyped-def]
    min_energy,
) -> Identification:
    lo_hi = check_band(rate_hz, band)
    if not (isinstance(max_order, int) and max_order >= 4 and max_order % 2 == 0):
        raise ConfigError(f"max_order must be an even integer >= 4, got {max_order!r}")
    if isinstance(records, (list, tuple)) and records and np.ndim(records[0]) == 2:
        recs = [as_block(r, None) for r in records]
    else:
        recs = [as_block(records, None)]
    p = recs[0].shape[1]
    if any(r.shape[1] != p for r in recs):
        raise DataError(f"records must share the channel count, got {[r.shape[1] for r in recs]}")
    names = tuple(channels) if channels is not None else tuple(f"ch{k}" for k in range(p))
    if len(names) != p:
        raise ConfigError(f"{len(names)} channel names for {p} channels")
    clip = ClipTracker(p)
    for r in recs:
        clip.update_channels(np.ascontiguousarray(r.T))
    const = np.flatnonzero(clip.max_ == clip.min_)
    if const.size:
        raise DataError(f"constant channel(s): {', '.join(names[k] for k in const)}")
    n_min = min(len(r) for r in recs)
    rows_order = math.ceil(max_order / p) + 2
    rows = (
        block_rows
        if block_rows is not None
        else max(rows_order, min(n_min // 3, MAX_HANKEL_ROWS // p))
    )
    if rows < rows_order:
        raise ConfigError(
            f"block_rows {rows} too small for max_order {max_order} with {p} "
            f"channels: need >= {rows_order}"
        )
    if n_min < 2 * rows + 1:
        raise DataError(
            f"free-decay record of {n_min} samples too short for {rows} block rows "
            f"(need >= {2 * rows + 1})"
        )
    pairs = [_hankel_pair(r, rows) for r in recs]
    dt = 1.0 / rate_hz

    def realise(exclude: int | None, need: tuple[int, ...]) -> list[OrderPoles]:
        use = [pr for k, pr in enumerate(pairs) if k != exclude]
        h0 = np.hstack([a for a, _ in use])
        h1 = np.hstack([b for _, b in use])
        u, s, vt = svd(h0)
        return realize_era(u, s, vt, h1, p, need, dt)  # [4]

    h0_all = np.hstack([a for a, _ in pairs])
    s_all = svd(h0_all)[1]
    if numerical_rank(s_all, h0_all.shape) < 2:
        raise DataError("free-decay records have no dynamic content (Hankel matrix of rank < 2)")
    # orders above the numerical rank model rounding errors: their poles carry ~no energy and
    # fail the energy criterion below
    orders = tuple(range(2, min(max_order, len(s_all)) + 1, 2))
    realised = realise(None, orders)
    crit = StabilityCriteria() if criteria is None else criteria
    eligible = [op.energy >= min_energy for op in realised]  # type: ignore[operator]
    modes, diagram = select_modes(realised, crit, lo_hi, eligible)
    m = len(recs)
    if m >= MIN_RECORDS_FOR_STD and modes:
        df, dz = mode_deltas(
            realised, modes, lambda j, need: {op.order: op for op in realise(j, need)}, m
        )
        weights = np.full(m, 1.0 / m)
    else:
        df = dz = np.full((len(modes), 0), np.nan)
        weights = np.zeros(0)
    quality = tuple(f"clipped:{names[k]}" for k in np.flatnonzero(clip.clipped()))
    ident = assemble(
        realised,
        modes,
        diagram,
        df,
        dz,
        weights,
        names,
        float(rate_hz),
        sum(len(r) for r in recs),
        record_quality=quality,
        extra_mode_quality=("era",),
    )
    return replace(ident, modes=tuple(replace(m, method="era") for m in ident.modes))
