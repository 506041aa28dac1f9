"""Streaming reference-based covariance-driven SSI (SSI-COV) [1] with uncertainty [2, 3].

Usage::

    est = SSICov(rate_hz=2000.0, band=(1.0, 40.0), channels=names, references=(0, 5, 9))
    for block in blocks:                # shape (n_samples, n_channels), any size
        est.partial_fit(block)
    ident = est.estimate()              # Identification: modes (ModalEstimate, ...) + diagram
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import ThreadpoolController

from flutterwatch.identify.covariance import CovarianceAccumulator, CovarianceGroups
from flutterwatch.identify.linearized import first_order_deltas
from flutterwatch.identify.preprocess import (
    ClipTracker,
    StreamFilter,
    as_block,
    check_band,
    choose_decimation,
)
from flutterwatch.identify.realization import OrderPoles, block_hankel, realize_ssi, svd
from flutterwatch.identify.result import Identification, assemble
from flutterwatch.identify.sizing import default_block_rows, lag_span_s, order_block_rows
from flutterwatch.identify.stabilisation import (
    ModeMembers,
    StabilisationDiagram,
    StabilityCriteria,
    keep_modes,
    select_modes,
)
from flutterwatch.identify.uncertainty import mode_deltas, stds
from flutterwatch.predictor.errors import ConfigError, DataError

#: a record must hold at least this many cycles of the lowest band frequency ...
MIN_CYCLES = 20
#: ... and at least this many times the largest lag
MIN_LAG_MULTIPLE = 10
#: default initial sub-block length in cycles of the lowest band frequency
BLOCK_CYCLES = 5
#: for the uncertainty, sub-blocks are merged pairwise until they span this many correlation
#: times 1 / (2 pi zeta f) of the slowest-decaying selected mode (nearly independent blocks) ...
BLOCK_CORRELATION_TIMES = 5.0
#: ... as long as at least this many remain
MIN_UNCERTAINTY_GROUPS = 8
#: the jackknife re-realises each mode at this many of its orders at most (``_fewer_orders``).
#: Measured on the BAH wing (20 records of 120 s, 1000 ft/s): against all 20 orders, 8 cut the
#: cost of the uncertainty by 25-60 % and changed the mean sigma by -3 % (point forces) to +5 %
#: (turbulence), within the 16 % sampling noise of such a comparison
REPLICATE_ORDERS = 8
#: ... and at this many at least
MIN_REPLICATE_ORDERS = 4
#: how the jackknife's delete-one changes are evaluated: "first_order" (``linearized.py``: the
#: nominal realisation moved to first order, no eigenproblem per replicate; measured on the BAH
#: wing the same sigma within a few % at a fraction of the cost) or "replicate" (each replicate
#: re-realised and its poles matched, ``uncertainty.mode_deltas``)
REPLICATES = "first_order"
#: lagged products in single precision when the band's high-pass makes the samples zero-mean
#: (``covariance`` module doc, "Single precision"); False: double precision throughout
SINGLE_PRODUCTS = True
#: floor of the damping ratio in the half-bandwidth test of ``max_frequency_cv``
BANDWIDTH_FLOOR = 0.005


_LIMITED = threading.local()  # the BLAS thread limit this thread's blas_limits set, if any
_CONTROLLER: list[ThreadpoolController] = []  # made once (finding the libraries costs ~1.2 ms)


def _controller() -> ThreadpoolController:
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


@contextlib.contextmanager
def blas_limits(threads: int | None) -> Iterator[None]:
    """Context limiting BLAS threads (threadpoolctl), or a no-op for None and inside a context
    that already set the same limit (the sub-bands' and the pipeline's steps nest these). One
    ``ThreadpoolController`` serves every call: ``threadpool_limits`` looks the BLAS libraries
    up again each time (1.2 ms against 0.04 ms, ~4 % of a replay with sliding windows); numpy's
    and scipy's are loaded by then (this module imports both)."""
    if threads is None or getattr(_LIMITED, "threads", None) == threads:
        yield
        return
    outer = getattr(_LIMITED, "threads", None)
    with _controller().limit(limits=threads, user_api="blas"):
        _LIMITED.threads = threads
        try:
            yield
        finally:
            _LIMITED.threads = outer


