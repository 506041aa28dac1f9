"""The pipeline's configuration, one module: typed sections with defaults, one loader, one to-dict.

A file (JSON, or TOML by the ``.toml`` suffix) holds any subset of the sections below; what it omits
keeps its default. Unknown keys, wrong types and out-of-range values raise
:class:`~flutterwatch.service.errors.ConfigError` naming the dotted key (e.g. ``alarms.trend.margin_fraction``).
The format and the source of every default are in ``docs/alarms.md``.

Example (JSON)::

    {"segment": {"tolerance_m_s": 2.0, "min_dwell_s": 15},
     "alarms": {"threshold": {"damping_ratio_min": 0.02},
                "flutter_margin": {"pair": [1, 2]}}}
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from flutterwatch.service.errors import ConfigError
from flutterwatch.service.wire import RaisedLevel as Level

FitKind = Literal["auto", "linear", "quadratic"]
WindowAlarmLevel = Literal["off", "caution", "warning"]  # "off" or a raised level
SegmentSource = Literal["auto", "id", "steady"]


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")


def _range(
    name: str,
    value: float,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Raise ConfigError unless ``lo <(=) value <(=) hi``."""
    _finite(name, value)
    bad_lo = lo is not None and (value <= lo if lo_open else value < lo)
    bad_hi = hi is not None and (value >= hi if hi_open else value > hi)
    if bad_lo or bad_hi:
        left = "" if lo is None else ("(" if lo_open else "[") + f"{lo:g}"
        right = "" if hi is None else f"{hi:g}" + (")" if hi_open else "]")
        if lo is None:
            constraint = f"{'<' if hi_open else '<='} {hi:g}"
        elif hi is None:
            constraint = f"{'>' if lo_open else '>='} {lo:g}"
        else:
            constraint = f"in {left}, {right}"
        raise ConfigError(f"{name} must be {constraint}, got {value!r}")


# --------------------------------------------------------------------------- segmentation
@dataclass(frozen=True, slots=True)
class SegmentConfig:
    """Test-point detection and the sliding-window schedule.

    Attributes
    ----------
    source : "id" trusts the flight state's ``test_point_id``; "steady" detects test points by
        steadiness of EAS; "auto" uses the id when a message carries one, steadiness otherwise
    tolerance_fraction : allowed EAS excursion as a fraction of the test point's mean EAS [-]
    tolerance_m_s : allowed EAS excursion [m/s]; the tolerance is the larger of the two
    min_dwell_s : EAS must stay within tolerance this long before a test point starts [s]
    exit_time_s : EAS must stay out of tolerance this long before a test point ends [s]
        (so one noisy sample does not split a test point)
    smoothing_s : time constant of the exponential smoothing of EAS used for the steadiness test
        [s]; 0 disables smoothing. Statistics are always taken over the raw samples.
    max_gap_s : a longer silence of the flight-state stream ends the current test point [s]
    window_length_s, window_hop_s : sliding window for continuous monitoring [s]
    """

    source: SegmentSource = "auto"
    tolerance_fraction: float = 0.02
    tolerance_m_s: float = 3.0
    min_dwell_s: float = 10.0
    exit_time_s: float = 1.0
    smoothing_s: float = 0.5
    max_gap_s: float = 1.0
    window_length_s: float = 20.0
    window_hop_s: float = 5.0

    def __post_init__(self) -> None:
        _range("tolerance_fraction", self.tolerance_fraction, 0.0, 0.5, hi_open=True)
        _range("tolerance_m_s", self.tolerance_m_s, 0.0)
        if self.tolerance_fraction == 0.0 and self.tolerance_m_s == 0.0:
            raise ConfigError("tolerance_fraction and tolerance_m_s must not both be 0")
        _range("min_dwell_s", self.min_dwell_s, 0.0, lo_open=True)
        _range("exit_time_s", self.exit_time_s, 0.0)
        _range("smoothing_s", self.smoothing_s, 0.0)
        _range("max_gap_s", self.max_gap_s, 0.0, lo_open=True)
        _range("window_length_s", self.window_length_s, 0.0, lo_open=True)
        _range("window_hop_s", self.window_hop_s, 0.0, lo_open=True)

    def tolerance(self, airspeed_eas_m_s: float) -> float:
        """Allowed EAS excursion at a reference EAS [m/s]."""
        return max(self.tolerance_fraction * abs(airspeed_eas_m_s), self.tolerance_m_s)


