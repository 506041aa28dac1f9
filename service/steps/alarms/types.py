"""Values the alarm checks consume and produce."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flutterwatch.service.errors import DataError
from flutterwatch.service.wire import LEVEL_RANK as LEVEL_RANK  # re-exported: the one ranking
from flutterwatch.service.wire import RaisedLevel as AlarmLevel

AlarmKind = Literal["threshold", "trend", "flutter_margin", "discrete_margin", "deviation"]
ModeRef = int | tuple[int, int] | None  # a predicted mode, a mode pair (flutter margin), unmatched
AlarmKey = tuple[str, object]  # (kind, mode), or (kind, ("unmatched", frequency [Hz]))


def alarm_key(kind: str, mode: ModeRef, unmatched_hz: float | None = None) -> AlarmKey:
    """The de-duplication key: ``(kind, mode)``; an unmatched mode with a frequency gets its own,
    ``(kind, ("unmatched", unmatched_hz))``, so two unmatched modes do not share one."""
    if mode is None and unmatched_hz is not None:
        return (kind, ("unmatched", float(unmatched_hz)))
    return (kind, mode)


#: a reported damping sigma that is missing, zero or non-finite is replaced by this [-] and the
#: point flagged "sigma_missing" (a zero sigma would otherwise take all the weight of a fit)
SIGMA_FLOOR = 1e-4


@dataclass(frozen=True, slots=True)
class Alarm:
    """One alarm.

    Attributes
    ----------
    level : "caution" or "warning"
    kind : which check raised it
    mode : predicted mode number, mode pair for the flutter margin, or None for an unmatched mode
    airspeed_eas_m_s : EAS of the test point that raised it [m/s]
    time_ns : data time of that test point's end [ns]
    message : one line for a test engineer
    evidence : the numbers behind it (JSON-serialisable: floats, ints, strings, lists, None)
    quality : data-quality flags (e.g. "few_points", "large_sigma", "unmatched_mode")
    unmatched_hz : for an unmatched mode, the frequency that names it [Hz] (its first estimate's,
        kept by the latch while the mode stays within 10 %), else None
    """

    level: AlarmLevel
    kind: AlarmKind
    mode: ModeRef
    airspeed_eas_m_s: float
    time_ns: int
    message: str
    evidence: dict[str, object] = field(default_factory=dict, hash=False)
    quality: tuple[str, ...] = ()
    unmatched_hz: float | None = None

    @property
    def key(self) -> AlarmKey:
        """What de-duplication is keyed on: (kind, mode), an unmatched mode by its frequency."""
        return alarm_key(self.kind, self.mode, self.unmatched_hz)


@dataclass(frozen=True, slots=True)
class Assessment:
    """The outcome of one check that could be evaluated: an alarm or a clear, with its evidence."""

    kind: AlarmKind
    mode: ModeRef
    alarm: Alarm | None
    evidence: dict[str, object] = field(default_factory=dict, hash=False)
    unmatched_hz: float | None = None

    @property
    def key(self) -> AlarmKey:
        return alarm_key(self.kind, self.mode, self.unmatched_hz)


class ConditionLike(Protocol):
    """The flight condition of a test point (``segment.TestPointEnd`` has these) or a window."""

    @property
    def airspeed_eas_m_s(self) -> float: ...
    @property
    def dynamic_pressure_pa(self) -> float: ...
    @property
    def end_ns(self) -> int: ...


@dataclass(frozen=True, slots=True)
class Condition:
    """A minimal :class:`ConditionLike` (e.g. for a sliding window)."""

    airspeed_eas_m_s: float
    dynamic_pressure_pa: float
    end_ns: int


class EstimateLike(Protocol):
    """The fields of ``flutterwatch.identify.estimate.ModalEstimate`` the alarms read."""

    @property
    def frequency_hz(self) -> float: ...
    @property
    def frequency_hz_std(self) -> float: ...
    @property
    def damping_ratio(self) -> float: ...
    @property
    def damping_ratio_std(self) -> float: ...
    @property
    def predicted_mode(self) -> int | None: ...
    @property
    def mac(self) -> float | None: ...
    @property
    def quality(self) -> tuple[str, ...]: ...


@dataclass(frozen=True, slots=True)
class ModePoint:
    """One identified mode at one test point, with the test point's flight condition.

    Attributes
    ----------
    mode : matched predicted mode, or None
    airspeed_eas_m_s [m/s], dynamic_pressure_pa [Pa], time_ns [ns] : the test point's
    frequency_hz, frequency_hz_std : damped frequency and its sigma [Hz]
    damping_ratio, damping_ratio_std : zeta and its sigma [-] (sigma >= SIGMA_FLOOR)
    mac : MAC with the predicted shape, or None
    quality : the estimate's flags, plus "sigma_missing" when its sigma was unusable
    """

    mode: int | None
    airspeed_eas_m_s: float
    dynamic_pressure_pa: float
    time_ns: int
    frequency_hz: float
    frequency_hz_std: float
    damping_ratio: float
    damping_ratio_std: float
    mac: float | None = None
    quality: tuple[str, ...] = ()


TestPointModes = Sequence[ModePoint]  # the modes of one test point


def _usable_sigma(s: float) -> bool:
    return math.isfinite(s) and s > 0


def sigma_missing(p: ModePoint) -> bool:
    """Whether the estimate came without a usable damping sigma (its ``SIGMA_FLOOR`` is a
    placeholder, not a measurement): such a point raises at most a threshold caution and takes
    no part in the fits and sigma tests (``evaluate.evaluate_alarms``)."""
    return "sigma_missing" in p.quality


def mode_points(
    condition: ConditionLike, estimates: Iterable[EstimateLike]
) -> tuple[ModePoint, ...]:
    """The modes of one test point, at most one per predicted mode.

    When several estimates match one predicted mode, the one with the highest MAC is kept (then the
    smallest damping sigma). Unmatched estimates are kept, with ``mode=None``. Estimates with a
    non-finite frequency or damping are dropped.
    """
    best: dict[int, ModePoint] = {}
    unmatched: list[ModePoint] = []
    for e in estimates:
        if not (math.isfinite(e.frequency_hz) and math.isfinite(e.damping_ratio)):
            continue
        flags = tuple(e.quality)
        sz = float(e.damping_ratio_std)
        if not _usable_sigma(sz):
            sz, flags = SIGMA_FLOOR, (*flags, "sigma_missing")
        sz = max(sz, SIGMA_FLOOR)
        sf = float(e.frequency_hz_std) if _usable_sigma(float(e.frequency_hz_std)) else 0.0
        p = ModePoint(
            mode=e.predicted_mode,
            airspeed_eas_m_s=float(condition.airspeed_eas_m_s),
            dynamic_pressure_pa=float(condition.dynamic_pressure_pa),
            time_ns=int(condition.end_ns),
            frequency_hz=float(e.frequency_hz),
            frequency_hz_std=sf,
            damping_ratio=float(e.damping_ratio),
            damping_ratio_std=sz,
            mac=e.mac,
            quality=flags,
        )
        if p.mode is None:
            unmatched.append(p)
            continue
        old = best.get(p.mode)
        if old is None or _better(p, old):
            best[p.mode] = p
    return (*sorted(best.values(), key=lambda m: m.mode or 0), *unmatched)


def _better(a: ModePoint, b: ModePoint) -> bool:
    ma = a.mac if a.mac is not None else -1.0
    mb = b.mac if b.mac is not None else -1.0
    if ma != mb:
        return ma > mb
    return a.damping_ratio_std < b.damping_ratio_std


@dataclass(frozen=True, slots=True)
class PredictedLocus:
    """A predicted mode's frequency and damping vs equivalent airspeed.

    Attributes
    ----------
    mode : the predicted mode number (as in ``ModalEstimate.predicted_mode``)
    airspeed_eas_m_s : shape (n,), strictly increasing [m/s]
    frequency_rad_s : shape (n,), damped frequency [rad/s]
    damping_ratio : shape (n,) [-]
    """

    mode: int
    airspeed_eas_m_s: NDArray[np.float64] = field(repr=False)
    frequency_rad_s: NDArray[np.float64] = field(repr=False)
    damping_ratio: NDArray[np.float64] = field(repr=False)

    @classmethod
    def from_arrays(
        cls,
        mode: int,
        airspeed_eas_m_s: ArrayLike,
        frequency_rad_s: ArrayLike,
        damping_ratio: ArrayLike,
    ) -> PredictedLocus:
        """Validated locus; NaN entries (a lost mode) are dropped."""
        v = np.asarray(airspeed_eas_m_s, dtype=float).ravel()
        w = np.asarray(frequency_rad_s, dtype=float).ravel()
        z = np.asarray(damping_ratio, dtype=float).ravel()
        if not (v.shape == w.shape == z.shape):
            raise DataError(
                f"locus of mode {mode}: speed, frequency and damping must have one "
                f"length, got {v.size}, {w.size}, {z.size}"
            )
        ok = np.isfinite(v) & np.isfinite(w) & np.isfinite(z)
        v, w, z = v[ok], w[ok], z[ok]
        if v.size < 2:
            raise DataError(f"locus of mode {mode}: needs >= 2 finite points, got {v.size}")
        if np.any(np.diff(v) <= 0):
            raise DataError(f"locus of mode {mode}: airspeed_eas_m_s must be strictly increasing")
        return cls(mode, v, w, z)

    def at(self, airspeed_eas_m_s: float) -> tuple[float, float] | None:
        """Interpolated (frequency [rad/s], damping ratio) at an EAS, None outside the locus."""
        v = self.airspeed_eas_m_s
        if not (v[0] <= airspeed_eas_m_s <= v[-1]):
            return None
        return (
            float(np.interp(airspeed_eas_m_s, v, self.frequency_rad_s)),
            float(np.interp(airspeed_eas_m_s, v, self.damping_ratio)),
        )


def check_speed(margin_fraction: float, last_eas_m_s: float, next_eas_m_s: float | None) -> float:
    """The EAS a test point clears [m/s]: ``(1 + margin) x`` the next planned point's EAS (the
    last measured EAS if none is planned, or if it is higher), 14 CFR 25.629's 15 % margin."""
    v_next = last_eas_m_s if next_eas_m_s is None else max(float(next_eas_m_s), last_eas_m_s)
    return (1.0 + margin_fraction) * v_next


def fnum(x: float | None) -> float | None:
    """A JSON-safe float for evidence: None for None, NaN and infinities."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
