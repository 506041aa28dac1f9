"""Test points and sliding windows from the flight-state stream.

A *test point* is a span of steady equivalent airspeed: EAS stays within a tolerance of the span's
mean for at least a minimum dwell time. When the source labels its messages with a
``test_point_id``, the label is trusted instead (configurable, :class:`~flutterwatch.service.config.SegmentConfig`).

:class:`Segmenter` is fed flight states one at a time (and, optionally, the data times of
accelerometer blocks through :meth:`Segmenter.advance`, so a silent flight-state source still ends
the open test point) and returns :class:`TestPointStart` / :class:`TestPointEnd` values.
:class:`WindowSchedule` cuts the data timeline into overlapping windows for continuous monitoring.

Both are pure: no I/O, time only from the data. Gaps, out-of-order and invalid messages, and a
restarted source (a new ``run_id``) are counted and handled, never fatal.

Dynamic pressure is the equivalent-airspeed one, ``q = rho_0 V_eas^2 / 2`` with the ISA sea-level
density ``rho_0`` [1], so it equals ``rho V_tas^2 / 2`` of the flight condition.

[1] ISO 2533:1975, Standard Atmosphere (rho_0 = 1.225 kg/m^3).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

#: ISA sea-level density [kg/m^3], [1]
from flutterwatch.predictor.atmosphere import RHO0_KG_M3  # ISA: the one place
from flutterwatch.service.config import SegmentConfig
from flutterwatch.service.errors import ConfigError

EndReason = Literal["steadiness_lost", "id_changed", "gap", "run_restarted", "finished"]


def dynamic_pressure_pa(airspeed_eas_m_s: float) -> float:
    """``q = rho_0 V_eas^2 / 2`` [Pa] of an equivalent airspeed [m/s]."""
    return 0.5 * RHO0_KG_M3 * airspeed_eas_m_s**2


def eas_from_dynamic_pressure(dynamic_pressure_pa_: float) -> float:
    """Equivalent airspeed [m/s] of a dynamic pressure [Pa] >= 0."""
    if not dynamic_pressure_pa_ >= 0:
        raise ValueError(f"dynamic pressure must be >= 0, got {dynamic_pressure_pa_!r}")
    return math.sqrt(2.0 * dynamic_pressure_pa_ / RHO0_KG_M3)


class FlightStateLike(Protocol):
    """The fields of ``flutterwatch.service.wire.FlightState`` the segmenter reads."""

    @property
    def run_id(self) -> Hashable: ...
    @property
    def seq(self) -> int: ...
    @property
    def time_ns(self) -> int: ...
    @property
    def airspeed_true_m_s(self) -> float: ...
    @property
    def airspeed_eas_m_s(self) -> float: ...
    @property
    def density_kg_m3(self) -> float: ...
    @property
    def mach(self) -> float: ...
    @property
    def altitude_m(self) -> float: ...
    @property
    def test_point_id(self) -> Hashable | None: ...


@dataclass(frozen=True, slots=True)
class TestPointStart:
    """A test point began.

    Attributes
    ----------
    run_id : the source's run
    index : running number of the test point in this segmenter (0, 1, ...)
    test_point_id : the source's label, or None when detected by steadiness
    start_ns : data time of the first sample of the test point [ns]
    detected_ns : data time at which it was recognised [ns] (start_ns + dwell when detected)
    airspeed_eas_m_s : mean EAS so far [m/s]
    """

    __test__ = False  # not a pytest test class despite its name

    run_id: Hashable
    index: int
    test_point_id: Hashable | None
    start_ns: int
    detected_ns: int
    airspeed_eas_m_s: float


@dataclass(frozen=True, slots=True)
class TestPointEnd:
    """A test point ended; means over its raw flight-state samples.

    Attributes
    ----------
    run_id, index, test_point_id, start_ns : as in :class:`TestPointStart`
    end_ns : data time of the last sample of the test point [ns]
    n_samples : flight-state samples in the test point
    airspeed_eas_m_s, airspeed_eas_std_m_s : mean and standard deviation of EAS [m/s]
    airspeed_true_m_s : mean TAS [m/s]
    density_kg_m3 : mean density [kg/m^3]
    mach : mean Mach number [-]
    altitude_m : mean altitude [m]
    dynamic_pressure_pa : ``rho_0 * airspeed_eas_m_s**2 / 2`` [Pa] (of the mean EAS)
    reason : why it ended
    quality : flags: "short_dwell" (shorter than the minimum dwell; possible only with source
        labels), "unsteady" (EAS left the tolerance; only with source labels), "few_samples"
    """

    __test__ = False

    run_id: Hashable
    index: int
    test_point_id: Hashable | None
    start_ns: int
    end_ns: int
    n_samples: int
    airspeed_eas_m_s: float
    airspeed_eas_std_m_s: float
    airspeed_true_m_s: float
    density_kg_m3: float
    mach: float
    altitude_m: float
    dynamic_pressure_pa: float
    reason: EndReason
    quality: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        """``(end_ns - start_ns) / 1e9`` [s]."""
        return (self.end_ns - self.start_ns) * 1e-9


SegmentEvent = TestPointStart | TestPointEnd


@dataclass(frozen=True, slots=True)
class SegmenterCounts:
    """What the segmenter saw: accepted samples and the ones it set aside."""

    accepted: int = 0
    out_of_order: int = 0  # same run, time not after the previous sample's (incl. duplicates)
    invalid: int = 0  # non-finite or negative EAS or time
    gaps: int = 0  # silences longer than max_gap_s
    restarts: int = 0  # changes of run_id


@dataclass(slots=True)
class _Sample:
    t: int
    eas: float
    smooth: float
    tas: float
    rho: float
    mach: float
    alt: float


class _Accumulator:
    """Running sums over the samples of one test point."""

    __slots__ = (
        "hi",
        "lo",
        "n",
        "s_alt",
        "s_eas",
        "s_eas2",
        "s_mach",
        "s_rho",
        "s_tas",
        "t0",
        "t1",
    )

    def __init__(self) -> None:
        self.n = 0
        self.s_eas = self.s_eas2 = self.s_tas = self.s_rho = self.s_mach = self.s_alt = 0.0
        self.t0 = self.t1 = 0
        self.lo, self.hi = math.inf, -math.inf

    def add(self, s: _Sample) -> None:
        if self.n == 0:
            self.t0 = s.t
        self.n += 1
        self.t1 = s.t
        self.s_eas += s.eas
        self.s_eas2 += s.eas * s.eas
        self.s_tas += s.tas
        self.s_rho += s.rho
        self.s_mach += s.mach
        self.s_alt += s.alt
        self.lo, self.hi = min(self.lo, s.eas), max(self.hi, s.eas)

    @property
    def mean_eas(self) -> float:
        return self.s_eas / self.n

    def std_eas(self) -> float:
        if self.n < 2:
            return 0.0
        m = self.mean_eas
        return math.sqrt(max(self.s_eas2 / self.n - m * m, 0.0) * self.n / (self.n - 1))


class Segmenter:
    """Streaming test-point detector (see the module docstring).

    Parameters
    ----------
    config : tolerances, dwell, exit time, smoothing and maximum gap

    Notes
    -----
    Steadiness: with ``v`` the exponentially smoothed EAS (time constant ``smoothing_s``), a test
    point starts when every ``v`` of the last ``min_dwell_s`` lies within ``tol`` of their mean,
    ``tol = max(tolerance_fraction * mean, tolerance_m_s)``; it starts at the oldest of those
    samples. It ends when ``v`` has stayed farther than ``tol`` from the test point's running mean
    EAS for ``exit_time_s``; it ends at the last sample within tolerance, and the samples of the
    excursion are not in its statistics. Smoothing delays both decisions by about
    ``smoothing_s``.
    """

    def __init__(self, config: SegmentConfig | None = None) -> None:
        self.config = config if config is not None else SegmentConfig()
        self._dwell_ns = round(self.config.min_dwell_s * 1e9)
        self._exit_ns = round(self.config.exit_time_s * 1e9)
        self._gap_ns = round(self.config.max_gap_s * 1e9)
        self._counts = SegmenterCounts()
        self._index = 0
        self._run: Hashable | None = None
        self._has_run = False
        self._last_t: int | None = None
        self._smooth: float | None = None
        self._smooth_t = 0
        self._window: deque[_Sample] = deque()
        self._acc: _Accumulator | None = None
        self._label: Hashable | None = None
        self._pending: list[_Sample] = []  # samples of an excursion not yet long enough to end

    # ------------------------------------------------------------------ public
    @property
    def counts(self) -> SegmenterCounts:
        return self._counts

    @property
    def in_test_point(self) -> bool:
        return self._acc is not None

    def update(self, state: FlightStateLike) -> list[SegmentEvent]:
        """Feed one flight state; return the test points it started or ended (in order)."""
        events: list[SegmentEvent] = []
        t = int(state.time_ns)
        eas = float(state.airspeed_eas_m_s)
        if not (math.isfinite(eas) and eas >= 0.0 and t >= 0):
            self._bump(invalid=1)
            return events
        if not self._has_run or state.run_id != self._run:
            if self._has_run:
                self._bump(restarts=1)
                self._end(events, "run_restarted")
            self._run, self._has_run = state.run_id, True
            self._reset_stream()
        elif self._last_t is not None and t <= self._last_t:
            self._bump(out_of_order=1)
            return events
        elif self._last_t is not None and t - self._last_t > self._gap_ns:
            self._bump(gaps=1)
            self._end(events, "gap")
            self._reset_stream()
        self._bump(accepted=1)
        sample = self._sample(state, t, eas)
        tp_id = state.test_point_id
        if tp_id == "":
            tp_id = None
        source = self.config.source
        if source == "steady":
            tp_id = None
        if tp_id is not None or (source == "id" and self._acc is not None):
            self._update_labelled(events, sample, tp_id)
        elif self._acc is not None and self._label is not None:
            # the source stopped labelling: close its test point, then detect by steadiness
            self._end(events, "id_changed")
            self._update_steady(events, sample)
        elif source != "id":
            self._update_steady(events, sample)
        self._last_t = t
        return events

    def advance(self, time_ns: int) -> list[SegmentEvent]:
        """Tell the data time of other data (e.g. accelerometer blocks of the same clock).

        If the flight state has been silent for more than ``max_gap_s`` at that time, the open
        test point ends (reason "gap").
        """
        events: list[SegmentEvent] = []
        if self._last_t is not None and int(time_ns) - self._last_t > self._gap_ns:
            self._bump(gaps=1)
            self._end(events, "gap")
            self._reset_stream()  # the next flight state starts afresh (no second gap count)
        return events

    def finish(self) -> list[SegmentEvent]:
        """End of the stream: close the open test point (reason "finished")."""
        events: list[SegmentEvent] = []
        self._end(events, "finished")
        self._reset_stream()
        return events

    # ------------------------------------------------------------------ internals
    def _bump(self, **kw: int) -> None:
        c = self._counts
        self._counts = SegmenterCounts(
            **{k: getattr(c, k) + kw.get(k, 0) for k in SegmenterCounts.__dataclass_fields__}
        )

    def _reset_stream(self) -> None:
        self._last_t = None
        self._smooth = None
        self._smooth_t = 0
        self._window = deque()
        self._acc = None
        self._label = None
        self._pending = []

    def _sample(self, state: FlightStateLike, t: int, eas: float) -> _Sample:
        tau = self.config.smoothing_s
        if self._smooth is None or tau == 0.0:
            smooth = eas
        else:
            alpha = 1.0 - math.exp(-(t - self._smooth_t) * 1e-9 / tau)
            smooth = self._smooth + alpha * (eas - self._smooth)
        self._smooth, self._smooth_t = smooth, t
        return _Sample(
            t,
            eas,
            smooth,
            float(state.airspeed_true_m_s),
            float(state.density_kg_m3),
            float(state.mach),
            float(state.altitude_m),
        )

    def _start(
        self,
        events: list[SegmentEvent],
        samples: list[_Sample],
        label: Hashable | None,
        detected_ns: int,
    ) -> None:
        acc = _Accumulator()
        for s in samples:
            acc.add(s)
        self._acc, self._label, self._pending = acc, label, []
        events.append(
            TestPointStart(self._run, self._index, label, acc.t0, detected_ns, acc.mean_eas)
        )

    def _end(self, events: list[SegmentEvent], reason: EndReason) -> None:
        acc = self._acc
        if acc is None:
            return
        cfg = self.config
        quality: list[str] = []
        if acc.t1 - acc.t0 < self._dwell_ns:
            quality.append("short_dwell")
        if self._label is not None and (acc.hi - acc.lo) > 2.0 * cfg.tolerance(acc.mean_eas):
            quality.append("unsteady")
        if acc.n < 3:
            quality.append("few_samples")
        mean_eas = acc.mean_eas
        events.append(
            TestPointEnd(
                run_id=self._run,
                index=self._index,
                test_point_id=self._label,
                start_ns=acc.t0,
                end_ns=acc.t1,
                n_samples=acc.n,
                airspeed_eas_m_s=mean_eas,
                airspeed_eas_std_m_s=acc.std_eas(),
                airspeed_true_m_s=acc.s_tas / acc.n,
                density_kg_m3=acc.s_rho / acc.n,
                mach=acc.s_mach / acc.n,
                altitude_m=acc.s_alt / acc.n,
                dynamic_pressure_pa=dynamic_pressure_pa(mean_eas),
                reason=reason,
                quality=tuple(quality),
            )
        )
        self._index += 1
        pending = self._pending
        self._acc, self._label, self._pending = None, None, []
        # the excursion's samples may begin the next steady span
        self._window = deque(pending)

    def _update_labelled(
        self, events: list[SegmentEvent], s: _Sample, label: Hashable | None
    ) -> None:
        if self._acc is not None and self._label == label:
            self._acc.add(s)
            return
        if self._acc is not None:
            self._end(events, "id_changed")
        self._window.clear()
        if label is not None:
            self._start(events, [s], label, s.t)

    def _update_steady(self, events: list[SegmentEvent], s: _Sample) -> None:
        cfg = self.config
        acc = self._acc
        if acc is None:
            w = self._window
            w.append(s)
            # keep the newest samples spanning min_dwell (the oldest at or before t - dwell)
            while len(w) >= 2 and w[1].t <= s.t - self._dwell_ns:
                w.popleft()
            if s.t - w[0].t < self._dwell_ns:
                return
            v = np.fromiter((x.smooth for x in w), float, len(w))
            mean = float(v.mean())
            if float(np.max(np.abs(v - mean))) <= cfg.tolerance(mean):
                samples = list(w)
                w.clear()
                self._start(events, samples, None, s.t)
            return
        ref = acc.mean_eas
        if abs(s.smooth - ref) <= cfg.tolerance(ref):
            for p in self._pending:  # a short excursion: its samples belong to the test point
                acc.add(p)
            self._pending = []
            acc.add(s)
            return
        self._pending.append(s)
        if s.t - self._pending[0].t >= self._exit_ns:
            self._end(events, "steadiness_lost")


# --------------------------------------------------------------------------- sliding windows
@dataclass(frozen=True, slots=True)
class Window:
    """One window of the continuous-monitoring schedule, ``[start_ns, end_ns)`` [ns]."""

    run_id: Hashable
    index: int
    start_ns: int
    end_ns: int


class WindowSchedule:
    """Windows of ``length_s`` every ``hop_s`` over the data timeline.

    Window boundaries are multiples of the hop in absolute data time (so a replay cuts the same
    windows as the live run). A window is emitted once the data time reaches its end, and only if
    the data were contiguous over it: a silence longer than ``max_gap_s`` or a new ``run_id``
    restarts the schedule, and windows that would straddle it are skipped (counted in
    ``skipped``).

    Parameters
    ----------
    length_s, hop_s : window length and hop [s], > 0
    max_gap_s : longest silence still counted as contiguous data [s], > 0
    """

    def __init__(self, length_s: float, hop_s: float, max_gap_s: float = 1.0) -> None:
        for name, v in (("length_s", length_s), ("hop_s", hop_s), ("max_gap_s", max_gap_s)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        self._len = round(length_s * 1e9)
        self._hop = round(hop_s * 1e9)
        self._gap = round(max_gap_s * 1e9)
        if self._len <= 0 or self._hop <= 0:
            raise ConfigError("length_s and hop_s must be at least 1 ns")
        self._run: Hashable | None = None
        self._has_run = False
        self._last: int | None = None
        self._next_end: int | None = None
        self._index = 0
        self.skipped = 0

    @classmethod
    def from_config(cls, config: SegmentConfig) -> WindowSchedule:
        return cls(config.window_length_s, config.window_hop_s, config.max_gap_s)

    def _first_end(self, since: int) -> int:
        first_start = -(-since // self._hop) * self._hop  # ceil to a hop multiple
        return first_start + self._len

    def update(
        self, time_ns: int, run_id: Hashable | None = None, start_ns: int | None = None
    ) -> list[Window]:
        """Data time seen (e.g. the end of an accelerometer block); return the windows completed.

        ``start_ns``: the first sample time of the data ``time_ns`` ends (the block's ``t0``).
        At a (re)start the first window begins at the first hop multiple at or after it, where
        the data begin, not after the block's end: so a replay of a data range, whose first
        block starts before the range, cuts the same windows in the range as the live run did.
        """
        t = int(time_ns)
        if not self._has_run or run_id != self._run or self._last is None:
            restart = True
        elif t <= self._last:
            return []
        else:
            restart = t - self._last > self._gap
        if restart:
            if self._next_end is not None and self._last is not None:
                # windows that had begun but not ended before the break are skipped
                first_open_start = self._next_end - self._len
                if first_open_start <= self._last:
                    self.skipped += (self._last - first_open_start) // self._hop + 1
            self._run, self._has_run = run_id, True
            self._next_end = self._first_end(t if start_ns is None else min(t, int(start_ns)))
        self._last = t
        out: list[Window] = []
        end = self._first_end(t) if self._next_end is None else self._next_end
        while end <= t:
            out.append(Window(self._run, self._index, end - self._len, end))
            self._index += 1
            end += self._hop
        self._next_end = end
        return out