# --------------------------------------------------------------------------- alarms
@dataclass(frozen=True, slots=True)
class ThresholdConfig:
    """Damping below a minimum (MIL-A-8870C: g >= 0.03, i.e. zeta >= 0.015).

    ``zeta < damping_ratio_min`` raises a caution; ``zeta + k_sigma * sigma < damping_ratio_min``
    (confidently below) raises a warning.

    as_predicted : a mode the loci predict below the minimum at this EAS, whose predicted damping
        does not fall from here to the check speed (no approach to an instability: not a
        critical mode), measured not less damped than predicted (by more than the deviation
        alarm's k sigma), raises no threshold alarm but a note, and the trend applies only its
        zero crossings to it; the deviation and trend alarms still watch it (False: the minimum
        for every mode)
    """

    enabled: bool = True
    damping_ratio_min: float = 0.015
    k_sigma: float = 2.0
    as_predicted: bool = True

    def __post_init__(self) -> None:
        _range("damping_ratio_min", self.damping_ratio_min, 0.0, 1.0, lo_open=True, hi_open=True)
        _range("k_sigma", self.k_sigma, 0.0)


@dataclass(frozen=True, slots=True)
class TrendConfig:
    """Weighted least-squares extrapolation of damping vs EAS to (1 + margin) x next test point.

    fit : "linear", "quadratic", or "auto": quadratic from ``quadratic_min_points`` test points on,
        if its curvature is significant (``|c_2| > quadratic_significance * sigma(c_2)``), else
        linear (a quadratic through noise extrapolates wildly)
    quadratic_significance : the significance the curvature needs in "auto" (0: always quadratic)
    min_points : fewest test points for a fit (>= 2)
    window_points : fit only the latest this many test points (0: all)
    linear_points : a line is fitted to the latest this many airspeeds only (0: the whole
        window): the local slope. Damping of the flutter mode often rises, then falls (a hump);
        a line through the hump is flatter than the fall and extrapolates too much damping
    margin_fraction : speed margin on the next planned test point (14 CFR 25.629: 1.15 V_D)
    z : width of the confidence band on the fitted damping, in standard deviations
    scale_by_chi2 : inflate the fit covariance by the reduced chi-square when it exceeds 1
        (the estimates' sigma were too small)
    """

    enabled: bool = True
    fit: FitKind = "auto"
    min_points: int = 3
    quadratic_min_points: int = 4
    quadratic_significance: float = 2.0
    window_points: int = 8
    linear_points: int = 4
    margin_fraction: float = 0.15
    z: float = 2.0
    scale_by_chi2: bool = True

    def __post_init__(self) -> None:
        _check_fit(self)
        if self.linear_points != 0 and self.linear_points < 2:
            raise ConfigError(
                f"linear_points must be 0 (the whole window) or >= 2, got {self.linear_points}"
            )


def _check_fit(c: TrendConfig | FlutterMarginConfig | DiscreteMarginConfig) -> None:
    """The fit fields the trend and the margins share: points, window, margin, band width."""
    _range("min_points", c.min_points, 2)
    _range("quadratic_min_points", c.quadratic_min_points, 3)
    _range("quadratic_significance", c.quadratic_significance, 0.0)
    if c.window_points != 0 and c.window_points < c.min_points:
        raise ConfigError(
            f"window_points must be 0 (all) or >= min_points ({c.min_points}), "
            f"got {c.window_points}"
        )
    _range("margin_fraction", c.margin_fraction, 0.0, 1.0)
    _range("z", c.z, 0.0)


