"""Streaming pre-processing chosen from the band of interest: anti-aliased decimation, detrending.

The filters are applied causally with carried state (``scipy.signal.sosfilt`` with ``zi``) and the
decimation keeps every ``q``-th sample counted from the first sample ever seen, so feeding a record
in blocks of any size gives exactly the samples one batch would.

Why filtering does not bias output-only identification: the same scalar filter ``F(q)`` is applied to
every channel, so ``F(q) G(q) e = G(q) F(q) e`` -- it only colours the unknown excitation. Its poles
appear as extra, well-damped poles near the filter corners, outside the band, and are discarded by the
band and damping limits of the pole selection.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from flutterwatch.predictor.errors import ConfigError, DataError

#: order of the Butterworth anti-aliasing low-pass; its least-damped poles have zeta = sin(pi/16)
LOWPASS_ORDER = 8
#: the decimated rate is at least this many times the top of the band (Nyquist >= 1.5 x band top).
#: Anti-alias margin: the low-pass corner (``LOWPASS_FRACTION`` x the new Nyquist) is then at
#: >= 1.2 x the band top, so its poles (zeta >= sin(pi/16) = 0.2) sit outside the band and the
#: band is passed within 0.25 dB at its top (0.01 dB below 0.8 of it); what folds into the band
#: comes from >= 2 x the band top, where the 8th-order filter attenuates >= 35 dB (and is
#: outside the band's poles anyway).
OVERSAMPLING = 3.0
#: low-pass corner as a fraction of the decimated Nyquist frequency (as scipy.signal.decimate)
LOWPASS_FRACTION = 0.8
#: order of the Butterworth high-pass (detrending) at half the bottom of the band
HIGHPASS_ORDER = 2


def check_band(rate_hz: float, band: tuple[float, float] | None) -> tuple[float, float]:
    """Validated band ``(lo, hi)`` [Hz]; ``None`` means ``(0, 0.4 * rate_hz)``."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate_hz must be a finite number > 0, got {rate_hz!r}")
    if band is None:
        return 0.0, 0.4 * float(rate_hz)
    try:
        lo, hi = (float(band[0]), float(band[1]))
    except (TypeError, ValueError, IndexError) as exc:
        raise ConfigError(f"band must be a pair (lo_hz, hi_hz), got {band!r}") from exc
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ConfigError(f"band must satisfy 0 <= lo < hi (finite), got {band!r}")
    if hi > 0.4 * rate_hz:
        raise ConfigError(
            f"band top {hi} Hz must be <= 0.4 * rate_hz = {0.4 * rate_hz} Hz "
            "(room for the anti-aliasing filter)"
        )
    return lo, hi


def choose_decimation(rate_hz: float, band: tuple[float, float]) -> int:
    """Largest integer factor ``q`` keeping the decimated rate >= ``OVERSAMPLING * band[1]``."""
    # (a top placed at rate / (OVERSAMPLING q) by bands.octave_bands gets q despite rounding)
    return max(1, math.floor(rate_hz / (OVERSAMPLING * band[1]) * (1 + 1e-12)))


