"""The immutable result of an identification and its assembly from selected poles."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.identify.realization import OrderPoles
from flutterwatch.identify.shapes import mpc, normalise_shape
from flutterwatch.identify.sizing import short_lags
from flutterwatch.identify.stabilisation import ModeMembers, StabilisationDiagram, damping_scatter
from flutterwatch.identify.uncertainty import stds

#: fewer independent sub-blocks than this makes the standard deviations themselves uncertain
MIN_GROUPS = 8
#: the flags of issue 11: an estimate sized or placed so that it may be biased (lags spanning
#: too few of its periods, its sub-band cutting its response, its frequency at a band edge).
#: Sinks show these with the mode (console, rerun overlay, report)
SIZING_FLAGS = ("short_lags", "cut_band", "near_band_edge")
#: shapes with modal phase collinearity below this are flagged (informative: flutter modes are
#: genuinely complex)
COMPLEX_MPC = 0.8
#: damping ratio below which the bound of ``damping_sigma_bound`` is taken at this value (a mode
#: near zero damping is not known better than one at 0.5 %: the bound is asymptotic in T zeta f)
BOUND_DAMPING_FLOOR = 0.005


def damping_sigma_bound(
    frequency_hz: NDArray, damping_ratio: NDArray, duration_s: float
) -> NDArray[np.float64]:
    """Smallest standard deviation of a damping ratio identified from ``duration_s`` of response
    to unmeasured broadband excitation: ``sqrt(zeta / (2 pi f T))``.

    The asymptotic (Cramer-Rao) bound of a lightly damped mode's decay rate from T seconds of its
    random response is ``var(zeta omega) = zeta omega / T`` (Gersch 1974 [1]; docs/identify.md
    "Accuracy scaling": this estimator's measured scatter is 1.2-1.8 times it). A jackknife over
    sub-blocks shorter than the mode's correlation time (a 20 s sliding window cut into 8)
    correlates its replicates and can report much less: on a simulated BAH session, 0.12 % for
    mode 2 at 3.2 Hz, zeta 1.2 % in 20 s, whose bound is 0.55 % and scatter ~0.8 % -- and a
    "confidently below the minimum" warning followed. No estimate is reported surer than this.

    [1] W. Gersch, "On the achievable accuracy of structural system parameter estimates", J.
        Sound and Vibration 34(1), 63-79, 1974.
    """
    z = np.maximum(np.abs(np.asarray(damping_ratio, dtype=float)), BOUND_DAMPING_FLOOR)
    t = max(float(duration_s), np.finfo(float).tiny)
    return damping_scatter(np.asarray(frequency_hz, dtype=float), z, t, c=1.0)


@dataclass(frozen=True, slots=True)
class Identification:
    """What one ``estimate()`` returns.

    Attributes
    ----------
    modes : identified modes, sorted by frequency
    diagram : the stabilisation diagram (all poles, flags, mode membership)
    rate_hz : sample rate after decimation [Hz]
    n_samples : samples used, at ``rate_hz``
    duration_s : record length used [s]
    n_groups : independent sub-blocks behind the standard deviations
    quality : record-level flags (e.g. ``"clipped:ch3"``, also copied into every mode) and notes
        (``"rejected_uncertain:N"``: N stable clusters dropped as not identifiable)
    bands : multi-band identification (``multiband.py``): what each sub-band did, in frequency
        order; empty for a single band. ``rate_hz``/``n_samples`` are then those of the fastest
        sub-band, ``n_groups`` the fewest of a sub-band with modes, the diagram holds every
        sub-band's rows (mode indices per band)
    """

    modes: tuple[ModalEstimate, ...]
    diagram: StabilisationDiagram
    rate_hz: float
    n_samples: int
    duration_s: float
    n_groups: int
    quality: tuple[str, ...] = ()
    bands: tuple[BandOutcome, ...] = ()


@dataclass(frozen=True, slots=True)
class BandOutcome:
    """One sub-band of a multi-band identification.

    Attributes
    ----------
    lo_hz, hi_hz : the sub-band [Hz]
    core_lo_hz, core_hi_hz : the frequencies it owns [Hz]
    rate_hz : its decimated rate [Hz]
    block_rows : its Hankel block rows
    lag_span_s : its longest lag [s]
    n_modes : modes of the merged result that come from it
    error : why it gave nothing (record too short for it ...), "" otherwise
    """

    lo_hz: float
    hi_hz: float
    core_lo_hz: float
    core_hi_hz: float
    rate_hz: float
    block_rows: int
    lag_span_s: float
    n_modes: int
    error: str = ""


def assemble(
    realised: Sequence[OrderPoles],
    modes: Sequence[ModeMembers],
    diagram: StabilisationDiagram,
    df: NDArray,
    dz: NDArray,
    weights: NDArray,
    channels: tuple[str, ...],
    rate_hz: float,
    n_samples: int,
    record_quality: tuple[str, ...] = (),
    extra_mode_quality: tuple[str, ...] = (),
    notes: tuple[str, ...] = (),
    lag_span_s: float | None = None,
    output_only: bool = False,
) -> Identification:
    """ModalEstimates with standard deviations and quality flags, wrapped in an Identification.

    ``record_quality`` flags go to the Identification and every mode; ``notes`` (e.g. how many
    candidate modes were rejected) to the Identification only. ``lag_span_s``: the Hankel
    matrix's longest lag [s]; a mode whose period it spans too few times is ``short_lags``.
    ``output_only``: the damping's sigma is at least ``damping_sigma_bound`` (flag
    ``sigma_floor`` where that raised it).
    """
    n_groups = df.shape[1] if df.ndim == 2 else 0
    if n_groups:
        f_std, f_failed = stds(df, weights)
        z_std, _ = stds(dz, weights)
    else:
        f_std = z_std = np.full(len(modes), np.nan)
        f_failed = np.zeros(len(modes), dtype=int)
    floored = np.zeros(len(modes), dtype=bool)
    if output_only and len(modes):
        bound = damping_sigma_bound(
            np.array([m.frequency_hz for m in modes]),
            np.array([m.damping_ratio for m in modes]),
            n_samples / rate_hz,
        )
        floored = np.isfinite(z_std) & (z_std < bound)
        z_std = np.where(floored, bound, z_std)
    lo, hi = diagram.band_hz
    n_orders = len(realised)
    out = []
    for m, mode in enumerate(modes):
        i, k = mode.representative
        shape = normalise_shape(realised[i].shapes[:, k])
        shape.flags.writeable = False
        q = list(extra_mode_quality)
        if len(mode.members) < 0.5 * n_orders:
            q.append("few_orders")
        if n_groups < MIN_GROUPS:
            q.append("few_blocks")
        if not (np.isfinite(f_std[m]) and np.isfinite(z_std[m])):
            q.append("no_uncertainty")
        elif f_failed[m] > 0:
            q.append("uncertainty_partial")
        if floored[m]:
            q.append("sigma_floor")
        if float(mpc(shape)) < COMPLEX_MPC:
            q.append("complex_shape")
        if (lo > 0 and mode.frequency_hz < 1.05 * lo) or mode.frequency_hz > 0.95 * hi:
            q.append("near_band_edge")
        if lag_span_s is not None and short_lags(mode.frequency_hz, lag_span_s):
            q.append("short_lags")
        out.append(
            ModalEstimate(
                frequency_hz=mode.frequency_hz,
                frequency_hz_std=float(f_std[m]),
                damping_ratio=mode.damping_ratio,
                damping_ratio_std=float(z_std[m]),
                shape=shape,
                channels=channels,
                quality=tuple(q) + tuple(record_quality),
            )
        )
    return Identification(
        modes=tuple(out),
        diagram=diagram,
        rate_hz=rate_hz,
        n_samples=n_samples,
        duration_s=n_samples / rate_hz,
        n_groups=n_groups,
        quality=tuple(record_quality) + tuple(notes),
    )
