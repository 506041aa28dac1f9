"""Sub-bands of a frequency range: octave-wide overlapping ones, or one around each predicted mode.

Why sub-bands: the sizing rule (``sizing.py``) decimates to ~3 x the band top and sizes the lags
from the band bottom, so one band spanning many octaves has either too short lags for its low
modes or a huge Hankel matrix. Each sub-band is at most ~2 octaves, is decimated and identified
on its own (``multiband.py``), and the results are merged.

Two plans:

* ``octave_bands(lo, hi)`` (no loci): ``OCTAVE_WIDTH`` (2) octave wide sub-bands whose lower
  edges are evenly spaced in log frequency from ``lo`` to ``hi / 4`` at most ``OCTAVE_STEP`` (1)
  octave apart, so every frequency is inside two sub-bands (except near the ends) and at least
  ``2^(1/2)`` from the edges of the one whose centre is nearest -- its *core*. A range of at most
  ``SINGLE_BAND_OCTAVES`` (2.5) is one band. (Measured: one-octave sub-bands half an octave apart
  gave the same BAH accuracy at twice the cost, and lost a 24 Hz mode from a 6 s record.)

  With the sample rate (``octave_bands(lo, hi, rate_hz)``, as ``plan_bands`` calls it) the
  sub-bands below the top one end where the integer decimation lands exactly: at the tops
  ``rate / (OVERSAMPLING q)``, each the highest such top at least an octave below the previous
  one (or, where that is more than ``MAX_ALIGNED_STEP`` below, the lowest above it). Each
  sub-band is then decimated to exactly ``OVERSAMPLING`` x its top, where evenly spaced
  edges leave some at up to twice that (at 200 Hz the 10.8-43 Hz sub-band stayed at 200 Hz; now
  the 8.3-33 Hz one runs at 100 Hz): the covariances cost ~2x less and the range needs one
  sub-band fewer. The steps are one octave, except the first when the range's top is above
  ``rate / 3`` (the default 0.4 x rate: 1.26 octaves, so the cores there are >= 2^0.37 from the
  edges). Measured on the BAH records of ``bench/bench_identify.py``: the same mode-2 accuracy,
  1.5x less compute per record.
* ``predicted_bands(freqs, lo, hi)`` (loci): predicted frequencies within ``GROUP_RATIO`` of the
  lowest of their group share one sub-band ``[f_first / HALF_WIDTH, f_last x HALF_WIDTH]``; the
  core of a sub-band runs to the geometric midpoints between neighbouring groups. ``HALF_WIDTH``
  (2) leaves room for the prediction's error (the matching admits 15 %) and the mode's own
  bandwidth.

Every sub-band is clipped to ``[lo, hi]``; a mode identified in several sub-bands is kept from the
one whose core holds it (``multiband.merge``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from flutterwatch.identify.preprocess import OVERSAMPLING
from flutterwatch.predictor.errors import ConfigError

#: a range up to this many octaves is identified as one band (a hand-set 8-40 Hz band split in
#: two lost a 2 %-damped 15 Hz mode's threshold alarm in the replay tests)
SINGLE_BAND_OCTAVES = 2.5
#: width of the sub-bands of the octave plan [octaves] ...
OCTAVE_WIDTH = 2.0
#: ... and the largest step between their lower edges [octaves] (evenly spaced plan) ...
OCTAVE_STEP = 1.0
#: ... or, with the tops where the decimation lands, the largest ratio of consecutive tops (the
#: default range's first step, 0.4 x rate down to rate / 6: 2^1.26); a larger one is replaced by
#: a step under an octave
MAX_ALIGNED_STEP = 2.4
#: a sub-band around predicted frequencies reaches this factor below the lowest and above the
#: highest of them (two octaves, as the octave plan; measured on the demo's BAH session, one
#: octave lost the heavily damped modes 3 and 5, zeta 6-10 %, at 3 of 7 test points more)
HALF_WIDTH = 2.0
#: predicted frequencies within this ratio of the lowest of a group share its sub-band
GROUP_RATIO = 2.0**0.5
#: with no band given, the range starts here [Hz] (and ends at ``TOP_FRACTION`` x the rate)
DEFAULT_LOWEST_HZ = 0.5
#: top of the default range as a fraction of the sample rate (as ``preprocess.check_band``)
TOP_FRACTION = 0.4


@dataclass(frozen=True, slots=True)
class SubBand:
    """One sub-band [Hz]: identified over ``(lo_hz, hi_hz)``, owner of the modes in its core.

    Attributes
    ----------
    lo_hz, hi_hz : the band identified (sizing, filters, pole selection)
    core_lo_hz, core_hi_hz : a mode found in ``[core_lo, core_hi)`` belongs to this sub-band
    predicted : predicted frequencies the sub-band was placed around [Hz] (empty: octave plan)
    """

    lo_hz: float
    hi_hz: float
    core_lo_hz: float
    core_hi_hz: float
    predicted: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not (
            0 <= self.lo_hz < self.hi_hz
            and self.lo_hz <= self.core_lo_hz < self.core_hi_hz <= self.hi_hz
        ):
            raise ConfigError(
                f"sub-band needs 0 <= lo <= core_lo < core_hi <= hi, got "
                f"{self.lo_hz}, {self.core_lo_hz}, {self.core_hi_hz}, {self.hi_hz}"
            )

    @property
    def band(self) -> tuple[float, float]:
        return (self.lo_hz, self.hi_hz)

    def in_core(self, f_hz: float) -> bool:
        """Whether a mode at ``f_hz`` belongs to this sub-band: ``core_lo <= f < core_hi``."""
        return self.core_lo_hz <= f_hz < self.core_hi_hz

    def centrality(self, f_hz: float) -> float:
        """Distance of ``f_hz`` from the nearer edge, in octaves (larger: more central)."""
        if f_hz <= 0:
            return -math.inf
        lo = self.lo_hz if self.lo_hz > 0 else self.hi_hz / 2**8
        return min(math.log2(f_hz / lo), math.log2(self.hi_hz / f_hz))


def _check_range(lo: float, hi: float) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ConfigError(f"frequency range must satisfy 0 < lo < hi (finite), got ({lo}, {hi})")


def octave_bands(lo: float, hi: float, rate_hz: float | None = None) -> tuple[SubBand, ...]:
    """Overlapping two-octave sub-bands covering ``[lo, hi]`` (one band if it is narrow);
    with ``rate_hz``, their tops where the decimation lands (module docstring)."""
    _check_range(lo, hi)
    span = math.log2(hi / lo)
    if span <= SINGLE_BAND_OCTAVES:
        return (SubBand(lo, hi, lo, hi),)
    if rate_hz is None:
        n = math.ceil((span - OCTAVE_WIDTH) / OCTAVE_STEP) + 1
        step = (span - OCTAVE_WIDTH) / (n - 1)
        starts = [lo * 2.0 ** (k * step) for k in range(n)]
        edges = [(s, min(hi, s * 2.0**OCTAVE_WIDTH)) for s in starts[:-1]]
        edges.append((starts[-1], hi))  # the last one ends at hi exactly, not a rounding below
    else:
        edges = _decimation_edges(lo, hi, float(rate_hz))
    centres = [math.sqrt(a * b) for a, b in edges]
    bounds = [lo] + [math.sqrt(a * b) for a, b in zip(centres, centres[1:])] + [hi]
    return tuple(SubBand(a, b, bounds[k], bounds[k + 1]) for k, (a, b) in enumerate(edges))


def _decimation_edges(lo: float, hi: float, rate_hz: float) -> list[tuple[float, float]]:
    """``(lo, hi)`` of the sub-bands, ascending: the top one ``[hi / 4, hi]``, then tops at
    ``rate / (OVERSAMPLING q)``, the highest at least ``OCTAVE_STEP`` below the previous top (or,
    if that is more than ``MAX_ALIGNED_STEP`` below, the lowest above it), until a sub-band
    reaches within a quarter octave of ``lo`` (it then starts at ``lo``)."""
    width = 2.0**OCTAVE_WIDTH
    tops = [hi]
    while tops[-1] / width > lo * 2.0**0.25:
        q = math.ceil(2.0**OCTAVE_STEP * rate_hz / (OVERSAMPLING * tops[-1]) * (1 - 1e-12))
        # (a step of exactly MAX_ALIGNED_STEP, the default range's first, may round above it)
        if q > 1 and tops[-1] * OVERSAMPLING * q / rate_hz > MAX_ALIGNED_STEP * (1 + 1e-9):
            q -= 1  # the next top down is too far: the one above it (a step under an octave)
        tops.append(rate_hz / (OVERSAMPLING * q))
    # every top but the last is more than a quarter octave above lo x width (the loop's test)
    return [(lo, tops[-1])] + [(t / width, t) for t in reversed(tops[:-1])]


def predicted_bands(
    freqs_hz: Sequence[float], lo: float, hi: float, others_hz: Sequence[float] = ()
) -> tuple[SubBand, ...]:
    """One sub-band per group of predicted frequencies inside ``[lo, hi]`` (empty if none).

    ``others_hz``: predicted frequencies of modes not followed (``identify.modes``); a core ends
    at the geometric midpoint to the nearest of them too, so a mode of theirs that a followed
    sub-band picks up near its edge lies in no core (``MultiBandSSI`` then drops it).
    """
    _check_range(lo, hi)
    fs = sorted(float(f) for f in freqs_hz if math.isfinite(f) and lo < f < hi)
    if not fs:
        return ()
    groups: list[list[float]] = [[fs[0]]]
    for f in fs[1:]:
        if f / groups[-1][0] < GROUP_RATIO:  # a group spans less than GROUP_RATIO (no chains)
            groups[-1].append(f)
        else:
            groups.append([f])
    cuts = [lo] + [math.sqrt(a[-1] * b[0]) for a, b in zip(groups, groups[1:])] + [hi]
    rest = sorted(float(f) for f in others_hz if math.isfinite(f) and f > 0 and f not in fs)
    out = []
    for k, g in enumerate(groups):
        b_lo, b_hi = max(lo, g[0] / HALF_WIDTH), min(hi, g[-1] * HALF_WIDTH)
        c_lo, c_hi = max(b_lo, cuts[k]), min(b_hi, cuts[k + 1])
        below = [f for f in rest if f < g[0]]
        above = [f for f in rest if f > g[-1]]
        if below:
            c_lo = max(c_lo, math.sqrt(below[-1] * g[0]))
        if above:
            c_hi = min(c_hi, math.sqrt(above[0] * g[-1]))
        out.append(SubBand(b_lo, b_hi, c_lo, c_hi, tuple(g)))
    return tuple(out)


def plan_bands(
    rate_hz: float,
    band: tuple[float, float] | None = None,
    predicted_hz: Sequence[float] | None = None,
    others_hz: Sequence[float] = (),
) -> tuple[SubBand, ...]:
    """The default sub-bands of a record at ``rate_hz``.

    The range is ``band`` or ``(DEFAULT_LOWEST_HZ, TOP_FRACTION x rate)``; a band from 0 starts at
    ``DEFAULT_LOWEST_HZ`` (or hi / 2^SINGLE_BAND_OCTAVES if that is above hi). With predicted
    frequencies inside the range: ``predicted_bands`` (``others_hz``: the predicted modes not
    followed); otherwise ``octave_bands``.
    """
    top = TOP_FRACTION * rate_hz
    lo, hi = (DEFAULT_LOWEST_HZ, top) if band is None else (float(band[0]), float(band[1]))
    if hi > top * (1 + 1e-12):
        raise ConfigError(f"band top {hi} Hz must be <= {TOP_FRACTION} x rate = {top} Hz")
    if lo <= 0:
        lo = min(DEFAULT_LOWEST_HZ, hi / 2.0**SINGLE_BAND_OCTAVES)
    if predicted_hz is not None:
        sub = predicted_bands(predicted_hz, lo, hi, others_hz)
        if sub:
            return sub
    return octave_bands(lo, hi, rate_hz)