@functools.lru_cache(maxsize=256)
def _butter(order: int, wn: float, btype: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A Butterworth design as second-order sections (``wn`` relative to Nyquist) and its
    unit-step steady state (``sosfilt_zi``), cached: every sliding window's sub-bands design the
    same few filters again (measured 5 % of a replay)."""
    sos = signal.butter(order, wn, btype=btype, output="sos")
    zi = signal.sosfilt_zi(sos)
    sos.flags.writeable = False
    zi.flags.writeable = False
    return sos, zi


class SosStream:
    """A Butterworth design (``_butter``'s arguments) applied causally, state carried between
    blocks; it starts at the steady state of the first sample (as ``scipy.signal.filtfilt``
    does), so a DC offset does not ring through the record.

    Blocks are channel-major, shape (n_channels, n_samples), as every streaming filter here:
    ``sosfilt`` runs along the contiguous last axis (along axis 0 of (n_samples, n_channels) it
    copies the block to that layout and back: ~2x the time of the filter itself for 10 channels).
    """

    def __init__(self, order: int, wn: float, btype: str):
        sos, zi = _butter(order, wn, btype)
        # a copy: scipy's sosfilt wants writable sections, the cache keeps read-only ones
        self._sos, self._sos_zi = sos.copy(), zi
        self._zi: NDArray | None = None

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Filter one block (n_channels, n_samples) -> the same shape."""
        if not x.shape[-1]:
            return x
        if self._zi is None:
            self._zi = self._sos_zi[:, None, :] * x[:, 0][None, :, None]
        y, self._zi = signal.sosfilt(self._sos, x, axis=-1, zi=self._zi)
        return y


class Decimator:
    """Causal anti-aliasing low-pass and downsampling by ``q``, with state carried between blocks.

    The low-pass (order ``LOWPASS_ORDER``, corner ``LOWPASS_FRACTION`` x the new Nyquist) is a
    ``SosStream``; the kept samples are every ``q``-th counted from the first sample ever seen.
    ``q = 1``: the identity.
    """

    def __init__(self, q: int):
        self.q = int(q)
        self._lp = (
            SosStream(LOWPASS_ORDER, LOWPASS_FRACTION / self.q, "lowpass") if self.q > 1 else None
        )
        self._n_in = 0  # samples seen at the input rate

    def __call__(self, block: NDArray[np.float64]) -> NDArray[np.float64]:
        """Low-pass and downsample one block (n_channels, n_samples) -> (n_channels, m)."""
        if block.shape[-1] == 0 or self._lp is None:
            return block
        x = self._lp(block)
        first = (-self._n_in) % self.q  # index in this block of the next kept sample
        self._n_in += block.shape[-1]
        return x[:, first :: self.q]


class StreamFilter:
    """Causal low-pass + downsample by ``q`` + high-pass, with state carried between blocks.

    Parameters
    ----------
    rate_hz : input sample rate [Hz]
    q : decimation factor (1: no low-pass, no downsampling)
    highpass_hz : high-pass corner [Hz] applied at the decimated rate, or None for none
    n_channels : number of channels

    The filter states start at the steady state of the first sample (as ``scipy.signal.filtfilt``
    does), so a DC offset does not ring through the record. ``highpass`` alone takes samples
    decimated elsewhere (a ``DecimationCascade``'s) instead of the raw ones.
    """

    def __init__(self, rate_hz: float, q: int, highpass_hz: float | None, n_channels: int):
        self.q = int(q)
        self.rate_out_hz = rate_hz / self.q
        self.decimate = Decimator(self.q)
        self._hp = (
            SosStream(HIGHPASS_ORDER, 2.0 * highpass_hz / self.rate_out_hz, "highpass")
            if highpass_hz is not None and highpass_hz > 0
            else None
        )
        self.n_channels = n_channels

    def __call__(self, block: NDArray[np.float64]) -> NDArray[np.float64]:
        """Filter one block (n_channels, n_samples) -> (n_channels, m), C-contiguous."""
        return self.highpass(self.decimate(block))

    def highpass(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The high-pass part only, of samples (n_channels, m) already decimated by ``q``."""
        if self._hp is not None:
            x = self._hp(x)
        return np.ascontiguousarray(x)


class DecimationCascade:
    """The decimations by several factors of one stream, each from the next finer one.

    A factor ``q`` whose divisor ``d`` (the largest other factor dividing it) is also asked for
    is decimated by ``q / d`` from the ``d``-decimated samples (its low-pass at that stage's
    rate), not by ``q`` from the input: the octave sub-bands' factors 2, 4, 8, ... then cost
    about two low-passes at the input rate in all instead of one each. The composite filter of
    ``q`` is the cascade of its stages' low-passes: every stage's corner is at
    ``LOWPASS_FRACTION`` x its own new Nyquist, so each stage passes what the later ones keep
    (its corner >= 2 x theirs) and stops what would fold at its own downsampling. Same output
    for any block sizes fed; the kept samples are every ``q``-th from the first, as ``Decimator``.
    """

    def __init__(self, factors: Sequence[int]):
        self.factors = tuple(sorted({int(q) for q in factors}))
        self._parent: dict[int, int] = {}
        self._stage: dict[int, Decimator] = {}
        for q in self.factors:
            d = max((f for f in self.factors if f < q and q % f == 0), default=1)
            self._parent[q] = d
            self._stage[q] = Decimator(q // d)

    def __call__(self, block: NDArray[np.float64]) -> dict[int, NDArray[np.float64]]:
        """The block (n_channels, n_samples) decimated by every factor: ``{q: samples}``."""
        out = {1: block}
        for q in self.factors:  # ascending: every parent is done before its children
            out[q] = self._stage[q](out[self._parent[q]])
        return out


class ClipTracker:
    """Counts, per channel, the samples equal to the running extreme values (clipping detector).

    A channel is reported clipped when at least ``max(min_count, fraction * n)`` samples sit exactly
    at its maximum or at its minimum: continuous signals repeat their extreme value with probability
    ~0, a saturated converter repeats it for every clipped sample.
    """

    def __init__(self, n_channels: int, min_count: int = 5, fraction: float = 1e-4):
        self.max_ = np.full(n_channels, -np.inf)
        self.min_ = np.full(n_channels, np.inf)
        self.n_at_max_ = np.zeros(n_channels, dtype=np.int64)
        self.n_at_min_ = np.zeros(n_channels, dtype=np.int64)
        self.n_ = 0
        self.min_count = min_count
        self.fraction = fraction

    def update_channels(self, block: NDArray[np.float64]) -> None:
        """Add a block channel-major, (n_channels, n_samples) C-ordered (reduced along its rows:
        numpy reduces axis 0 of a (n_samples, few channels) block ~10x slower)."""
        if block.shape[1] == 0:
            return
        bmax, bmin = block.max(axis=1), block.min(axis=1)
        cmax = np.count_nonzero(block == bmax[:, None], axis=1)
        cmin = np.count_nonzero(block == bmin[:, None], axis=1)
        self.n_ += block.shape[1]
        self.n_at_max_ = np.where(
            bmax > self.max_, cmax, self.n_at_max_ + np.where(bmax == self.max_, cmax, 0)
        )
        self.n_at_min_ = np.where(
            bmin < self.min_, cmin, self.n_at_min_ + np.where(bmin == self.min_, cmin, 0)
        )
        self.max_ = np.maximum(self.max_, bmax)
        self.min_ = np.minimum(self.min_, bmin)

    def clipped(self) -> NDArray[np.bool_]:
        """Boolean per channel; constant channels are not called clipped (they fail elsewhere)."""
        limit = max(self.min_count, self.fraction * self.n_)
        varying = self.max_ > self.min_
        return varying & ((self.n_at_max_ >= limit) | (self.n_at_min_ >= limit))


def as_block(block: object, n_channels: int | None) -> NDArray[np.float64]:
    """Validate a block: 2-D float (n_samples, n_channels), finite, the expected channel count."""
    x = np.asarray(block, dtype=float)
    if x.ndim == 1 and n_channels == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise DataError(f"block must have shape (n_samples, n_channels), got shape {x.shape}")
    if n_channels is not None and x.shape[1] != n_channels:
        raise DataError(f"block has {x.shape[1]} channels, expected {n_channels}")
    if not np.all(np.isfinite(x)):
        row, col = np.argwhere(~np.isfinite(x))[0]
        raise DataError(
            f"block contains non-finite values (first at sample {row}, channel {col}: {x[row, col]})"
        )
    return x
