"""The identification step: samples of a test point or a sliding window -> identified modes.

Two ways in, both through the streaming SSI-COV estimator of :mod:`flutterwatch.identify.ssi`:

* a **test point** is identified from every sample in ``[start_ns, end_ns]``, fed as it arrives
  (:class:`TestPointAccumulator`; memory bounded by the estimator's covariance sums, not by the
  test point's length), and estimated once the data reach ``end_ns``;
* a **sliding window** ``[start_ns, end_ns)`` is cut from :class:`SampleBuffer`, a bounded ring of
  the latest blocks, and identified in one shot (:func:`identify_window`).

Which samples are used depends on the data times only (never on arrival order or on a clock), so a
replay identifies exactly what the live run did. Channels that are constant over the data (sensor
dropouts) are left out and named in the quality flags (``dropout:<channel>``); a hole in the data
is flagged ``data_gap``. A failed identification (record too short, no dynamic content) is a
result with no modes and the flag ``not_identified``, never an exception out of the step.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from flutterwatch.identify.bands import SubBand, plan_bands
from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.identify.matching import predictions_at
from flutterwatch.identify.multiband import MultiBandSSI
from flutterwatch.identify.result import Identification
from flutterwatch.service import wire
from flutterwatch.service.config import IdentifyConfig
from flutterwatch.service.errors import ConfigError, FlutterWatchError, ModelError

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile

#: test-point samples are handed to the estimator in chunks of about this much data [s]
FEED_CHUNK_S = 1.0
#: a test point's estimator starts once this many samples tell which channels are alive
MIN_START_SAMPLES = 32


@dataclass(frozen=True, slots=True)
class IdentResult:
    """The outcome of one identification.

    Attributes
    ----------
    modes : identified modes (unmatched), sorted by frequency
    channels : the channels used (dropped-out channels excluded)
    start_ns, end_ns : span of the samples used [ns]
    n_samples : samples used (input rate)
    identification : the estimator's full result (stabilisation diagram ...), None on failure
    quality : flags of the record: ``dropout:<ch>``, ``data_gap``, ``channels_changed``,
        ``not_identified``, and the estimator's own
    error : why the identification failed, "" when it did not
    """

    modes: tuple[ModalEstimate, ...]
    channels: tuple[str, ...]
    start_ns: int
    end_ns: int
    n_samples: int
    identification: Identification | None
    quality: tuple[str, ...] = ()
    error: str = ""


@dataclass(frozen=True, slots=True)
class Spectrum:
    """Welch power spectral density of a window, one column per channel.

    Attributes
    ----------
    time_ns : end of the window [ns]
    frequency_hz : shape (n_freq,) [Hz]
    psd : shape (n_freq, n_channels) [unit^2/Hz]
    channels : column names
    """

    time_ns: int
    frequency_hz: NDArray[np.float64]
    psd: NDArray[np.float64]
    channels: tuple[str, ...]


def default_band(loci: LociFile | None, fs_hz: float) -> tuple[float, float]:
    """The band of interest from the loci's predicted frequencies, capped at 0.4 fs [Hz]."""
    top = 0.4 * fs_hz
    if loci is None:
        return (0.0, top)
    freqs = np.concatenate([np.asarray(m.frequency_rad_s, float) for m in loci.modes])  # type: ignore[attr-defined]
    freqs = freqs[np.isfinite(freqs) & (freqs > 0)] / (2 * math.pi)
    if freqs.size == 0:
        return (0.0, top)
    hi = min(1.3 * float(freqs.max()), top)
    lo = min(0.7 * float(freqs.min()), 0.5 * hi)
    return (lo, hi)


def _band(config: IdentifyConfig, loci: LociFile | None, fs_hz: float) -> tuple[float, float]:
    """The configured band (checked against the rate), else the loci's span (for display)."""
    band = config.band if config.band is not None else default_band(loci, fs_hz)
    if band[1] > 0.4 * fs_hz:
        raise ConfigError(
            f"identify.band top {band[1]} Hz is above 0.4 x the sample rate {fs_hz} Hz of the data"
        )
    return band


def sub_bands(
    config: IdentifyConfig, loci: LociFile | None, fs_hz: float, eas_m_s: float | None
) -> tuple[SubBand, ...]:
    """The sub-bands to identify at ``eas_m_s`` [m/s] (see ``IdentifyConfig.band``): a
    configured band is the hand-set one, no band follows the loci.

    Loci speeds are taken as EAS (``loci.speed_m_s`` converts them, as the match step does).
    """
    if config.band is not None:
        _band(config, loci, fs_hz)
    predicted, others = None, []
    if (
        config.band is None
        and loci is not None
        and config.follow_loci
        and eas_m_s is not None
        and math.isfinite(eas_m_s)
    ):
        try:
            speed = eas_m_s / float(loci.speed_m_s)  # type: ignore[attr-defined]
            at = predictions_at(loci, speed)
            predicted = [
                p.frequency_hz for p in at if config.modes is None or p.mode in config.modes
            ]
            others = [
                p.frequency_hz
                for p in at
                if config.modes is not None and p.mode not in config.modes
            ]
        except ModelError:
            predicted = None  # outside the loci's speeds: the octave plan
    return plan_bands(fs_hz, config.band, predicted, others)


