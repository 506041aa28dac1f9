"""Multi-band SSI-COV: each sub-band decimated and identified on its own, the results merged.

Usage::

    est = MultiBandSSI(rate_hz=200.0, bands=octave_bands(1.0, 80.0), channels=names)
    for block in blocks:            # shape (n_samples, n_channels), any size
        est.partial_fit(block)
    ident = est.estimate()          # Identification; ident.bands tells what each sub-band did

Every sub-band is a :class:`~flutterwatch.identify.ssi.SSICov` with ``band=(lo, hi)`` and the default
sizing (``sizing.py``): its own anti-aliased decimation to ~3 x its top, a high-pass at lo/2 and
block rows so that the lags span ``LAG_PERIODS`` periods of its bottom. The decimations are
taken as a cascade, each from the next finer sub-band's (``preprocess.DecimationCascade``: the
octave plan's factors 2, 4, .., 32 cost about two low-passes at the input rate, not five). Each
sub-band sees the whole record; a sub-band for which the record is too short (or that fails otherwise) contributes
nothing and says why in ``BandOutcome.error``.

Merging (``merge``): the candidates are every sub-band's modes; a mode inside the core of its
sub-band (``bands.SubBand``) ranks before one outside, then the more central one (distance to the
nearer edge in octaves) first. A candidate is dropped as an *edge duplicate* when an accepted mode
lies within ``max(DUPLICATE_FREQUENCY, zeta)`` in relative frequency and has a MAC of at least
``DUPLICATE_MAC`` with it. Flags added per mode: ``cut_band`` when its half-power band widened
to ``f (1 +- CUT_BANDWIDTHS zeta)`` is not inside the sub-band that identified it (the sub-band's
filters and pole window then cut its response, biasing it), besides the estimator's own
``short_lags`` and ``near_band_edge``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from functools import partial

import numpy as np
from numpy.typing import ArrayLike

from flutterwatch.identify.bands import SubBand, plan_bands
from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.identify.preprocess import DecimationCascade, as_block
from flutterwatch.identify.result import BandOutcome, Identification
from flutterwatch.identify.shapes import mac
from flutterwatch.identify.ssi import Nominal, SSICov, blas_limits
from flutterwatch.identify.stabilisation import StabilisationDiagram
from flutterwatch.predictor.errors import ConfigError, DataError

#: two estimates closer than this relative frequency (or their damping ratio, if larger) ...
DUPLICATE_FREQUENCY = 0.02
#: ... with at least this MAC are the same mode seen from two sub-bands
DUPLICATE_MAC = 0.8
#: a mode is ``cut_band`` when ``f (1 +- CUT_BANDWIDTHS zeta)`` leaves its sub-band
CUT_BANDWIDTHS = 2.0


class MultiBandSSI:
    """SSI-COV over several sub-bands of one record, merged (same contract as ``SSICov``).

    Parameters
    ----------
    rate_hz : sample rate of the blocks [Hz]
    bands : the sub-bands (``bands.octave_bands`` or ``bands.predicted_bands``), at least one
    **options : passed to every sub-band's ``SSICov`` (channels, references, max_order,
        n_blocks, block_duration_s, window_s, criteria, uncertainty, ...); not ``band``,
        ``decimation`` nor ``block_rows`` (sized per sub-band)

    Attributes (learned)
    ----------
    estimators_ : one ``SSICov`` per sub-band
    """

    def __init__(self, rate_hz: float, bands: Sequence[SubBand], **options: object) -> None:
        self.bands = tuple(bands)
        if not self.bands or not all(isinstance(b, SubBand) for b in self.bands):
            raise ConfigError(f"bands must be a non-empty sequence of SubBand, got {bands!r}")
        for key in ("band", "decimation", "block_rows"):
            if key in options:
                raise ConfigError(f"MultiBandSSI sizes {key!r} per sub-band; do not pass it")
        self.rate_hz = float(rate_hz)
        # BLAS threads limited once around all sub-bands (threadpoolctl costs ~2 ms a call)
        self.blas_threads = options.pop("blas_threads", 1)
        if self.blas_threads is not None and not (
            isinstance(self.blas_threads, int) and self.blas_threads >= 1
        ):
            raise ConfigError(
                f"blas_threads must be None or an integer >= 1, got {self.blas_threads!r}"
            )
        self.estimators_ = tuple(
            SSICov(rate_hz, band=b.band, blas_threads=None, **options)  # type: ignore[arg-type]
            for b in sorted(self.bands, key=lambda b: b.lo_hz)
        )
        self.bands = tuple(sorted(self.bands, key=lambda b: b.lo_hz))
        self._cascade = DecimationCascade([e.decimation for e in self.estimators_])
        self.channels = self.estimators_[0].channels
        self.n_samples_seen_ = 0

    @property
    def band(self) -> tuple[float, float]:
        """The whole range covered [Hz]."""
        return (self.bands[0].lo_hz, max(b.hi_hz for b in self.bands))

    def partial_fit(self, block: ArrayLike) -> MultiBandSSI:
        """Accumulate one block (n_samples, n_channels) in every sub-band."""
        first = self.estimators_[0]
        p = getattr(first, "n_channels_", None)
        if p is None and self.channels is not None:
            p = len(self.channels)
        x = as_block(block, p)
        with blas_limits(self.blas_threads):
            # every sub-band's decimation from the next finer one (preprocess.DecimationCascade)
            if not hasattr(first, "n_channels_"):
                first._start(x.shape[1])  # (raises before the cascade has taken the block)
            xt = np.ascontiguousarray(x.T)  # channel-major, as filtered
            first.clip_.update_channels(xt)  # clipping tracked once, by the first, for all
            decimated = self._cascade(xt)
            for est in self.estimators_:
                est._accumulate(x, first.clip_, decimated[est.decimation])
        self.n_samples_seen_ += len(x)
        return self

    def estimate(self) -> Identification:
        """Identify every sub-band and merge; DataError only if no sub-band could identify."""
        with blas_limits(self.blas_threads):
            return self._estimate()

    def _estimate(self) -> Identification:
        nominal: list[tuple[SubBand, SSICov, Nominal | None, str]] = []
        for b, est in zip(self.bands, self.estimators_):
            try:
                nominal.append((b, est, est.nominal(), ""))
            except DataError as exc:
                nominal.append((b, est, None, str(exc)))
        owned = [
            (b, m.frequency_hz, m.damping_ratio)
            for b, _, nom, _ in nominal
            if nom is not None
            for m in nom.modes
            if b.in_core(m.frequency_hz)
        ]
        results: list[tuple[SubBand, SSICov, Identification | None, str]] = []
        for b, est, nom, err in nominal:
            if nom is None:
                results.append((b, est, None, err))
                continue
            # the uncertainty (the costly part) only for the modes the merge may keep: those in
            # this sub-band's core, and those no other sub-band found in its own core
            results.append((b, est, est.finish(nom, partial(_wanted, band=b, owned=owned)), ""))
        # a core's mode its own sub-band then rejected (too uncertain there) is no longer owned:
        # the sub-bands that skipped it finish again, with it (their other modes unchanged).
        # Kept or not is asked of that very mode (the estimate keeps the nominal frequency), not
        # of its neighbourhood: a heavily damped mode's tolerance (its zeta) would take a lighter
        # mode inside its half-power band for it (the BAH wing's mode 5 at zeta 11 % beside mode
        # 4, 8 % lower), and no other sub-band was then asked for it
        finished = {id(b): i for b, _, i, _ in results if i is not None}
        lost = [
            o
            for o in owned
            if not any(_same(o[1], m.frequency_hz) for m in finished[id(o[0])].modes)
        ]
        if lost:
            still = [o for o in owned if o not in lost]
            for k, (b, est, nom, _) in enumerate(nominal):
                if nom is None or not any(
                    o[0] is not b
                    and not b.in_core(m.frequency_hz)
                    and _near(o[1], o[2], m.frequency_hz)
                    for o in lost
                    for m in nom.modes
                ):
                    continue
                results[k] = (b, est, est.finish(nom, partial(_wanted, band=b, owned=still)), "")
        done = [(b, e, i) for b, e, i, _ in results if i is not None]
        if not done:
            raise DataError(f"no sub-band could be identified: {results[0][3]}")
        modes, owners = merge([(b, i) for b, _, i in done], plan=self.bands)
        counts = {id(b): 0 for b in self.bands}
        for b in owners:
            counts[id(b)] += 1
        outcomes = tuple(
            BandOutcome(
                b.lo_hz,
                b.hi_hz,
                b.core_lo_hz,
                b.core_hi_hz,
                est.rate_out_hz_,
                getattr(est, "block_rows_", 0),
                getattr(est, "lag_span_s_", float("nan")),
                counts[id(b)],
                err,
            )
            for b, est, _, err in results
        )
        fastest = max(done, key=lambda d: d[2].rate_hz)[2]
        rows = tuple(r for _, _, i in done for r in i.diagram.rows)
        notes: list[str] = []
        for q in (q for _, _, i in done for q in i.quality):
            if q not in notes:
                notes.append(q)
        return Identification(
            modes=modes,
            diagram=StabilisationDiagram(rows, self.band),
            rate_hz=fastest.rate_hz,
            n_samples=fastest.n_samples,
            duration_s=fastest.duration_s,
            n_groups=min((i.n_groups for _, _, i in done if i.modes), default=0),
            quality=tuple(notes),
            bands=outcomes,
        )


def _near(f_hz: float, zeta: float, other_hz: float) -> bool:
    """Whether ``other_hz`` is within the duplicate tolerance of a mode at ``f_hz``, ``zeta``."""
    return abs(f_hz - other_hz) / max(f_hz, other_hz) < max(DUPLICATE_FREQUENCY, abs(zeta))


def _same(f_hz: float, other_hz: float) -> bool:
    """Whether a finished mode at ``other_hz`` is the nominal one at ``f_hz`` (to rounding)."""
    return abs(f_hz - other_hz) <= 1e-9 * max(abs(f_hz), abs(other_hz))


def _wanted(f_hz: float, *, band: SubBand, owned: Sequence[tuple[SubBand, float, float]]) -> bool:
    """Whether the merge may keep a mode at ``f_hz`` of ``band`` (see ``MultiBandSSI.estimate``)."""
    if band.in_core(f_hz):
        return True
    return not any(o is not band and _near(f, z, f_hz) for o, f, z in owned)


def _duplicate(a: ModalEstimate, b: ModalEstimate) -> bool:
    rel = abs(a.frequency_hz - b.frequency_hz) / max(a.frequency_hz, b.frequency_hz)
    tol = max(DUPLICATE_FREQUENCY, min(abs(a.damping_ratio), abs(b.damping_ratio)))
    return rel < tol and (len(a.shape) != len(b.shape) or mac(a.shape, b.shape) >= DUPLICATE_MAC)


def _cut(m: ModalEstimate, band: SubBand) -> bool:
    w = CUT_BANDWIDTHS * abs(m.damping_ratio) * m.frequency_hz
    return (band.lo_hz > 0 and m.frequency_hz - w < band.lo_hz) or m.frequency_hz + w > band.hi_hz


def merge(
    results: Sequence[tuple[SubBand, Identification]],
    plan: Sequence[SubBand] | None = None,
) -> tuple[tuple[ModalEstimate, ...], tuple[SubBand, ...]]:
    """Modes of several sub-bands merged, edge duplicates resolved (module doc).

    ``plan``: every sub-band of the plan (also those that gave nothing). When all of them were
    placed around followed predictions, a mode in none of their cores is dropped: it belongs to
    a mode not followed (``bands.predicted_bands``' others), picked up near a sub-band's edge. The
    output-only, the input-output and the free-decay estimators all merge through here, so a
    mode the configuration does not follow is left out by each of them.

    Returns the modes sorted by frequency and, aligned, the sub-band each comes from.
    """
    cand = []
    for band, ident in results:
        for m in ident.modes:
            cand.append(
                (not band.in_core(m.frequency_hz), -band.centrality(m.frequency_hz), m, band)
            )
    cand.sort(key=lambda c: (c[0], c[1]))
    kept: list[tuple[ModalEstimate, SubBand]] = []
    for _, _, m, band in cand:
        if any(_duplicate(m, k) for k, _ in kept):
            continue
        if _cut(m, band) and "cut_band" not in m.quality:
            m = replace(m, quality=(*m.quality, "cut_band"))
        kept.append((m, band))
    if plan and all(b.predicted for b in plan):
        kept = [k for k in kept if any(b.in_core(k[0].frequency_hz) for b in plan)]
    kept.sort(key=lambda k: k[0].frequency_hz)
    return tuple(k[0] for k in kept), tuple(k[1] for k in kept)


def identify_bands(
    data: ArrayLike, rate_hz: float, bands: Sequence[SubBand], **options: object
) -> Identification:
    """One-shot multi-band identification of a record (n_samples, n_channels)."""
    return MultiBandSSI(rate_hz, bands, **options).partial_fit(np.asarray(data)).estimate()


def default_estimator(
    rate_hz: float,
    band: tuple[float, float] | None = None,
    predicted_hz: Sequence[float] | None = None,
    block_rows: int | None = None,
    **options: object,
) -> MultiBandSSI | SSICov:
    """The estimator the defaults choose: multi-band over ``bands.plan_bands``.

    ``band`` is the range of interest (None: from 0.5 Hz to 0.4 x the rate); ``predicted_hz``
    the predicted frequencies at the test condition (loci), which place the sub-bands. Explicit
    ``block_rows`` means a hand-sized single band: an ``SSICov`` over ``band``.
    """
    if block_rows is not None:
        return SSICov(rate_hz, band=band, block_rows=block_rows, **options)  # type: ignore[arg-type]
    return MultiBandSSI(rate_hz, plan_bands(rate_hz, band, predicted_hz), **options)