@dataclass(frozen=True, slots=True)
class FlutterMarginConfig:
    """Zimmerman-Weissenburger flutter margin of a mode pair, extrapolated in dynamic pressure.

    pair : the two predicted mode numbers, or None to choose the pair whose frequencies approach
    fit : "linear", "quadratic" (F is quadratic in q for a binary model), or "auto" (quadratic from
        ``quadratic_min_points`` points on, if its curvature is significant; see TrendConfig)
    quadratic_significance : default 0: always quadratic from ``quadratic_min_points`` on (the
        binary model's F is quadratic in q)
    max_partner_damping_ratio : a predicted flutter partner more damped than this at the latest
        test point cannot be identified (output-only identification resolves damping ratios up to
        ~0.1-0.15): the margin is then reported not applicable instead of computed on another pair
    """

    enabled: bool = True
    pair: tuple[int, int] | None = None
    fit: FitKind = "auto"
    min_points: int = 2
    quadratic_min_points: int = 3
    quadratic_significance: float = 0.0
    window_points: int = 8
    margin_fraction: float = 0.15
    z: float = 2.0
    scale_by_chi2: bool = True
    max_partner_damping_ratio: float = 0.15

    def __post_init__(self) -> None:
        _range("max_partner_damping_ratio", self.max_partner_damping_ratio, 0.0, 1.0)
        if self.pair is not None and (len(self.pair) != 2 or self.pair[0] == self.pair[1]):
            raise ConfigError(f"pair must be two different mode numbers, got {self.pair!r}")
        _check_fit(self)


@dataclass(frozen=True, slots=True)
class DiscreteMarginConfig:
    """Discrete-time (Matsuzaki-Torii) flutter margin of all modes identified at every test
    point of the fit, extrapolated in dynamic pressure (as the flutter margin; no pair needed).

    alarm : raise alarms from it (default False: it is evaluated and reported, with its flutter
        estimate, but with several modes its extrapolation also follows modes far from flutter,
        e.g. 17 % low on the BAH wing's modes 2-5 from 0.4-0.7 of the flutter speed)
    """

    enabled: bool = True
    alarm: bool = False
    fit: FitKind = "auto"
    min_points: int = 3
    quadratic_min_points: int = 3
    quadratic_significance: float = 0.0
    window_points: int = 8
    margin_fraction: float = 0.15
    z: float = 2.0
    scale_by_chi2: bool = True

    def __post_init__(self) -> None:
        _check_fit(self)


@dataclass(frozen=True, slots=True)
class DeviationConfig:
    """Measured damping departing from the prediction at the same EAS by more than k sigma.

    sigma combines the measurement's ``damping_ratio_std`` and ``model_damping_sigma``, an
    allowance for the prediction's own uncertainty (0: the prediction is taken as exact).
    """

    enabled: bool = True
    k_sigma: float = 3.0
    model_damping_sigma: float = 0.0
    level: Level = "caution"

    def __post_init__(self) -> None:
        _range("k_sigma", self.k_sigma, 0.0, lo_open=True)
        _range("model_damping_sigma", self.model_damping_sigma, 0.0)