# --------------------------------------------------------------------------- sample buffer
@dataclass(frozen=True, slots=True)
class _Stored:
    t0_ns: int
    end_ns: int
    times: NDArray[np.int64]
    samples: NDArray[np.float32]


class SampleBuffer:
    """The latest ``keep_s`` seconds (data time) of accelerometer blocks of one run and channel set.

    Parameters
    ----------
    keep_s : data time kept behind the newest sample [s]
    """

    def __init__(self, keep_s: float) -> None:
        if not (math.isfinite(keep_s) and keep_s > 0):
            raise ConfigError(f"buffer length must be > 0 s, got {keep_s!r}")
        self._keep_ns = round(keep_s * 1e9)
        self._blocks: deque[_Stored] = deque()
        self.fs_hz: float | None = None
        self.channels: tuple[str, ...] = ()
        self._ordered = True  # every block starts and ends at or after the one before it

    def reset(self) -> None:
        self._blocks.clear()
        self.fs_hz = None
        self.channels = ()
        self._ordered = True

    @property
    def end_ns(self) -> int | None:
        return self._blocks[-1].end_ns if self._blocks else None

    def append(self, block: wire.AccelBlock) -> None:
        self.fs_hz, self.channels = block.fs_hz, block.channels
        if self._blocks and (
            block.t0_ns < self._blocks[-1].t0_ns or block.end_ns < self._blocks[-1].end_ns
        ):
            self._ordered = False
        self._blocks.append(_Stored(block.t0_ns, block.end_ns, block.times_ns(), block.samples))
        horizon = block.end_ns - self._keep_ns
        while self._blocks and self._blocks[0].end_ns <= horizon:
            self._blocks.popleft()

    def slice(
        self, start_ns: int, end_ns: int, *, inclusive: bool = False
    ) -> tuple[NDArray[np.int64], NDArray[np.float32], bool]:
        """Sample times and samples in ``[start_ns, end_ns)`` (``]`` with ``inclusive``).

        Returns (times, samples of shape (n, n_channels), whether there is a hole inside).
        """
        times, parts, gap, prev_end = [], [], False, None
        half = 0.5e9 / self.fs_hz if self.fs_hz else 0.0
        for b in self._candidates(start_ns):
            if b.end_ns <= start_ns or b.t0_ns > end_ns:
                continue
            hi = b.times <= end_ns if inclusive else b.times < end_ns
            sel = (b.times >= start_ns) & hi
            if not sel.any():
                continue
            if prev_end is not None and abs(b.t0_ns - prev_end) > half:
                gap = True
            prev_end = b.end_ns
            times.append(b.times[sel])
            parts.append(b.samples[sel])
        if not parts:
            return np.zeros(0, np.int64), np.zeros((0, len(self.channels)), np.float32), False
        return np.concatenate(times), np.concatenate(parts), gap

    def _candidates(self, start_ns: int) -> Sequence[_Stored] | deque[_Stored]:
        """The blocks that may end after ``start_ns``, oldest first: with the blocks in time
        order, only the newest ones, found from the end (the test points' feeds ask for the last
        few blocks of a buffer of hundreds: scanning all of them was 5 % of a replay)."""
        if not self._ordered:
            return self._blocks
        newest: list[_Stored] = []
        for b in reversed(self._blocks):
            if b.end_ns <= start_ns:
                break
            newest.append(b)
        newest.reverse()
        return newest


def references(n_channels: int, max_references: int | None) -> tuple[int, ...] | None:
    """Evenly spread reference indices, or None (all) when there are few enough channels."""
    if max_references is None or n_channels <= max_references:
        return None
    return (
        tuple(
            sorted(
                {round(k * (n_channels - 1) / (max_references - 1)) for k in range(max_references)}
            )
        )
        if max_references > 1
        else (0,)
    )


def _live_columns(
    samples: NDArray[np.float32], channels: Sequence[str]
) -> tuple[NDArray[np.int64], tuple[str, ...]]:
    if len(samples) == 0:
        return np.arange(len(channels)), ()
    const = samples.max(axis=0) == samples.min(axis=0)
    return np.flatnonzero(~const), tuple(c for c, k in zip(channels, const) if k)


