"""Incremental lagged output covariances, kept per sub-block (for uncertainty and sliding windows).

For outputs ``y_k`` (p channels) and reference outputs ``y_k^ref`` (r of them) the estimate of the
lag-``l`` covariance is [1]

    R_l = 1/N_l * sum_k y_{k+l} (y_k^ref)^T  -  m (m^ref)^T ,

with ``N_l`` the number of pairs and ``m`` the sample mean (the mean term removes a DC offset when
no high-pass is used; it is O(1/N) otherwise).

Every pair ``(k+l, k)`` is assigned to the sub-block holding its *leading* sample ``k+l``; the last
``n_lags`` samples of the previous block are carried, so the sums over all sub-blocks equal the sums
of one batch exactly (up to floating-point summation order), whatever the block sizes fed.
Sub-block boundaries are fixed multiples of the sub-block length counted from the first sample.

Single precision (``single=True``, the default path's choice for every high-passed sub-band):
the lagged products of each piece (at most ~4000 samples, ``_chunk``) are taken in float32 and
added to float64 sums. Rounding is then ~1e-7 of the sums (measured 0.4-2e-7 on white noise,
against 4e-16 in double), while their sampling error is ~1/sqrt(N): 4e-3 for a 300 s record
at 50 Hz, so rounding is >1e4 times smaller; on the BAH wing's records the estimates moved by
< 4e-5 of their standard deviations (< 3e-4 on the demo's session, where a few borderline
poles changed the selection). It needs zero-mean samples: a DC offset large against
the fluctuation would leave the covariance as the difference of two nearly equal float32 sums
(``- m m^T`` below), so a band without a high-pass keeps double precision; so does a piece
whose samples are in units so large or small that float32 could not hold their products
(``SINGLE_RANGE``). The products cost ~1.3x less in single precision, ~1.7x with
``_paired_products`` (two lags per product).

Two memory policies, both bounded:

- growing (test point): when ``2 * n_blocks`` sub-blocks are complete, neighbours are merged pairwise
  and the sub-block length doubles, so between ``n_blocks`` and ``2 n_blocks`` sub-blocks of equal
  length cover the whole record;
- sliding: a deque of the last ``n_blocks`` complete sub-blocks (the oldest is dropped), so the
  estimate covers a window of fixed length.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import as_strided
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class CovarianceGroups:
    """Lagged-product sums of ``n_groups`` sub-blocks.

    Attributes
    ----------
    sums : shape (n_groups, n_lags + 1, p, r), ``sum y_{k+l} (y_k^ref)^T`` per sub-block
    pairs : shape (n_groups, n_lags + 1), number of pairs per lag
    sum_y : shape (n_groups, p), sum of samples
    n : shape (n_groups,), samples per sub-block
    references : indices of the reference channels, length r
    """

    sums: NDArray[np.float64]
    pairs: NDArray[np.int64]
    sum_y: NDArray[np.float64]
    n: NDArray[np.int64]
    references: tuple[int, ...]

    @property
    def n_groups(self) -> int:
        return int(self.n.shape[0])

    @property
    def n_samples(self) -> int:
        return int(self.n.sum())

    def covariances(self, exclude: int | None = None) -> NDArray[np.float64]:
        """Covariances R_0..R_L, shape (n_lags + 1, p, r), optionally leaving sub-block out. [1]"""
        s, c, sy, n = self.sums.sum(0), self.pairs.sum(0), self.sum_y.sum(0), self.n.sum()
        if exclude is not None:
            s = s - self.sums[exclude]
            c = c - self.pairs[exclude]
            sy = sy - self.sum_y[exclude]
            n = n - self.n[exclude]
        m = sy / n
        return s / c[:, None, None] - np.outer(m, m[list(self.references)])[None]

    def merged_pairs(self) -> CovarianceGroups:
        """Neighbouring sub-blocks summed pairwise (an odd last one kept): half as many, twice as long."""
        k = self.n_groups

        def pair(a: NDArray) -> NDArray:
            out = a[: k - k % 2].reshape(k // 2, 2, *a.shape[1:]).sum(1)
            return np.concatenate([out, a[k - 1 :]]) if k % 2 else out

        return CovarianceGroups(
            pair(self.sums),
            pair(self.pairs),
            pair(self.sum_y),
            pair(self.n),
            self.references,
        )


class _Group:
    __slots__ = ("n", "pairs", "sum_y", "sums")

    def __init__(self, n_lags: int, p: int, r: int):
        self.sums = np.zeros((n_lags + 1, p, r))
        self.pairs = np.zeros(n_lags + 1, dtype=np.int64)
        self.sum_y = np.zeros(p)
        self.n = 0

    def merged(self, other: _Group) -> _Group:
        g = _Group.__new__(_Group)
        g.sums = self.sums + other.sums
        g.pairs = self.pairs + other.pairs
        g.sum_y = self.sum_y + other.sum_y
        g.n = self.n + other.n
        return g


#: single-precision pieces of at least this many samples take the paired products
#: (``_paired_products``) when the output of one lag, p x r, is smaller than
#: ``PAIRED_MAX_OUTPUT``; otherwise one product per lag (the pairing's copy and corrections
#: cost more than it saves on short pieces, and a large output keeps the BLAS kernel busy
#: anyway: measured, 10 x 10 at 4000 samples 1.34x faster paired, 16 x 16 even, 32 x 32 0.9x)
PAIRED_MIN_SAMPLES = 1024
PAIRED_MAX_OUTPUT = 256


#: single precision only while every channel's largest magnitude in the piece is within
#: 2^+-50 (~1e+-15): its products then lie within 2^+-100, and sums of a few thousand of them
#: far inside float32's normal range (2^-126 .. 2^128); a piece outside (samples in odd units)
#: is taken in double
SINGLE_RANGE = 2.0**50


def _fits_single(z: NDArray[np.float64]) -> bool:
    """Whether the lagged products of ``z`` (p, n) can be taken in float32 (``SINGLE_RANGE``;
    all-zero channels have zero products in any precision)."""
    top = np.abs(z).max(axis=1)
    top = top[top > 0]
    return not top.size or bool(top.min() > 1 / SINGLE_RANGE and top.max() < SINGLE_RANGE)


def _paired_products(
    z: NDArray[np.float64], zp: NDArray, zr: NDArray, past: int, n_lags: int, refs: list[int]
) -> NDArray[np.float64]:
    """``sum_t y_t (y_{t-l}^ref)^T`` over the samples ``z[:, past:]``, lags ``l = 0 .. n_lags``.

    ``z`` (p, past + m) holds ``past = n_lags + 1`` earlier samples first; ``zp`` is ``z`` in
    the precision of the products and ``zr`` its reference rows. Two lags share each product:
    the leading samples stacked with the same samples one step earlier, ``[y_t; y_{t-1}]``
    (2p x m), times the references at the even lag ``2j`` give lag ``2j`` (top half) and lag
    ``2j - 1`` (bottom half) at once. The bottom half's pairs are those led by ``t - 1``, one
    sample earlier than this piece's: the pair led by the sample before the piece is taken
    out and the one led by its last sample put in (two outer products per odd lag). Half as
    many products of twice the height: measured 1.3x faster than one product per lag in single
    precision for 10 channels (the 10 x 10 output of one lag keeps the BLAS kernel below its
    peak); in double precision no faster, so double keeps one product per lag.
    """
    p, m, r = z.shape[0], z.shape[1] - past, zr.shape[0]
    half = (n_lags + 1) // 2  # products at the even lags 0, 2, .., 2 half <= past
    lead = np.empty((2 * p, m), dtype=zp.dtype)
    lead[:p] = zp[:, past:]
    lead[p:] = zp[:, past - 1 : past - 1 + m]
    row, col = zr.strides
    lagged = as_strided(  # lagged[j] = zr[:, past - 2j : past - 2j + m].T
        zr[:, past:], shape=(half + 1, m, r), strides=(-2 * col, col, row), writeable=False
    )
    out = np.matmul(lead, lagged)  # (half + 1, 2p, r)
    sums = np.empty((n_lags + 1, p, r))
    sums[0::2] = out[: n_lags // 2 + 1, :p]
    shift = 2 * np.arange(1, half + 1)
    rows = np.asarray(refs)[:, None]
    before = z[rows, past - shift[None, :]].T[:, None, :] * z[:, past - 1][None, :, None]
    last = z[rows, past + m - shift[None, :]].T[:, None, :] * z[:, past + m - 1][None, :, None]
    sums[1::2] = out[1:, p:] - before + last  # odd lags 2j - 1, j = 1 .. half
    return sums


class CovarianceAccumulator:
    """Streaming sums of lagged products over fixed sub-blocks.

    Parameters
    ----------
    n_channels : p
    n_lags : largest lag L kept (covariances R_0..R_L)
    references : indices of the r reference channels
    block_length : initial sub-block length [samples]
    n_blocks : growing: merge when 2 * n_blocks are complete; sliding: deque length
    sliding : sliding-window policy instead of growing
    single : take the lagged products in single precision (each piece's sums added in double):
        for zero-mean samples only, e.g. high-passed (see "Single precision" in the module doc)
    """

    #: a partial sub-block shorter than this fraction is merged into the previous one on snapshot
    PARTIAL_FRACTION = 0.5

    def __init__(
        self,
        n_channels: int,
        n_lags: int,
        references: tuple[int, ...],
        block_length: int,
        n_blocks: int,
        sliding: bool = False,
        single: bool = False,
    ):
        self.single = bool(single)
        self.p, self.n_lags, self.references = n_channels, n_lags, tuple(references)
        self.r = len(self.references)
        self.block_length = int(block_length)
        self.n_blocks = int(n_blocks)
        self.sliding = sliding
        self._groups: deque[_Group] = deque(maxlen=n_blocks if sliding else None)
        self._current = _Group(n_lags, self.p, self.r)
        self._tail = np.empty((n_channels, 0))  # the last n_lags + 1 samples, channel-major
        self.n_seen = 0
        # samples per unit of work (bounded temporaries: the start-of-record products, the tail)
        self._chunk = max(64, (1 << 20) // (self.r * (n_lags + 1)))

    def update(self, x: NDArray[np.float64]) -> None:
        """Add samples of shape (n_samples, p) (already filtered and decimated)."""
        self.update_channels(x.T)

    def update_channels(self, x: NDArray[np.float64]) -> None:
        """Add samples channel-major, shape (p, n_samples), as the streaming filters give them."""
        n = x.shape[1]
        if not self.sliding:
            self._regroup(self._final_length(n))
        pos = 0
        while pos < n:
            take = min(self.block_length - self._current.n, n - pos)
            for c in range(pos, pos + take, self._chunk):
                self._add(x[:, c : min(c + self._chunk, pos + take)])
            pos += take
            if self._current.n == self.block_length:
                self._close()

    def _final_length(self, n: int) -> int:
        """The sub-block length after ``n`` more samples (growing policy, merges included)."""
        k, length, filled = len(self._groups), self.block_length, self._current.n
        while n > 0:
            take = min(length - filled, n)
            filled, n = filled + take, n - take
            if filled == length:
                k, filled = k + 1, 0
                if k >= 2 * self.n_blocks:
                    k, length = k // 2, length * 2
        return length

    def _regroup(self, length: int) -> None:
        """Merge the sub-blocks so far to ``length`` (a power-of-two multiple of today's) at once.

        The merges ``update`` would do one by one while it adds a long record, done before it
        adds: the products are then taken in sub-blocks of the final length, a few long
        matrix products instead of many short ones (the sums are the same: a sub-block's sums
        are the sums of its halves). Growing policy only: its sub-blocks are aligned multiples
        of the length from the first sample, and merging never leaves ``2 * n_blocks`` or more.
        """
        factor = length // self.block_length
        if factor <= 1:
            return
        groups = list(self._groups)
        whole = len(groups) // factor
        merged = []
        for j in range(whole + 1):
            part = groups[j * factor : (j + 1) * factor]
            if j == whole:  # the new partial sub-block: the rest and the current one
                part.append(self._current)
            g = part[0]
            for other in part[1:]:
                g = g.merged(other)
            merged.append(g)
        self._current = merged.pop()
        self._groups = deque(merged)
        self.block_length = length

    def _add(self, seg: NDArray[np.float64]) -> None:
        """Add one piece of a sub-block, channel-major (p, m)."""
        g, L, refs = self._current, self.n_lags, list(self.references)
        past = L + 1  # samples kept before the piece: the paired products reach lag L + 1
        t = self._tail.shape[1]
        m = seg.shape[1]
        if t < past:
            # start of the record: fewer than L + 1 past samples. Zeros stand in for the samples
            # before the first: their products add nothing, so the steady-state product below
            # gives the sums; the pairs of lag l are those whose trailing sample exists
            z = np.concatenate([np.zeros((self.p, past - t)), self._tail, seg], axis=1)
            g.pairs += np.clip(m + t - np.arange(L + 1), 0, m)
        else:
            z = np.concatenate([self._tail, seg], axis=1) if t else np.ascontiguousarray(seg)
            g.pairs += m
        single = self.single and _fits_single(z)
        zp = z.astype(np.float32) if single else z
        zr = zp[refs] if self.r < self.p or refs != list(range(self.p)) else zp
        if single and m >= PAIRED_MIN_SAMPLES and self.p * self.r < PAIRED_MAX_OUTPUT:
            g.sums += _paired_products(z, zp, zr, past, L, refs)
        else:
            # all lags share the leading samples z[:, past:]; one (p x m)(m x r) gemm per lag on
            # views of the reference rows [1], the L + 1 views one strided stack for one
            # broadcast matmul (measured 5-12x faster than one gemm on a materialised
            # (m, (L+1) r) lagged matrix, whose copy dominated)
            row, col = zr.strides
            lagged = as_strided(  # lagged[l] = zr[:, past - l : past - l + m].T, l = 0 .. L
                zr[:, past:], shape=(L + 1, m, self.r), strides=(-col, col, row), writeable=False
            )
            g.sums += np.matmul(zp[:, past:], lagged)
        lead = z[:, past:]  # the samples of seg
        g.sum_y += lead @ np.ones(m)  # row sums as gemv
        g.n += m
        self.n_seen += m
        real = z[:, past - t :] if t < past else z  # (the zeros are not kept)
        self._tail = real[:, max(0, real.shape[1] - past) :].copy()

    def _close(self) -> None:
        self._groups.append(self._current)
        self._current = _Group(self.n_lags, self.p, self.r)
        if not self.sliding and len(self._groups) >= 2 * self.n_blocks:
            gs = list(self._groups)
            self._groups = deque(gs[k].merged(gs[k + 1]) for k in range(0, len(gs), 2))
            self.block_length *= 2

    def snapshot(self) -> CovarianceGroups:
        """Immutable sums of the complete sub-blocks plus the current partial one.

        A partial sub-block of at least ``PARTIAL_FRACTION`` of the sub-block length is a group of
        its own; a shorter one is merged into the last complete sub-block.
        """
        groups = list(self._groups)
        cur = self._current
        if cur.n > 0:
            if not groups or cur.n >= self.PARTIAL_FRACTION * self.block_length:
                groups.append(cur)
            else:
                groups[-1] = groups[-1].merged(cur)
        if not groups:
            groups = [cur]
        out = CovarianceGroups(
            sums=np.stack([g.sums for g in groups]),
            pairs=np.stack([g.pairs for g in groups]),
            sum_y=np.stack([g.sum_y for g in groups]),
            n=np.array([g.n for g in groups], dtype=np.int64),
            references=self.references,
        )
        for a in (out.sums, out.pairs, out.sum_y, out.n):
            a.flags.writeable = False
        return out
