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
    sum_y2 : shape (n_groups, p), sum of squared samples
    n : shape (n_groups,), samples per sub-block
    references : indices of the reference channels, length r
    """

    sums: NDArray[np.float64]
    pairs: NDArray[np.int64]
    sum_y: NDArray[np.float64]
    sum_y2: NDArray[np.float64]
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
            pair(self.sum_y2),
            pair(self.n),
            self.references,
        )

    def variances(self) -> NDArray[np.float64]:
        """Per-channel variance over all sub-blocks, shape (p,)."""
        n = self.n.sum()
        m = self.sum_y.sum(0) / n
        return np.maximum(self.sum_y2.sum(0) / n - m**2, 0.0)


class _Group:
    __slots__ = ("n", "pairs", "sum_y", "sum_y2", "sums")

    def __init__(self, n_lags: int, p: int, r: int):
        self.sums = np.zeros((n_lags + 1, p, r))
        self.pairs = np.zeros(n_lags + 1, dtype=np.int64)
        self.sum_y = np.zeros(p)
        self.sum_y2 = np.zeros(p)
        self.n = 0

    def merged(self, other: _Group) -> _Group:
        g = _Group.__new__(_Group)
        g.sums = self.sums + other.sums
        g.pairs = self.pairs + other.pairs
        g.sum_y = self.sum_y + other.sum_y
        g.sum_y2 = self.sum_y2 + other.sum_y2
        g.n = self.n + other.n
        return g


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
    ):
        self.p, self.n_lags, self.references = n_channels, n_lags, tuple(references)
        self.r = len(self.references)
        self.block_length = int(block_length)
        self.n_blocks = int(n_blocks)
        self.sliding = sliding
        self._groups: deque[_Group] = deque(maxlen=n_blocks if sliding else None)
        self._current = _Group(n_lags, self.p, self.r)
        self._tail = np.empty((n_channels, 0))  # the last n_lags samples, channel-major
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
        t = self._tail.shape[1]
        m = seg.shape[1]
        if t < L:
            # start of the record: fewer than L past samples. Zeros stand in for the samples
            # before the first: their products add nothing, so the steady-state product below
            # gives the sums; the pairs of lag l are those whose trailing sample exists
            z = np.concatenate([np.zeros((self.p, L - t)), self._tail, seg], axis=1)
            g.pairs += np.clip(m + t - np.arange(L + 1), 0, m)
        else:
            z = np.concatenate([self._tail, seg], axis=1) if t else np.ascontiguousarray(seg)
            g.pairs += m
        # all lags share the leading samples z[:, L:]; one (p x m)(m x r) gemm per lag on views
        # of the reference rows [1], the L + 1 views one strided stack for one broadcast matmul
        # (measured 5-12x faster than one gemm on a materialised (m, (L+1) r) lagged matrix,
        # whose copy dominated; and 1.1-3x faster than a Python loop of the same gemms, most
        # for the short sub-blocks of slow sub-bands)
        zr = z[refs] if self.r < self.p or refs != list(range(self.p)) else z
        row, col = zr.strides
        lagged = as_strided(  # lagged[l] = zr[:, L - l : L - l + m].T, l = 0 .. L
            zr[:, L:], shape=(L + 1, m, self.r), strides=(-col, col, row), writeable=False
        )
        lead = z[:, L:]  # the samples of seg
        g.sums += np.matmul(lead, lagged)
        ones = np.ones(m)  # row sums as gemv
        g.sum_y += lead @ ones
        g.sum_y2 += (lead * lead) @ ones
        g.n += m
        self.n_seen += m
        real = z[:, L - t :] if t < L else z  # (the zeros are not kept)
        self._tail = real[:, max(0, real.shape[1] - L) :].copy() if L else z[:, :0]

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
            sum_y2=np.stack([g.sum_y2 for g in groups]),
            n=np.array([g.n for g in groups], dtype=np.int64),
            references=self.references,
        )
        for a in (out.sums, out.pairs, out.sum_y, out.sum_y2, out.n):
            a.flags.writeable = False
        return out