# --------------------------------------------------------------------------- windows
def identify_window(
    times: NDArray[np.int64],
    samples: NDArray[np.float32],
    fs_hz: float,
    channels: tuple[str, ...],
    config: IdentifyConfig,
    loci: LociFile | None = None,
    *,
    gap: bool = False,
    eas_m_s: float | None = None,
) -> IdentResult:
    """One-shot identification of a window's samples, shape (n, n_channels), at ``eas_m_s``."""
    start = int(times[0]) if len(times) else 0
    end = int(times[-1]) + round(1e9 / fs_hz) if len(times) else 1
    live, dead = _live_columns(samples, channels)
    quality = tuple(f"dropout:{c}" for c in dead) + (("data_gap",) if gap else ())
    used = tuple(channels[k] for k in live)
    if len(times) == 0 or len(live) == 0:
        return IdentResult(
            (),
            used,
            start,
            end,
            len(times),
            None,
            (*quality, "not_identified"),
            "no live channels" if len(times) else "no data",
        )
    duration = len(times) / fs_hz
    try:
        est = MultiBandSSI(
            fs_hz,
            sub_bands(config, loci, fs_hz, eas_m_s),
            channels=used,
            references=references(len(used), config.max_references),
            max_order=config.max_order,
            n_blocks=config.window_blocks,
            block_duration_s=duration / config.window_blocks,
        )
        ident = est.partial_fit(samples[:, live]).estimate()
    except FlutterWatchError as exc:
        return IdentResult(
            (), used, start, end, len(times), None, (*quality, "not_identified"), str(exc)
        )
    return IdentResult(ident.modes, used, start, end, len(times), ident, (*quality, *ident.quality))


def window_spectrum(
    time_ns: int,
    samples: NDArray[np.float32],
    fs_hz: float,
    channels: tuple[str, ...],
    config: IdentifyConfig,
    band: tuple[float, float] | None = None,
) -> Spectrum | None:
    """Welch PSD of a window (for display), up to 1.5 x the band top; None if too short."""
    from scipy.signal import welch

    n = len(samples)
    nper = min(n, max(16, round(config.spectrum_segment_s * fs_hz)))
    if n < 16:
        return None
    f, p = welch(samples.astype(np.float64), fs=fs_hz, nperseg=nper, axis=0)
    if band is not None:
        keep = f <= 1.5 * band[1]
        f, p = f[keep], p[keep]
    return Spectrum(int(time_ns), f, p, tuple(channels))


def window_job(
    loci: LociFile | None,
    times: NDArray[np.int64],
    samples: NDArray[np.float32],
    fs_hz: float,
    channels: tuple[str, ...],
    config: IdentifyConfig,
    gap: bool,
    eas_m_s: float | None,
    want_spectrum: bool,
    end_ns: int,
) -> tuple[IdentResult, Spectrum | None]:
    """A sliding window's identification and (for display) spectrum: pure, so that it can run
    in the window worker (:mod:`flutterwatch.service.steps.window_jobs`; ``loci`` first: it is
    sent to the worker once)."""
    res = identify_window(times, samples, fs_hz, channels, config, loci, gap=gap, eas_m_s=eas_m_s)
    spectrum = None
    if want_spectrum:
        try:
            band = _band(config, loci, fs_hz)
        except ConfigError:
            band = None
        spectrum = window_spectrum(end_ns, samples, fs_hz, channels, config, band)
    return res, spectrum