@dataclass(frozen=True, slots=True)
class QualityConfig:
    """When an alarm's evidence earns a data-quality flag.

    few_points : a fit on fewer test points is flagged "few_points"
    large_damping_sigma : an estimate with a larger damping sigma is flagged "large_sigma" [-]
    mac_min : a match with a lower MAC is flagged "low_mac" [-]
    """

    few_points: int = 4
    large_damping_sigma: float = 0.01
    mac_min: float = 0.8

    def __post_init__(self) -> None:
        _range("few_points", self.few_points, 0)
        _range("large_damping_sigma", self.large_damping_sigma, 0.0, lo_open=True)
        _range("mac_min", self.mac_min, 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class AlarmConfig:
    """All alarms; ``clear_after`` evaluations without the condition clear a latched alarm."""

    threshold: ThresholdConfig = field(default_factory=ThresholdConfig)
    trend: TrendConfig = field(default_factory=TrendConfig)
    flutter_margin: FlutterMarginConfig = field(default_factory=FlutterMarginConfig)
    discrete_margin: DiscreteMarginConfig = field(default_factory=DiscreteMarginConfig)
    deviation: DeviationConfig = field(default_factory=DeviationConfig)
    quality: QualityConfig = field(default_factory=QualityConfig)
    clear_after: int = 1

    def __post_init__(self) -> None:
        _range("clear_after", self.clear_after, 1)


@dataclass(frozen=True, slots=True)
class StepsConfig:
    """The configuration file's root: segmentation and alarms."""

    segment: SegmentConfig = field(default_factory=SegmentConfig)
    alarms: AlarmConfig = field(default_factory=AlarmConfig)


# --------------------------------------------------------------------------- identification, matching
@dataclass(frozen=True, slots=True)
class IdentifyConfig:
    """Options of the identification step (passed on to :class:`~flutterwatch.identify.ssi.SSICov`).

    Attributes
    ----------
    band : (lo, hi) hand-set band [Hz] (one band, split into octave-wide sub-bands only if it
        spans more than 2.5 octaves); None (the default): the sub-bands follow the loci
        (``identify/bands.py``): one around each group of modes predicted between
        0.5 Hz and 0.4 x the sample rate at the data's EAS (the test point's, or the window's
        mean), so they move with the loci as the speed changes; without loci (or outside the
        loci's speeds), octave-wide overlapping sub-bands over that range
    follow_loci : with no band, place the sub-bands around the loci's predictions (True), or
        always use the octave plan (False)
    modes : with no band, follow only these predicted modes (loci mode numbers; None: every
        predicted mode in the range). E.g. ``[2, 3, 4, 5]`` leaves out a lightly damped high
        mode the flight test does not watch (the BAH wing's mode 10, 47.6 Hz at zeta 0.5 %,
        would otherwise raise threshold alarms from the first test point)
    max_order : largest model order (even)
    n_blocks : sub-blocks for the uncertainty of test points
    block_duration_s : sub-block length of test points [s]; None: the estimator's default
        (20 cycles of the band's lowest frequency)
    window_blocks : a sliding window is cut into this many sub-blocks for its uncertainty
    spectrum_segment_s : Welch segment length of the window spectrum [s]
    max_references : at most this many reference channels (evenly spread over the live ones;
        None: all). The cost of reference-based SSI grows with channels x references; a few
        well-spread references see every mode [1 in identify/ssi.py]
    """

    band: tuple[float, float] | None = None
    follow_loci: bool = True
    modes: tuple[int, ...] | None = None
    max_order: int = 40
    n_blocks: int = 16
    block_duration_s: float | None = None
    window_blocks: int = 6
    spectrum_segment_s: float = 4.0
    max_references: int | None = 8

    def __post_init__(self) -> None:
        if self.band is not None:
            lo, hi = (float(self.band[0]), float(self.band[1]))
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
                raise ConfigError(f"identify.band must satisfy 0 <= lo < hi, got {self.band!r}")
            object.__setattr__(self, "band", (lo, hi))
        if self.modes is not None:
            if (
                isinstance(self.modes, (str, bytes))
                or not all(isinstance(k, int) and not isinstance(k, bool) for k in self.modes)
                or not self.modes
            ):
                raise ConfigError(
                    f"identify.modes must be a non-empty list of loci mode numbers,"
                    f" got {self.modes!r}"
                )
            object.__setattr__(self, "modes", tuple(self.modes))
        if not isinstance(self.follow_loci, bool):
            raise ConfigError(
                f"identify.follow_loci must be true or false, got {self.follow_loci!r}"
            )
        if not (
            isinstance(self.max_order, int) and self.max_order >= 4 and self.max_order % 2 == 0
        ):
            raise ConfigError(
                f"identify.max_order must be an even integer >= 4, got {self.max_order!r}"
            )
        for name in ("n_blocks", "window_blocks"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 2:
                raise ConfigError(f"identify.{name} must be an integer >= 2, got {v!r}")
        if self.max_references is not None and (
            isinstance(self.max_references, bool)
            or not isinstance(self.max_references, int)
            or self.max_references < 1
        ):
            raise ConfigError(
                f"identify.max_references must be None or an integer >= 1, got "
                f"{self.max_references!r}"
            )
        for name in ("block_duration_s", "spectrum_segment_s"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"identify.{name} must be a number > 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class MatchConfig:
    """Admissibility of a (estimate, prediction) pair (see :func:`match_modes`).

    max_frequency_error : largest relative frequency error [-], in (0, 1)
    min_mac : smallest MAC when the shapes can be compared [-], in [0, 1)
    """

    max_frequency_error: float = 0.15
    min_mac: float = 0.5

    def __post_init__(self) -> None:
        if not (
            isinstance(self.max_frequency_error, (int, float)) and 0 < self.max_frequency_error < 1
        ):
            raise ConfigError(
                f"match.max_frequency_error must be in (0, 1), got {self.max_frequency_error!r}"
            )
        if not (isinstance(self.min_mac, (int, float)) and 0 <= self.min_mac < 1):
            raise ConfigError(f"match.min_mac must be in [0, 1), got {self.min_mac!r}")


# --------------------------------------------------------------------------- the pipeline
@dataclass(frozen=True, slots=True)
class MonitorOptions:
    """Pipeline options beyond segmentation, alarms, identification and matching.

    Attributes
    ----------
    sliding : identify sliding windows as well as test points
    window_alarm_level : the least level of an alarm raised from a sliding window that is
        reported ("off": windows raise none). Default "warning": a short window's damping is
        noisy, so only a confident violation (e.g. ``zeta + 2 sigma < zeta_min``) is reported;
        test points report every level
    status_interval_s : data time between status events [s]
    flight_lag_s : how far (data time) the flight state may lag the accelerometer data, in the
        canonical order, before it counts as silent [s]: a silence ends the open test point (at
        its last flight state) and lets windows go without air data
    order_timeout_s : receive time one of the accelerometer and flight-state streams may stay
        silent while the other delivers before its values are no longer waited for [s]: until
        then values are held for it and processed in the canonical data-time order
        (:mod:`flutterwatch.service.steps.order`), however far one stream runs ahead of the other in data
        time; only such a timeout makes processing depend on arrival (counted under
        ``order.silences``, and reproduced by replay from the recorded receive times)
    buffer_s : data kept for windows and late test-point starts [s]; default
        ``max(window_length_s, min_dwell_s) + flight_lag_s + 10``
    """

    sliding: bool = True
    window_alarm_level: WindowAlarmLevel = "warning"
    status_interval_s: float = 5.0
    flight_lag_s: float = 30.0
    order_timeout_s: float = 5.0
    buffer_s: float | None = None

    def __post_init__(self) -> None:
        if self.window_alarm_level not in ("off", "caution", "warning"):
            raise ConfigError(
                f"monitor.window_alarm_level must be 'off', 'caution' or "
                f"'warning', got {self.window_alarm_level!r}"
            )
        if not (math.isfinite(self.status_interval_s) and self.status_interval_s > 0):
            raise ConfigError(
                f"monitor.status_interval_s must be > 0, got {self.status_interval_s!r}"
            )
        if not (math.isfinite(self.flight_lag_s) and self.flight_lag_s >= 0):
            raise ConfigError(f"monitor.flight_lag_s must be >= 0, got {self.flight_lag_s!r}")
        if not (math.isfinite(self.order_timeout_s) and self.order_timeout_s >= 0):
            raise ConfigError(f"monitor.order_timeout_s must be >= 0, got {self.order_timeout_s!r}")
        if self.buffer_s is not None and not (math.isfinite(self.buffer_s) and self.buffer_s > 0):
            raise ConfigError(f"monitor.buffer_s must be > 0, got {self.buffer_s!r}")


@dataclass(frozen=True, slots=True)
class PlanConfig:
    """The planned test points, for the alarms' "next test point" [m/s EAS], ascending."""

    airspeeds_eas_m_s: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        v = tuple(float(x) for x in self.airspeeds_eas_m_s)
        if any(not (math.isfinite(x) and x >= 0) for x in v):
            raise ConfigError(f"plan.airspeeds_eas_m_s must be finite and >= 0, got {v!r}")
        object.__setattr__(self, "airspeeds_eas_m_s", tuple(sorted(v)))


@dataclass(frozen=True, slots=True)
class PipelineConfig:
    """Everything the pipeline is configured by (the ``--alarm-config`` file's sections)."""

    steps: StepsConfig = field(default_factory=StepsConfig)
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)
    match: MatchConfig = field(default_factory=MatchConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    monitor: MonitorOptions = field(default_factory=MonitorOptions)

    @property
    def segment(self) -> SegmentConfig:
        return self.steps.segment

    @property
    def alarms(self) -> AlarmConfig:
        return self.steps.alarms


_SECTIONS = {
    "identify": IdentifyConfig,
    "match": MatchConfig,
    "plan": PlanConfig,
    "monitor": MonitorOptions,
}


# --------------------------------------------------------------------------- loading
def _convert(value: Any, tp: Any, key: str) -> Any:
    """Check ``value`` against the annotation ``tp`` (the few kinds used above) and convert it."""
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a table/object, got {value!r}")
        return _build(tp, value, key)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(value, inner, key)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(
                f"{key} must be one of {', '.join(map(repr, allowed))}, got {value!r}"
            )
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[T, ...]: a list of any length
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"{key} must be a list, got {value!r}")
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{key} must be a list of {len(args)} values, got {value!r}")
        return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        return float(value)
    raise TypeError(f"unsupported configuration annotation {tp!r} for {key}")  # a bug, not input


def _build(cls: type, data: Mapping[str, Any], path: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    prefix = f"{path}." if path else ""
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown key {prefix}{unknown[0]} (allowed under {path or 'the root'}: "
            f"{', '.join(names)})"
        )
    kwargs = {k: _convert(v, hints[k], prefix + k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # the dataclass names its own field; prefix the section so the message names the full key
        raise ConfigError(f"{prefix}{exc}") from None


def _steps_from_dict(data: Mapping[str, Any]) -> StepsConfig:
    return _build(StepsConfig, data, "")


def _plan(section: Mapping[str, Any]) -> PlanConfig:
    unknown = sorted(set(section) - {"airspeeds_eas_m_s"})
    if unknown:
        raise ConfigError(f"unknown key plan.{unknown[0]} (allowed under plan: airspeeds_eas_m_s)")
    v = section.get("airspeeds_eas_m_s", [])
    if not isinstance(v, (list, tuple)) or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in v
    ):
        raise ConfigError(f"plan.airspeeds_eas_m_s must be a list of numbers [m/s], got {v!r}")
    return PlanConfig(tuple(float(x) for x in v))


def config_from_dict(data: Mapping[str, Any]) -> PipelineConfig:
    """A validated configuration from a mapping shaped like the file (missing keys: defaults).

    Unknown keys and bad values are :class:`ConfigError` naming the dotted key.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"configuration root must be a table/object, got {data!r}")
    rest = {k: v for k, v in data.items() if k not in _SECTIONS}
    parts: dict[str, Any] = {"steps": _steps_from_dict(rest)}
    for name, cls in _SECTIONS.items():
        section = data.get(name, {})
        if not isinstance(section, Mapping):
            raise ConfigError(f"{name} must be a table/object, got {section!r}")
        parts[name] = _plan(section) if cls is PlanConfig else _build(cls, section, name)
    return PipelineConfig(**parts)


def config_to_dict(config: PipelineConfig) -> dict[str, Any]:
    """Plain-data form, the file's shape (JSON-serialisable; inverse of :func:`config_from_dict`)."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    out = plain(config.steps)
    for name in _SECTIONS:
        out[name] = plain(getattr(config, name))
    return out


def load_config(path: str | Path) -> PipelineConfig:
    """Read a JSON (or, by suffix ``.toml``, TOML) configuration file (docs/monitor.md)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read configuration file {str(p)!r}: {exc.strerror}") from None
    if p.suffix.lower() != ".toml":
        from flutterwatch.predictor.jsonfile import parse_json

        return config_from_dict(parse_json(raw, f"configuration file {str(p)!r}", ConfigError))
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ConfigError(
            f"configuration file {str(p)!r} is not valid TOML: "
            f"{' '.join(str(exc).split()) or 'nested too deeply'}"
        ) from None
    return config_from_dict(data)
