"""Exciter-aware identification of a test point (issue 19): input-output fit and free decays.

When the accelerometer blocks carry exciter input channels (``wire.AccelBlock.inputs``), a test
point's samples and inputs are kept (:class:`ExcitedTestPoint`, at most ``MAX_RECORD_S`` of data)
and, at its end, identified twice more beside the output-only SSI-COV of ``identify_step.py``:

* **input-output** (``identify/io_lscf.py``, method ``"io-lscf"``) over the same
  sub-bands as SSI, when the input explains the response: the mean ordinary coherence between
  the strongest input and the outputs over the band must reach ``MIN_COHERENCE`` (Welch, segments
  of ``COHERENCE_SEGMENT_S``); a sweep drowned in turbulence gives the note
  ``io_low_coherence:<value>`` instead of a fit dominated by the unmeasured input;
* **free decays** (``identify/era.py``, method ``"era"``): every end of input activity
  (the end of a sweep or dwell, a stick rap) followed by at least ``MIN_DECAY_S`` of quiet input
  starts a decay, which runs until the input starts again, the test point ends, or
  ``MAX_DECAY_S``; a decay whose response does not fall by ``MIN_DECAY_RATIO`` (turbulence
  dominates) is left out. All decays of the test point are identified together, side by side
  (one Hankel matrix; three or more give jackknife standard deviations), per sub-band after a
  zero-phase decimation of the whole record.

:func:`cross_check` compares the methods' estimates of one predicted mode and flags both
(``methods_disagree``) when they differ by more than ``DISAGREE_SIGMAS`` combined standard
deviations; :func:`preferred` picks, per predicted mode, the estimate the alarms use (the
smallest finite damping standard deviation). Which samples are used depends on the data times
only, as for SSI, so a replay gives the live results.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from flutterwatch.identify.bands import SubBand
from flutterwatch.identify.era import era
from flutterwatch.identify.io_lscf import identify_io
from flutterwatch.identify.multiband import merge
from flutterwatch.identify.result import Identification
from flutterwatch.service import wire
from flutterwatch.service.config import IdentifyConfig
from flutterwatch.service.errors import FlutterWatchError
from flutterwatch.service.steps.identify_step import IdentResult, SampleBuffer, sub_bands
from flutterwatch.service.steps.match import MatchedMode

#: a test point keeps at most this much data for the input-output and decay identifications [s]
MAX_RECORD_S = 1200.0
#: the input-output fit needs at least this mean coherence between input and outputs in a band
MIN_COHERENCE = 0.5
#: Welch segment of the coherence check [s]
COHERENCE_SEGMENT_S = 4.0
#: the input is active where it exceeds this fraction of its largest magnitude
ACTIVE_FRACTION = 1e-3
#: a decay needs this much quiet input after the activity ends [s] ...
MIN_DECAY_S = 2.0
#: ... and is cut at this length [s]
MAX_DECAY_S = 20.0
#: the response RMS over the decay's first fifth must exceed its last fifth's by this factor
MIN_DECAY_RATIO = 2.0
#: the ERA records are decimated to about this many times the sub-band top
ERA_RATE_FACTOR = 3.0
#: decimated samples skipped at a decay's start: the half-length of scipy's zero-phase FIR
#: decimation filter (order 20 q), over which the excitation's end is smeared into the decay
DECIMATION_SKIP = 10
#: estimates of one mode by two methods disagree beyond this many combined sigmas
DISAGREE_SIGMAS = 3.0


class InputBuffer(SampleBuffer):
    """The latest blocks' exciter inputs, aligned with :class:`SampleBuffer`'s samples."""

    def append(self, block: wire.AccelBlock) -> None:  # type: ignore[override]
        if not block.has_inputs or block.inputs is None:
            self.reset()  # a block without inputs: no input record spans it
            return
        if self.channels and self.channels != block.input_channels:
            self.reset()
        SampleBuffer.append(self, _View(block))  # type: ignore[arg-type]


class _View:
    """The input half of a block, in the shape :meth:`SampleBuffer.append` reads."""

    __slots__ = ("t0_ns", "end_ns", "times_ns", "samples", "fs_hz", "channels")

    def __init__(self, block: wire.AccelBlock) -> None:
        self.t0_ns, self.end_ns, self.times_ns = block.t0_ns, block.end_ns, block.times_ns
        self.samples, self.fs_hz, self.channels = block.inputs, block.fs_hz, block.input_channels


class ExcitedTestPoint:
    """A test point's samples and exciter inputs, kept for the exciter-aware identifications.

    Parameters
    ----------
    start_ns : first sample time of the test point [ns]
    config, loci, eas_m_s : as :class:`~flutterwatch.service.steps.identify_step.TestPointAccumulator`
    """

    def __init__(
        self,
        start_ns: int,
        config: IdentifyConfig,
        loci: object | None = None,
        eas_m_s: float | None = None,
    ) -> None:
        self.start_ns = int(start_ns)
        self.end_ns: int | None = None
        self.config, self.loci, self.eas_m_s = config, loci, eas_m_s
        self._t: list[NDArray[np.int64]] = []
        self._y: list[NDArray[np.float32]] = []
        self._u: list[NDArray[np.float32]] = []
        self._fed_until: int | None = None
        self._n = 0
        self.fs_hz = 0.0
        self.channels: tuple[str, ...] = ()
        self.input_channels: tuple[str, ...] = ()
        self.flags: list[str] = []

    def close(self, end_ns: int) -> None:
        self.end_ns = int(end_ns)

    def feed(
        self,
        times: NDArray[np.int64],
        samples: NDArray[np.float32],
        inputs: tuple[NDArray[np.int64], NDArray[np.float32]] | None,
        fs_hz: float,
        channels: tuple[str, ...],
        input_channels: tuple[str, ...],
    ) -> None:
        """Keep the samples (and the inputs at the same times) not kept before."""
        sel = times >= self.start_ns
        if self.end_ns is not None:
            sel &= times <= self.end_ns
        if self._fed_until is not None:
            sel &= times > self._fed_until
        if not sel.any():
            return
        t = times[sel]
        if not input_channels and not self.input_channels:
            return  # no exciter input (yet): nothing to keep
        if inputs is None or not input_channels:
            u = None
        else:
            ti, ui = inputs
            pos = np.searchsorted(ti, t)
            ok = (pos < len(ti)) & (ti[np.minimum(pos, len(ti) - 1)] == t)
            u = ui[pos] if ok.all() else None
        if u is None:
            if self._u and "inputs_partial" not in self.flags:
                self.flags.append("inputs_partial")
            u = (
                np.zeros((len(t), len(self.input_channels)), np.float32)
                if self.input_channels
                else None
            )
        if not self.channels:
            self.fs_hz, self.channels, self.input_channels = (
                fs_hz,
                tuple(channels),
                tuple(input_channels) if u is not None else (),
            )
        elif (fs_hz, tuple(channels)) != (self.fs_hz, self.channels):
            return  # the SSI accumulator flags the change; nothing more is kept here
        self._fed_until = int(t[-1])
        if self._n + len(t) > MAX_RECORD_S * fs_hz:
            if "record_truncated" not in self.flags:
                self.flags.append("record_truncated")
            return
        self._t.append(t)
        self._y.append(samples[sel])
        if self.input_channels and u is not None and u.shape[1] == len(self.input_channels):
            self._u.append(u)
        self._n += len(t)

    def results(self) -> tuple[IdentResult, ...]:
        """The input-output and free-decay identifications (none without inputs)."""
        if not self._y or not self._u or len(self._u) != len(self._y):
            return ()
        t = np.concatenate(self._t)
        y = np.concatenate(self._y).astype(np.float64)
        u = np.concatenate(self._u).astype(np.float64)
        live = np.flatnonzero(y.max(axis=0) != y.min(axis=0))
        if len(live) == 0 or not np.any(u != 0):
            return ()
        y = y[:, live]
        names = tuple(self.channels[k] for k in live)
        start, end = int(t[0]), int(t[-1]) + round(1e9 / self.fs_hz)
        try:
            bands = sub_bands(self.config, self.loci, self.fs_hz, self.eas_m_s)
        except FlutterWatchError as exc:
            return (
                IdentResult((), names, start, end, len(t), None, ("not_identified",), str(exc)),
            )
        out = [self._io(y, u, names, bands, start, end)]
        decays = decay_starts(u, self.fs_hz)
        if decays:
            out.append(self._era(y, decays, names, bands, start, end))
        return tuple(out)

    def _io(
        self,
        y: NDArray,
        u: NDArray,
        names: tuple[str, ...],
        bands: tuple[SubBand, ...],
        start: int,
        end: int,
    ) -> IdentResult:
        flags = list(self.flags)
        usable = []
        for b in bands:
            coh = band_coherence(y, u, self.fs_hz, b)
            if coh >= MIN_COHERENCE:
                usable.append(b)
            else:
                flags.append(f"io_low_coherence:{coh:.2f}")
        if not usable:
            return IdentResult(
                (),
                names,
                start,
                end,
                len(y),
                None,
                tuple(flags),
                "input-output: the input does not explain the response",
            )
        try:
            ident = identify_io(
                y, u, self.fs_hz, usable, channels=names, max_order=min(self.config.max_order, 24)
            )
        except FlutterWatchError as exc:
            return IdentResult(
                (),
                names,
                start,
                end,
                len(y),
                None,
                (*flags, "not_identified"),
                f"input-output: {exc}",
            )
        return IdentResult(ident.modes, names, start, end, len(y), ident, (*flags, *ident.quality))

    def _era(
        self,
        y: NDArray,
        decays: list[tuple[int, int]],
        names: tuple[str, ...],
        bands: tuple[SubBand, ...],
        start: int,
        end: int,
    ) -> IdentResult:
        flags = list(self.flags)
        ident, err = identify_decays(y, decays, self.fs_hz, bands, names)
        if ident is None:
            return IdentResult((), names, start, end, len(y), None, (*flags, "no_decay"), "")
        return IdentResult(
            ident.modes,
            names,
            start,
            end,
            len(y),
            ident,
            (*flags, f"decays:{len(decays)}") + (("era_partial",) if err else ()),
        )


def identify_decays(
    y: NDArray,
    decays: list[tuple[int, int]],
    fs_hz: float,
    bands: tuple[SubBand, ...],
    names: tuple[str, ...],
) -> tuple[Identification | None, str]:
    """ERA of a record's free decays side by side, per sub-band, merged (module doc).

    ``y`` (n, p) the whole record, ``decays`` (first, end) sample indices (:func:`decay_starts`).
    Per sub-band the record is decimated (zero-phase FIR) to ``ERA_RATE_FACTOR`` x its top, each
    decay cut (its first ``DECIMATION_SKIP`` samples left out) and kept if its response falls by
    ``MIN_DECAY_RATIO``. A mode's standard deviations combine the jackknife over the decays with
    the scatter of the mode over the model orders that formed it (with nearly noise-free decays
    the jackknife alone ignores the model's own error). Returns (None, reason) when no sub-band
    has a decay.
    """
    from scipy.signal import decimate

    done = []
    err = ""
    for b in bands:
        q = max(1, int(fs_hz // (ERA_RATE_FACTOR * b.hi_hz)))
        yd = decimate(y, q, ftype="fir", axis=0, zero_phase=True) if q > 1 else y
        rate = fs_hz / q
        recs = []
        for i0, i1 in decays:
            r = yd[math.ceil(i0 / q) + DECIMATION_SKIP : i1 // q]
            n5 = max(1, len(r) // 5)
            if len(r) < 10 or np.sqrt(np.mean(r[:n5] ** 2)) < MIN_DECAY_RATIO * np.sqrt(
                np.mean(r[-n5:] ** 2)
            ):
                continue  # no visible decay in this band: turbulence dominates
            recs.append(r)
        if not recs:
            continue
        try:
            ident = era(recs, rate, channels=names, band=b.band)
        except FlutterWatchError as exc:
            err = str(exc)
            continue
        done.append((b, _with_order_scatter(ident)))
    if not done:
        return None, err or "no decay"
    modes, _ = merge(done, plan=bands)
    first = done[0][1]
    return replace(first, modes=modes), err


def _with_order_scatter(ident: Identification) -> Identification:
    rows = {r.order: r for r in ident.diagram.rows}
    out = []
    for k, m in enumerate(ident.modes):
        f, z = [], []
        for r in rows.values():
            sel = np.flatnonzero(r.mode == k)
            f += list(r.frequency_hz[sel])
            z += list(r.damping_ratio[sel])
        if len(f) > 1:
            m = replace(
                m,
                frequency_hz_std=float(np.hypot(m.frequency_hz_std, np.std(f))),
                damping_ratio_std=float(np.hypot(m.damping_ratio_std, np.std(z))),
            )
        out.append(m)
    return replace(ident, modes=tuple(out))


def decay_starts(u: NDArray, fs_hz: float) -> list[tuple[int, int]]:
    """Free decays of a record: (first, end) sample indices after each end of input activity.

    The input is active where ``|u|`` (largest over the channels) exceeds ``ACTIVE_FRACTION`` of
    its maximum; a decay starts after the last active sample of an activity and needs
    ``MIN_DECAY_S`` of quiet input; it ends where the input is active again, at the record's
    end, or after ``MAX_DECAY_S``.
    """
    mag = np.max(np.abs(u), axis=1)
    top = float(mag.max()) if len(mag) else 0.0
    if top <= 0:
        return []
    active = np.flatnonzero(mag > ACTIVE_FRACTION * top)
    if not len(active):
        return []
    # activity ends: an active sample followed by a gap of quiet input of MIN_DECAY_S at least
    gaps = np.diff(np.append(active, len(mag) + round(MIN_DECAY_S * fs_hz)))
    min_quiet = round(MIN_DECAY_S * fs_hz)
    out = []
    for k in np.flatnonzero(gaps > min_quiet):
        i0 = int(active[k]) + 1
        nxt = int(active[k + 1]) if k + 1 < len(active) else len(mag)
        i1 = min(nxt, len(mag), i0 + round(MAX_DECAY_S * fs_hz))
        if i1 - i0 >= min_quiet:
            out.append((i0, i1))
    return out


def band_coherence(y: NDArray, u: NDArray, fs_hz: float, band: SubBand) -> float:
    """Mean ordinary coherence of the strongest input with the outputs over a band [-]."""
    from scipy.signal import coherence

    k = int(np.argmax(np.sum(u**2, axis=0)))
    nper = min(len(y), max(16, round(COHERENCE_SEGMENT_S * fs_hz)))
    f, c = coherence(u[:, k : k + 1], y, fs=fs_hz, nperseg=nper, axis=0)
    sel = (f >= band.lo_hz) & (f <= band.hi_hz)
    if not sel.any():
        return 0.0
    val = float(np.mean(c[sel]))
    return val if math.isfinite(val) else 0.0


def cross_check(modes: tuple[MatchedMode, ...]) -> tuple[MatchedMode, ...]:
    """Flag ``methods_disagree`` on estimates of one predicted mode by different methods that
    differ by more than ``DISAGREE_SIGMAS`` combined standard deviations (frequency or damping).
    """
    flagged: set[int] = set()
    for i, a in enumerate(modes):
        for j in range(i + 1, len(modes)):
            b = modes[j]
            ea, eb = a.estimate, b.estimate
            if (
                ea.predicted_mode is None
                or ea.predicted_mode != eb.predicted_mode
                or ea.method == eb.method
            ):
                continue
            for x, sx, y_, sy in (
                (ea.damping_ratio, ea.damping_ratio_std, eb.damping_ratio, eb.damping_ratio_std),
                (ea.frequency_hz, ea.frequency_hz_std, eb.frequency_hz, eb.frequency_hz_std),
            ):
                s = math.hypot(sx, sy)
                if math.isfinite(s) and s > 0 and abs(x - y_) > DISAGREE_SIGMAS * s:
                    flagged |= {i, j}
    return tuple(
        replace(m, estimate=replace(m.estimate, quality=(*m.estimate.quality, "methods_disagree")))
        if k in flagged
        else m
        for k, m in enumerate(modes)
    )


def preferred(modes: tuple[MatchedMode, ...]) -> tuple[MatchedMode, ...]:
    """The estimates the alarms use: per predicted mode the one with the smallest finite damping
    standard deviation (an estimate with none only when no other has one), except where the
    methods disagree (``methods_disagree``, :func:`cross_check`): then the input-output estimate,
    whose input is measured, over the output-only one, which assumes the white excitation that
    a sweep or a dwell is not (measured on the BAH wing's 600 ft/s dwell under turbulence: the
    output-only damping 2.7 pp off with a sigma of 0.27 pp, the input-output one 0.1 pp off);
    unmatched output-only estimates as before."""
    best: dict[int, MatchedMode] = {}
    rest = []
    for m in modes:
        k = m.estimate.predicted_mode
        if k is None:
            if m.estimate.method == "ssi-cov":
                rest.append(m)
            continue
        old = best.get(k)
        if old is None or _rank(m) < _rank(old):
            best[k] = m
    chosen = [*best.values(), *rest]
    return tuple(m for m in modes if any(m is c for c in chosen))


def _rank(m: MatchedMode) -> tuple[int, float]:
    """Sort key of :func:`preferred`: a disagreeing input-output estimate first, then the
    smaller finite damping sigma."""
    e = m.estimate
    s = e.damping_ratio_std
    first = 0 if e.method == "io-lscf" and "methods_disagree" in e.quality else 1
    return first, (s if math.isfinite(s) and s > 0 else math.inf)


class Excitation:
    """The pipeline's exciter-aware part: the input buffer and one :class:`ExcitedTestPoint` per
    open test point, keyed by its SSI accumulator (``Pipeline`` calls these beside its own).

    Inputs acting on a control point the loci do not know are refused (not kept; the test
    point's estimate is flagged ``input_point_unknown:<point>``).
    """

    def __init__(self, keep_s: float, loci: object | None = None) -> None:
        self.buffer = InputBuffer(keep_s)
        known = getattr(loci, "labels", None)
        self._known = set(known) if known else None
        self._points: dict[int, ExcitedTestPoint] = {}
        self.unknown: set[str] = set()

    def append(self, block: wire.AccelBlock) -> None:
        if block.has_inputs and self._known is not None:
            bad = sorted(set(block.input_points) - self._known)
            if bad:
                self.unknown.update(bad)
                block = replace(
                    block,
                    input_channels=(),
                    input_units=(),
                    input_points=(),
                    input_kinds=(),
                    inputs=None,
                )
        self.buffer.append(block)

    def reset(self) -> None:
        self.buffer.reset()

    def start(
        self,
        acc: object,
        start_ns: int,
        config: IdentifyConfig,
        loci: object | None,
        eas_m_s: float | None,
    ) -> None:
        self._points[id(acc)] = ExcitedTestPoint(start_ns, config, loci, eas_m_s)

    def feed(
        self,
        acc: object,
        times: NDArray[np.int64],
        samples: NDArray[np.float32],
        fs_hz: float,
        channels: tuple[str, ...],
    ) -> None:
        p = self._points.get(id(acc))
        if p is None:
            return
        if getattr(acc, "end_ns", None) is not None:
            p.close(acc.end_ns)  # type: ignore[attr-defined]
        inputs = None
        if self.buffer.channels and len(times):
            ti, ui, _ = self.buffer.slice(int(times[0]), int(times[-1]), inclusive=True)
            inputs = (ti, ui)
        p.feed(times, samples, inputs, fs_hz, channels, self.buffer.channels)

    def finish(self, acc: object) -> tuple[tuple[IdentResult, ...], tuple[str, ...]]:
        """The exciter-aware results of a test point, and its input flags."""
        p = self._points.pop(id(acc), None)
        flags = tuple(f"input_point_unknown:{q}" for q in sorted(self.unknown))
        if p is None:
            return (), flags
        return p.results(), flags