# --------------------------------------------------------------------------- test points
class TestPointAccumulator:
    """Streaming identification of one test point's samples in ``[start_ns, end_ns]``.

    Feed every block (:meth:`feed`, any order of calls; each sample is used once, by time);
    :meth:`close` sets the end once the segmenter knows it; :meth:`ready` tells when the data have
    passed it; :meth:`result` identifies.

    Parameters
    ----------
    start_ns : first sample time of the test point [ns]
    config, loci : identification options, and the loci for the default sub-bands
    eas_m_s : the test point's equivalent airspeed [m/s], where the sub-bands follow the loci
    """

    __test__ = False

    def __init__(
        self,
        start_ns: int,
        config: IdentifyConfig,
        loci: LociFile | None = None,
        eas_m_s: float | None = None,
    ) -> None:
        self.start_ns = int(start_ns)
        self.eas_m_s = eas_m_s
        self.end_ns: int | None = None
        self.config = config
        self._loci = loci
        self._est: MultiBandSSI | None = None
        self._live: NDArray[np.int64] | None = None
        self.channels: tuple[str, ...] = ()
        self._fs = 0.0
        self._in_channels: tuple[str, ...] = ()
        self._fed_until: int | None = None  # time of the last sample fed [ns]
        self._first: int | None = None
        self._n = 0
        self._flags: list[str] = []
        self._pending: list[NDArray[np.float32]] = []
        self._n_pending = 0
        self._error = ""
        self._min = self._max = None  # per-channel extremes of the samples fed
        self.frozen = False  # channel set or rate changed: nothing more is fed

    @property
    def fed_until(self) -> int | None:
        """Time of the last sample fed [ns], None before the first."""
        return self._fed_until

    def close(self, end_ns: int) -> None:
        self.end_ns = int(end_ns)

    def ready(self, data_end_ns: int | None) -> bool:
        """Whether the data (up to ``data_end_ns``, exclusive) cover the test point's end."""
        return self.end_ns is not None and (
            self.frozen or (data_end_ns is not None and data_end_ns > self.end_ns)
        )

    def freeze(self, flag: str) -> None:
        """Stop feeding (e.g. the channel set changed); the result uses what was fed."""
        if not self.frozen:
            self.frozen = True
            self._flags.append(flag)

    def feed(
        self,
        times: NDArray[np.int64],
        samples: NDArray[np.float32],
        fs_hz: float,
        channels: tuple[str, ...],
        *,
        gap: bool = False,
    ) -> None:
        """Use the samples (times [ns], shape (n, p)) inside the test point not fed before."""
        if self.frozen:
            return
        sel = times >= self.start_ns
        if self.end_ns is not None:
            sel &= times <= self.end_ns
        if self._fed_until is not None:
            sel &= times > self._fed_until
        if not sel.any():
            return
        x, t = samples[sel], times[sel]
        if self._est is None and len(t) < MIN_START_SAMPLES and self.end_ns is None:
            return  # too few to tell dead channels: wait for more (they are offered again)
        if self._est is None:
            live, dead = _live_columns(x, channels)
            self._flags += [f"dropout:{c}" for c in dead]
            if len(live) == 0:
                self.freeze("not_identified")
                self._error = "no live channels"
                return
            self._live, self.channels = live, tuple(channels[k] for k in live)
            try:
                self._est = MultiBandSSI(
                    fs_hz,
                    sub_bands(self.config, self._loci, fs_hz, self.eas_m_s),
                    channels=self.channels,
                    max_order=self.config.max_order,
                    references=references(len(self.channels), self.config.max_references),
                    n_blocks=self.config.n_blocks,
                    block_duration_s=self.config.block_duration_s,
                )
            except FlutterWatchError as exc:
                self._error = str(exc)
                self.freeze("not_identified")
                return
            self._fs, self._in_channels = fs_hz, tuple(channels)
            self._first = int(t[0])
        elif fs_hz != self._fs or tuple(channels) != self._in_channels:
            self.freeze("channels_changed")
            return
        if self._fed_until is not None and (t[0] - self._fed_until) * fs_hz > 1.5e9:
            gap = True  # a hole between this feed and the previous one
        if gap and "data_gap" not in self._flags:
            self._flags.append("data_gap")
        xs = x[:, self._live]
        lo, hi = xs.min(axis=0), xs.max(axis=0)
        self._min = lo if self._min is None else np.minimum(self._min, lo)
        self._max = hi if self._max is None else np.maximum(self._max, hi)
        self._pending.append(xs)
        self._n_pending += len(xs)
        self._fed_until = int(t[-1])
        self._n += len(t)
        if self._n_pending >= FEED_CHUNK_S * self._fs:
            self._flush()

    def _flush(self) -> None:
        # the estimator is fed in chunks of about FEED_CHUNK_S: its result does not depend on the
        # chunking (covariance sums are block-size invariant), its per-call overhead does
        if not self._pending or self._est is None:
            return
        x = np.concatenate(self._pending) if len(self._pending) > 1 else self._pending[0]
        self._pending, self._n_pending = [], 0
        try:
            self._est.partial_fit(x)
        except FlutterWatchError as exc:
            self._error = str(exc)
            self.freeze("not_identified")

    def result(self) -> IdentResult:
        """Identify from everything fed (never raises for bad data)."""
        self._flush()
        start = self._first if self._first is not None else self.start_ns
        end = (
            (self._fed_until + round(1e9 / self._fs))
            if self._fed_until is not None
            else max(start + 1, self.end_ns or start + 1)
        )
        flags = list(self._flags)
        if self._est is None or self._n == 0:
            return IdentResult(
                (),
                self.channels,
                start,
                end,
                self._n,
                None,
                (*flags, "not_identified") if "not_identified" not in flags else tuple(flags),
                self._error or "no data",
            )
        if self._min is not None:
            flags += [
                f"dropout:{c}"
                for c, a, b in zip(self.channels, self._min, self._max)
                if a == b and f"dropout:{c}" not in flags
            ]
        try:
            ident = self._est.estimate()
        except FlutterWatchError as exc:
            return IdentResult(
                (), self.channels, start, end, self._n, None, (*flags, "not_identified"), str(exc)
            )
        return IdentResult(
            ident.modes, self.channels, start, end, self._n, ident, (*flags, *ident.quality)
        )
