"""The sizing rule of the identification defaults: decimation and Hankel block rows from the band.

For a band of interest ``[lo, hi]`` [Hz] and a lowest frequency of interest ``f_low`` (``lo``, or
``hi / 20`` for a band from 0):

1. **Decimate as far as the band allows**: the largest integer factor ``q`` with
   ``rate / q >= OVERSAMPLING x hi`` (``preprocess.OVERSAMPLING`` = 3: the anti-alias corner at
   >= 1.2 x hi; the margin is stated there). Fewer samples per period means fewer block rows for
   the same lag span, so a smaller Hankel matrix and a cheaper, better-conditioned realisation.
2. **Block rows so the lags span several periods of f_low**: the longest lag ``(2 i - 1) / rate``
   spans at least ``LAG_PERIODS`` periods of ``f_low``; ``i`` is at least what ``max_order``
   needs, at most ``MAX_DEFAULT_BLOCK_ROWS``, and the Hankel matrix at most
   ``MAX_DEFAULT_HANKEL_ROWS`` rows tall (SVD cost). Multi-band identification (``bands.py``)
   keeps every sub-band within ~1.5 octaves, where the caps are not reached for p <~ 30.

A mode whose period the lags span fewer than ``LAG_PERIODS`` times (a frequency below ``f_low``,
or block rows capped by the Hankel size or set by hand) is flagged ``short_lags``: its damping is
then typically biased low (measured: -0.6 pp at 0.75 periods, 3.6 sigma, see docs/identify.md).
"""

from __future__ import annotations

import math

#: the longest lag of the Hankel matrix spans at least this many periods of the lowest
#: frequency of interest. Measured on the BAH wing (bench/bench_identify.py): 0.75 periods (the
#: former default) biased a 3 Hz mode's damping by -0.6 pp at 1000 ft/s; 2-3 periods removed the
#: bias, more block rows only widened the scatter and cost more
LAG_PERIODS = 2.0
#: no more block rows than this by default (a wide band with a low bottom would ask for
#: hundreds: the modes high in it then have lags spanning tens of periods, which only widens
#: their scatter) ...
MAX_DEFAULT_BLOCK_ROWS = 60
#: ... nor a Hankel matrix taller than this (block rows x channels): SVD cost per replicate
MAX_DEFAULT_HANKEL_ROWS = 400


def order_block_rows(max_order: int, n_channels: int, n_references: int) -> int:
    """Fewest block rows that realise ``max_order`` with ``p`` channels and ``r`` references."""
    return max(math.ceil(max_order / n_references), math.ceil(max_order / n_channels) + 1) + 1


def default_block_rows(
    rate_hz: float, f_low_hz: float, max_order: int, n_channels: int, n_references: int
) -> int:
    """Block rows ``i`` with ``(2 i - 1) / rate >= LAG_PERIODS / f_low`` (bounded as above)."""
    rows_band = math.ceil((LAG_PERIODS * rate_hz / f_low_hz + 1) / 2)
    return max(
        order_block_rows(max_order, n_channels, n_references),
        min(rows_band, MAX_DEFAULT_BLOCK_ROWS, MAX_DEFAULT_HANKEL_ROWS // n_channels),
    )


def lag_span_s(block_rows: int, rate_hz: float) -> float:
    """Longest lag of the Hankel matrix [s]: ``(2 i - 1) / rate``."""
    return (2 * block_rows - 1) / rate_hz


def short_lags(frequency_hz: float, span_s: float) -> bool:
    """Whether the lags span fewer than ``LAG_PERIODS`` periods of a mode at ``frequency_hz``."""
    return frequency_hz * span_s < LAG_PERIODS * (1 - 1e-9)