class SSICov:
    """Reference-based covariance-driven stochastic subspace identification, streaming.

    Parameters
    ----------
    rate_hz : sample rate of the blocks fed to ``partial_fit`` [Hz]
    band : (lo, hi) frequency band of interest [Hz]; default ``(0, 0.4 rate_hz)``. It sets the
        decimation (decimated rate >= 4 hi), the detrending (a 2nd-order high-pass at lo/2 when
        lo > 0, otherwise mean removal only) and which poles may be selected.
    channels : channel names (fixes the channel count), default ``ch0 .. ch{p-1}``
    references : indices of the reference channels, default all channels [1]
    decimation : "auto" (from the band) or an integer factor >= 1
    max_order : largest model order (even); orders ``2, 4, .. max_order`` are realised
    block_rows : block rows ``i`` of the Hankel matrix (lags 1 .. 2i - 1); default from the band
        and ``max_order``
    n_blocks : number of sub-blocks for the uncertainty (growing mode: between n_blocks and
        2 n_blocks of equal length; sliding mode: the window is n_blocks sub-blocks)
    block_duration_s : initial sub-block length [s]; default ``BLOCK_CYCLES / f_low``. For the
        uncertainty, sub-blocks are merged pairwise at estimate time until they span
        ``BLOCK_CORRELATION_TIMES`` correlation times ``1 / (2 pi zeta f)`` of the selected modes
        (so that they are nearly independent) while at least ``MIN_UNCERTAINTY_GROUPS`` remain.
    window_s : if given, a sliding window of about this length [s] (bounded memory and cost)
        instead of accumulating the whole test point
    criteria : pole-selection tolerances
    uncertainty : "jackknife" (delete-one-sub-block first-order variance [2, 3]) or "none"
    max_frequency_cv : a selected mode is dropped as not identifiable when its frequency standard
        deviation exceeds this fraction of its frequency, or exceeds its half-power half-bandwidth
        ``max(|zeta|, BANDWIDTH_FLOOR) f`` (a peak not located within its own width is not a
        measured mode; physical modes have ``sigma_f / (zeta f) ~ 1 / sqrt(2 pi zeta f T) << 1``,
        spurious noise clusters > 1)
    blas_threads : BLAS threads during ``partial_fit`` / ``estimate`` (threadpoolctl), None to
        leave the process setting; 1 by default: the matrices are small and multi-threaded
        OpenBLAS was measured 15x slower on a loaded 2-core machine

    Attributes (learned, after the first ``partial_fit``)
    ----------
    n_channels_ : p
    n_samples_seen_ : samples seen at the input rate
    rate_out_hz_ : decimated rate [Hz]
    covariances_ : the accumulator (sub-block sums)
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        band: tuple[float, float] | None = None,
        channels: Sequence[str] | None = None,
        references: Sequence[int] | None = None,
        decimation: int | Literal["auto"] = "auto",
        max_order: int = 40,
        block_rows: int | None = None,
        n_blocks: int = 16,
        block_duration_s: float | None = None,
        window_s: float | None = None,
        criteria: StabilityCriteria | None = None,
        uncertainty: Literal["jackknife", "none"] = "jackknife",
        max_frequency_cv: float = 0.02,
        blas_threads: int | None = 1,
    ):
        self.band = check_band(rate_hz, band)
        self.rate_hz = float(rate_hz)
        if decimation == "auto":
            self.decimation = choose_decimation(self.rate_hz, self.band)
        elif (
            isinstance(decimation, (int, np.integer))
            and not isinstance(decimation, bool)
            and decimation >= 1
        ):
            self.decimation = int(decimation)
            if self.band[1] > 0.4 * self.rate_hz / self.decimation:
                raise ConfigError(
                    f"decimation {decimation} puts the band top {self.band[1]} Hz above"
                    f" 0.4 x the decimated rate {self.rate_hz / decimation} Hz"
                )
        else:
            raise ConfigError(f"decimation must be 'auto' or an integer >= 1, got {decimation!r}")
        self.channels = None if channels is None else tuple(str(c) for c in channels)
        if self.channels is not None and (
            len(self.channels) < 1 or len(set(self.channels)) != len(self.channels)
        ):
            raise ConfigError(f"channels must be distinct names, at least one, got {channels!r}")
        self.references = None if references is None else tuple(int(r) for r in references)
        if self.references is not None:
            if (
                not self.references
                or len(set(self.references)) != len(self.references)
                or min(self.references) < 0
            ):
                raise ConfigError(f"references must be distinct indices >= 0, got {references!r}")
            if self.channels is not None and max(self.references) >= len(self.channels):
                raise ConfigError(
                    f"references {references!r} exceed the {len(self.channels)} channels"
                )
        if not (isinstance(max_order, int) and max_order >= 4 and max_order % 2 == 0):
            raise ConfigError(f"max_order must be an even integer >= 4, got {max_order!r}")
        self.max_order = max_order
        if block_rows is not None and not (isinstance(block_rows, int) and block_rows >= 2):
            raise ConfigError(f"block_rows must be an integer >= 2, got {block_rows!r}")
        self.block_rows = block_rows
        if not (isinstance(n_blocks, int) and n_blocks >= 2):
            raise ConfigError(f"n_blocks must be an integer >= 2, got {n_blocks!r}")
        self.n_blocks = n_blocks
        for name, v in (("block_duration_s", block_duration_s), ("window_s", window_s)):
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        self.block_duration_s = block_duration_s
        self.window_s = window_s
        self.criteria = StabilityCriteria() if criteria is None else criteria
        if uncertainty not in ("jackknife", "none"):
            raise ConfigError(f"uncertainty must be 'jackknife' or 'none', got {uncertainty!r}")
        self.uncertainty = uncertainty
        if not (isinstance(max_frequency_cv, (int, float)) and max_frequency_cv > 0):
            raise ConfigError(f"max_frequency_cv must be > 0, got {max_frequency_cv!r}")
        self.max_frequency_cv = float(max_frequency_cv)
        if blas_threads is not None and not (isinstance(blas_threads, int) and blas_threads >= 1):
            raise ConfigError(f"blas_threads must be None or an integer >= 1, got {blas_threads!r}")
        self.blas_threads = blas_threads
        self.rate_out_hz_ = self.rate_hz / self.decimation
        lo, hi = self.band
        self.f_low_ = lo if lo > 0 else hi / 20  # lowest frequency the defaults are sized for

    # ------------------------------------------------------------------ streaming
    def _start(self, p: int) -> None:
        refs = tuple(range(p)) if self.references is None else self.references
        if max(refs) >= p:
            raise DataError(f"references {refs} exceed the {p} channels of the data")
        r = len(refs)
        rows_order = order_block_rows(self.max_order, p, r)
        if self.block_rows is None:  # the sizing rule (identify/sizing.py)
            self.block_rows_ = default_block_rows(
                self.rate_out_hz_, self.f_low_, self.max_order, p, r
            )
        else:
            if self.block_rows < rows_order:
                raise ConfigError(
                    f"block_rows {self.block_rows} too small for max_order "
                    f"{self.max_order} with {r} references and {p} channels: "
                    f"need >= {rows_order}"
                )
            self.block_rows_ = self.block_rows
        n_lags = 2 * self.block_rows_ - 1
        self.lag_span_s_ = lag_span_s(self.block_rows_, self.rate_out_hz_)
        dur = self.block_duration_s or BLOCK_CYCLES / self.f_low_
        block_len = max(4 * n_lags, round(dur * self.rate_out_hz_))
        n_b = self.n_blocks
        if self.window_s is not None:
            n_b = max(2, round(self.window_s * self.rate_out_hz_ / block_len))
        self.n_channels_ = p
        self.references_ = refs
        self.channels_ = self.channels or tuple(f"ch{k}" for k in range(p))
        self.filter_ = StreamFilter(
            self.rate_hz, self.decimation, self.band[0] / 2 if self.band[0] > 0 else None, p
        )
        self.covariances_ = CovarianceAccumulator(
            p,
            n_lags,
            refs,
            block_len,
            n_b,
            sliding=self.window_s is not None,
            single=SINGLE_PRODUCTS and self.band[0] > 0,  # high-passed: zero-mean samples
        )
        self.clip_ = ClipTracker(p)
        self.n_samples_seen_ = 0

    def partial_fit(self, block: ArrayLike) -> SSICov:
        """Accumulate one block of samples, shape (n_samples, n_channels) [any unit].

        Raises DataError for a wrong shape, a channel-count change or non-finite values (the
        block is then not used).
        """
        p = None if not hasattr(self, "n_channels_") else self.n_channels_
        if p is None and self.channels is not None:
            p = len(self.channels)
        x = as_block(block, p)
        if not hasattr(self, "n_channels_"):
            self._start(x.shape[1])
        xt = np.ascontiguousarray(x.T)  # channel-major, as the clipping check and filters take it
        self.clip_.update_channels(xt)
        self._accumulate(x, channel_major=xt)
        return self

    def _accumulate(
        self,
        x: NDArray[np.float64],
        clip: ClipTracker | None = None,
        decimated: NDArray[np.float64] | None = None,
        channel_major: NDArray[np.float64] | None = None,
    ) -> None:
        """Filter and accumulate a block ``as_block`` validated already; clipping is tracked by
        the caller (``clip``: a tracker shared with the caller, e.g. by ``MultiBandSSI``).
        ``decimated``: ``x`` already low-passed and decimated by ``self.decimation`` (by the
        caller's ``DecimationCascade``, channel-major: (n_channels, m)), so only the high-pass
        is left to do; else ``channel_major``: ``x`` as (n_channels, n), C-ordered."""
        if not hasattr(self, "n_channels_"):
            self._start(x.shape[1])
            if clip is not None:
                self.clip_ = clip
        self.n_samples_seen_ += len(x)
        with blas_limits(self.blas_threads):
            # the filters and the covariances take the samples channel-major (n_channels, n)
            if decimated is None:
                y = self.filter_(x.T if channel_major is None else channel_major)
            else:
                y = self.filter_.highpass(decimated)
            self.covariances_.update_channels(y)

    # ------------------------------------------------------------------ estimation
    def _check(self) -> tuple[CovarianceGroups, tuple[str, ...]]:
        if not hasattr(self, "n_channels_"):
            raise DataError("no data: call partial_fit before estimate")
        const = np.flatnonzero(self.clip_.max_ == self.clip_.min_)
        if const.size:
            names = ", ".join(self.channels_[k] for k in const)
            raise DataError(f"constant channel(s): {names} (no dynamic content)")
        groups = self.covariances_.snapshot()
        n = groups.n_samples
        need = max(
            MIN_LAG_MULTIPLE * self.covariances_.n_lags,
            math.ceil(MIN_CYCLES * self.rate_out_hz_ / self.f_low_),
        )
        if n < need:
            raise DataError(
                f"record too short: {n / self.rate_out_hz_:.2f} s ({n} samples at "
                f"{self.rate_out_hz_:g} Hz) but the band {self.band} Hz with {self.block_rows_} "
                f"block rows needs at least {need / self.rate_out_hz_:.2f} s ({need} samples)"
            )
        clipped = np.flatnonzero(self.clip_.clipped())
        quality = tuple(f"clipped:{self.channels_[k]}" for k in clipped)
        return groups, quality

    def _realise(
        self,
        groups: CovarianceGroups,
        exclude: int | None,
        orders: tuple[int, ...],
        basis: NDArray | None = None,
    ) -> tuple[list[OrderPoles], NDArray]:
        """Poles at ``orders`` (sub-block ``exclude`` left out) and the right singular vectors.

        With ``basis`` (rows: the nominal Hankel matrix's leading right singular vectors, at
        least ``max(orders)``), the SVD is that of ``H basis^T``: its leading left singular
        subspaces equal those of ``H`` to first order in ``H - H_nominal`` (the range of
        ``(H_0 + dH) V_k`` is ``U_k + dH V_k S_k^-1`` + second order, as is the perturbed leading
        subspace), and the poles depend only on those subspaces -- so a replicate costs a
        (rows x k) SVD instead of a (rows x cols) one.
        """
        h = block_hankel(groups.covariances(exclude), self.block_rows_)  # [1]
        u, s, vt = svd(h if basis is None else h @ basis.T)
        return realize_ssi(u, s, self.n_channels_, orders, 1.0 / self.rate_out_hz_), vt

    def model_orders(self) -> tuple[int, ...]:
        """Model orders realised: 2, 4, ..., max_order (limited by the Hankel size)."""
        r = len(self.references_)
        top = min(self.max_order, r * self.block_rows_, self.n_channels_ * (self.block_rows_ - 1))
        return tuple(range(2, top + 1, 2))

    def estimate(self, wanted: Callable[[float], bool] | None = None) -> Identification:
        """Identify the modes from all data so far (or the sliding window).

        ``wanted`` (frequency [Hz] -> bool), if given, keeps only the selected modes it accepts
        (before their uncertainty is computed: the multi-band merge uses it to skip modes another
        sub-band owns). Raises DataError if the record is too short for the band, a channel is
        constant, or no data were fed. Returns an Identification (possibly with no modes:
        nothing is invented).
        """
        with blas_limits(self.blas_threads):
            return self.finish(self.nominal(), wanted)

    def nominal(self) -> Nominal:
        """The full-data realisation and pole selection (no uncertainty yet)."""
        with blas_limits(self.blas_threads):
            groups, quality = self._check()
            orders = self.model_orders()
            realised, vt = self._realise(groups, None, orders)
            modes, diagram = select_modes(
                realised, self.criteria, self.band, duration_s=groups.n_samples / self.rate_out_hz_
            )
            return Nominal(groups, quality, orders, realised, vt, tuple(modes), diagram)

    def finish(self, nom: Nominal, wanted: Callable[[float], bool] | None = None) -> Identification:
        """The estimate from a ``nominal()``: the wanted modes with their uncertainty."""
        with blas_limits(self.blas_threads):
            return self._finish(nom, wanted)

    def _finish(self, nom: Nominal, wanted: Callable[[float], bool] | None) -> Identification:
        groups, quality, orders, realised = nom.groups, nom.quality, nom.orders, nom.realised
        modes, diagram = list(nom.modes), nom.diagram
        if modes:
            # sub-blocks sized by every selected mode, wanted or not (the same grouping as
            # without ``wanted``: the standard deviations do not depend on what else is asked)
            tau = max(
                1 / (2 * np.pi * max(m.damping_ratio, BANDWIDTH_FLOOR) * m.frequency_hz)
                for m in modes
            )
            target = BLOCK_CORRELATION_TIMES * tau * self.rate_out_hz_
            # also at most n_blocks groups, so the cost per estimate stays flat
            while groups.n_groups >= 2 * MIN_UNCERTAINTY_GROUPS and (
                np.median(groups.n) < target or groups.n_groups > self.n_blocks
            ):
                groups = groups.merged_pairs()  # same total: the estimate does not change
        if wanted is not None:
            modes, diagram = keep_modes(
                modes, diagram, [k for k, m in enumerate(modes) if wanted(m.frequency_hz)]
            )
        notes: tuple[str, ...] = ()
        n_g = groups.n_groups
        if self.uncertainty == "jackknife" and n_g >= 2 and modes:
            if REPLICATES == "first_order":  # identify/linearized.py
                df, dz = first_order_deltas(
                    groups,
                    self.block_rows_,
                    nom.vt,
                    realised,
                    modes,
                    self.n_channels_,
                    1.0 / self.rate_out_hz_,
                    max(orders),
                )
            else:
                basis = nom.vt[: max(orders)]

                def replicate(j: int, need: tuple[int, ...]) -> dict[int, OrderPoles]:
                    return {op.order: op for op in self._realise(groups, j, need, basis)[0]}

                df, dz = mode_deltas(realised, _fewer_orders(modes), replicate, n_g)
            weights = groups.n / groups.n.sum()
            f_std, _ = stds(df, weights)
            f0 = np.array([m.frequency_hz for m in modes])
            z0 = np.maximum(np.abs([m.damping_ratio for m in modes]), BANDWIDTH_FLOOR)
            limit = np.minimum(self.max_frequency_cv, z0) * f0
            keep = [k for k in range(len(modes)) if not f_std[k] > limit[k]]
            if len(keep) < len(modes):
                notes = (f"rejected_uncertain:{len(modes) - len(keep)}",)
                modes, diagram = keep_modes(modes, diagram, keep)
                df, dz = df[keep], dz[keep]
        else:
            df = dz = np.full((len(modes), 0), np.nan)
            weights = np.zeros(0)
        return assemble(
            realised,
            modes,
            diagram,
            df,
            dz,
            weights,
            self.channels_,
            self.rate_out_hz_,
            groups.n_samples,
            record_quality=quality,
            notes=notes,
            lag_span_s=self.lag_span_s_,
            output_only=True,
        )


@dataclass(frozen=True, slots=True)
class Nominal:
    """The full-data part of an estimate (``SSICov.nominal``), before the uncertainty.

    Attributes
    ----------
    groups : the sub-block sums used; quality : record flags; orders : the orders realised
    realised : poles per order; vt : the Hankel matrix's right singular vectors (rows)
    modes : the selected modes; diagram : the stabilisation diagram
    """

    groups: CovarianceGroups
    quality: tuple[str, ...]
    orders: tuple[int, ...]
    realised: list[OrderPoles]
    vt: NDArray
    modes: tuple[ModeMembers, ...]
    diagram: StabilisationDiagram


def _fewer_orders(modes: Sequence[ModeMembers]) -> list[ModeMembers]:
    """The modes with their poles at ``REPLICATE_ORDERS`` common orders at most.

    A replicate's change is the median over the orders used (``uncertainty.mode_deltas``); the
    changes at different orders are nearly equal, so a few orders give the same median at a
    fraction of the cost (one eigenproblem per order and replicate). The orders are shared by
    all modes (evenly spread over the orders any mode has), so a replicate realises at most
    ``REPLICATE_ORDERS`` orders whatever the number of modes; a mode left with fewer than
    ``MIN_REPLICATE_ORDERS`` of them keeps that many of its own, evenly spread.
    """
    used = sorted({i for m in modes for i, _ in m.members})
    if len(used) <= REPLICATE_ORDERS:
        return list(modes)
    pick = {
        used[k]
        for k in np.unique(np.round(np.linspace(0, len(used) - 1, REPLICATE_ORDERS)).astype(int))
    }
    out = []
    for m in modes:
        mine = tuple(mb for mb in m.members if mb[0] in pick)
        if len(mine) < min(MIN_REPLICATE_ORDERS, len(m.members)):
            k = len(m.members)
            n = min(MIN_REPLICATE_ORDERS, k)
            own = np.unique(np.round(np.linspace(0, k - 1, n)).astype(int))
            mine = tuple(m.members[i] for i in own)
        out.append(dataclasses.replace(m, members=mine))
    return out


def identify(data: ArrayLike, rate_hz: float, **options: object) -> Identification:
    """One-shot SSI-COV of a record of shape (n_samples, n_channels); options as ``SSICov``."""
    return SSICov(rate_hz, **options).partial_fit(data).estimate()  # type: ignore[arg-type]
