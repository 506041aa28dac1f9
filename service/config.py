"""Configuration of segmentation and alarms: frozen dataclasses with defaults, loadable from a file.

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

FitKind = Literal["auto", "linear", "quadratic"]
Level = Literal["caution", "warning"]
SegmentSource = Literal["auto", "id", "steady"]


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")


def _range(name: str, value: float, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> None:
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
    """

    enabled: bool = True
    damping_ratio_min: float = 0.015
    k_sigma: float = 2.0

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
    margin_fraction: float = 0.15
    z: float = 2.0
    scale_by_chi2: bool = True

    def __post_init__(self) -> None:
        _check_fit(self)


def _check_fit(c: TrendConfig | FlutterMarginConfig | DiscreteMarginConfig) -> None:
    """The fit fields the trend and the margins share: points, window, margin, band width."""
    _range("min_points", c.min_points, 2)
    _range("quadratic_min_points", c.quadratic_min_points, 3)
    _range("quadratic_significance", c.quadratic_significance, 0.0)
    if c.window_points != 0 and c.window_points < c.min_points:
        raise ConfigError(
            f"window_points must be 0 (all) or >= min_points ({c.min_points}), "
            f"got {c.window_points}")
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
            raise ConfigError(f"{key} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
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
            f"{', '.join(names)})")
    kwargs = {k: _convert(v, hints[k], prefix + k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # the dataclass names its own field; prefix the section so the message names the full key
        raise ConfigError(f"{prefix}{exc}") from None


def config_from_dict(data: Mapping[str, Any]) -> StepsConfig:
    """Validated configuration from a mapping shaped like the file (missing keys: defaults)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"configuration root must be a table/object, got {data!r}")
    return _build(StepsConfig, data, "")


def config_to_dict(config: StepsConfig) -> dict[str, Any]:
    """Plain-data form of a configuration (JSON-serialisable; inverse of :func:`config_from_dict`)."""

    def plain(v: Any) -> Any:
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    def walk(obj: Any) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            out[f.name] = walk(v) if dataclasses.is_dataclass(v) else plain(v)
        return out

    return walk(config)


def load_config(path: str | Path) -> StepsConfig:
    """Read a JSON (or, by suffix ``.toml``, TOML) configuration file."""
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
        raise ConfigError(f"configuration file {str(p)!r} is not valid TOML: "
                          f"{' '.join(str(exc).split()) or 'nested too deeply'}") from None
    return config_from_dict(data)
