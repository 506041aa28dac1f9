"""Wire values of FlutterWatch: immutable dataclasses, their protobuf encoding, and key expressions.

Every value that crosses a process boundary (zenoh payloads, MCAP messages) is one of
:class:`AccelBlock`, :class:`FlightState`, :class:`EstimateMsg`, :class:`AlarmMsg`,
:class:`StatusMsg`. Constructing one validates it, so an invalid value can neither be encoded nor
decoded; :func:`encode` gives the protobuf bytes (schemas in ``service/schemas``), and the
``decode_*`` functions parse and validate bytes. Every failure raises a subclass of
:class:`~flutterwatch.service.errors.WireError` whose ``kind`` names it (``"malformed"``, ``"version"``,
``"size"``, ``"value"``, ``"time"``, ``"channels"``, ``"empty"``), never anything else.

Units are SI and named in the fields; times are integer nanoseconds (int64).

Examples
--------
>>> import numpy as np
>>> b = AccelBlock("run-1", 0, 0, 512.0, ("wing_tip",), ("m/s^2",), np.zeros((64, 1), np.float32))
>>> decode_accel(encode(b)) == b
True
"""

from __future__ import annotations

import json
import math
import operator
import re
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal, TypeAlias

import numpy as np
from google.protobuf.message import DecodeError, Message

from flutterwatch.predictor.atmosphere import RHO0_KG_M3
from flutterwatch.service import schemas
from flutterwatch.service.errors import (
    WireChannelError,
    WireDecodeError,
    WireEmptyError,
    WireError,
    WireSizeError,
    WireTimeError,
    WireValueError,
    WireVersionError,
)

SCHEMA_VERSION = schemas.SCHEMA_VERSION
SUPPORTED_SCHEMA_VERSIONS: frozenset[int] = frozenset({1})

MAX_CHANNELS = 1024
MAX_BLOCK_SAMPLES = 1 << 20  # rows per block
MAX_BLOCK_VALUES = 1 << 24  # rows x channels (64 MiB of float32)
MAX_NAME_LEN = 128  # run ids, channel names, units, test-point ids, alarm kinds, flags
MAX_TEXT_LEN = 1 << 16  # alarm message, evidence and status JSON
MAX_MODES = 256
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1
MAX_DATA_TIME_NS = 1 << 62  # data times [ns since the Unix epoch] up to 2116
UINT64_MAX = (1 << 64) - 1
SEA_LEVEL_DENSITY_KG_M3 = (
    RHO0_KG_M3  # ISA (flutterwatch.predictor.atmosphere); EAS = TAS * sqrt(rho / rho0)
)
EAS_CONSISTENCY_RTOL = 0.01  # catches knots-vs-m/s or wrong-density mistakes (factor >= 1.9)
EAS_CONSISTENCY_ATOL_M_S = 0.05

WindowKind: TypeAlias = Literal["test_point", "sliding"]
#: the alarm levels, the one definition (alarms, configuration, overlay and plots use these):
#: an alarm the service raises is a caution or a warning; "advisory" is accepted on the wire
AlarmLevel: TypeAlias = Literal["advisory", "caution", "warning"]
RaisedLevel: TypeAlias = Literal["caution", "warning"]
WINDOW_KINDS: tuple[WindowKind, ...] = ("test_point", "sliding")
ALARM_LEVELS: tuple[AlarmLevel, ...] = ("advisory", "caution", "warning")
#: order of severity (a level not listed, e.g. a configured "off", ranks 0)
LEVEL_RANK: dict[str, int] = {"advisory": 0, "caution": 1, "warning": 2}


# ---------------------------------------------------------------------------------------------
# field checks: each names the field, the value and the constraint


def _int(name: str, value: Any, lo: int, hi: int, err: type[WireError] = WireValueError) -> int:
    if isinstance(value, bool):
        raise WireValueError(f"{name} must be an integer, got bool {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise WireValueError(f"{name} must be an integer, got {type(value).__name__}") from None
    if not lo <= v <= hi:
        raise err(f"{name} = {v} is outside [{lo}, {hi}]")
    return v


def _real(
    name: str,
    value: Any,
    *,
    lo: float = -math.inf,
    hi: float = math.inf,
    lo_open: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise WireValueError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise WireValueError(f"{name} = {v} must be finite")
    if v < lo or v > hi or (lo_open and v == lo):
        left = "(" if lo_open else "["
        raise WireValueError(f"{name} = {v!r} is outside {left}{lo}, {hi}]")
    return v


def _text(name: str, value: Any, *, max_len: int = MAX_NAME_LEN, empty: bool = False) -> str:
    if not isinstance(value, str):
        raise WireValueError(f"{name} must be a string, got {type(value).__name__}")
    if not value and not empty:
        raise WireValueError(f"{name} must not be empty")
    if len(value) > max_len:
        raise WireSizeError(f"{name} has {len(value)} characters, more than {max_len}")
    if max_len <= MAX_NAME_LEN and not value.isprintable():
        raise WireValueError(f"{name} = {value!r} contains non-printable characters")
    return value


def _texts(name: str, values: Any, *, max_count: int = MAX_CHANNELS) -> tuple[str, ...]:
    if type(values) is tuple:
        try:
            return _texts_cached(name, values, max_count)  # channel sets repeat every block
        except TypeError:  # unhashable entries: validate below (and fail there)
            pass
    return _texts_uncached(name, values, max_count)


@lru_cache(maxsize=256)
def _texts_cached(name: str, values: tuple[Any, ...], max_count: int) -> tuple[str, ...]:
    return _texts_uncached(name, values, max_count)


def _texts_uncached(name: str, values: Any, max_count: int) -> tuple[str, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise WireValueError(f"{name} must be a sequence of strings, got {type(values).__name__}")
    out = tuple(values)
    if len(out) > max_count:
        raise WireSizeError(f"{name} has {len(out)} entries, more than {max_count}")
    return tuple(_text(f"{name}[{i}]", v) for i, v in enumerate(out))


def _json_object(name: str, value: Any) -> str:
    text = _text(name, value, max_len=MAX_TEXT_LEN)

    def no_constant(c: str) -> float:
        raise WireValueError(f"{name} contains {c}; JSON numbers must be finite")

    try:
        parsed = json.loads(text, parse_constant=no_constant)
    except json.JSONDecodeError as exc:
        raise WireValueError(f"{name} is not valid JSON: {exc}") from None
    except RecursionError:
        raise WireValueError(f"{name} is nested too deeply") from None
    if not isinstance(parsed, dict):
        raise WireValueError(f"{name} must be a JSON object, got {type(parsed).__name__}")
    return text


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)  # normalising fields of a frozen dataclass


# ---------------------------------------------------------------------------------------------
# values


@dataclass(frozen=True, slots=True, eq=False)
class AccelBlock:
    """A block of accelerometer samples from all channels, sampled together.

    Attributes
    ----------
    run_id : identifier of the publisher run, new at every publisher start (see :func:`new_run_id`)
    seq : block number within the run, consecutive from 0 [-]
    t0_ns : time of the first sample [ns]; sample ``i`` is at ``t0_ns + i * 1e9 / fs_hz``
    fs_hz : sample rate [Hz]
    channels : channel names, one per column, unique
    units : unit of each channel, e.g. ``"m/s^2"``
    samples : shape (n_samples, n_channels), float32, read-only; any real array is converted
    input_channels : exciter input channels sampled with the accelerations (issue 19), unique
        and distinct from ``channels``; empty (the default, and every older session) when no
        input is measured
    input_units : unit of each input, e.g. ``"N"``
    input_points : the control point (model label) each input acts on
    input_kinds : ``"force"`` (a measured force) or ``"command"`` (the exciter's command)
    inputs : shape (n_samples, n_inputs), float32, read-only, finite; None without inputs

    Equality compares every field and the samples bit for bit.
    """

    run_id: str
    seq: int
    t0_ns: int
    fs_hz: float
    channels: tuple[str, ...]
    units: tuple[str, ...]
    samples: np.ndarray = field(repr=False)
    input_channels: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    input_points: tuple[str, ...] = ()
    input_kinds: tuple[str, ...] = ()
    inputs: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        _set(self, "run_id", _text("run_id", self.run_id))
        _set(self, "seq", _int("seq", self.seq, 0, UINT64_MAX))
        # data times are ns since the Unix epoch: before it or past 2**62 (year 2116) is no
        # plausible clock (a forged start time of 9e18 ns, or -5 ns, is refused)
        _set(self, "t0_ns", _int("t0_ns", self.t0_ns, 0, MAX_DATA_TIME_NS, WireTimeError))
        # an accelerometer samples at 1 Hz .. 1 MHz (0.001 Hz would stretch one block over days)
        _set(self, "fs_hz", _real("fs_hz", self.fs_hz, lo=1.0, hi=1e6))
        channels, units = _texts("channels", self.channels), _texts("units", self.units)
        if not channels:
            raise WireEmptyError("an accel block needs at least one channel")
        if len(units) != len(channels):
            raise WireChannelError(
                f"{len(channels)} channels but {len(units)} units; give one unit per channel"
            )
        if len(set(channels)) != len(channels):
            dup = sorted({c for c in channels if channels.count(c) > 1})
            raise WireChannelError(f"channel names must be unique; repeated: {dup}")
        _set(self, "channels", channels)
        _set(self, "units", units)
        _set(self, "samples", _samples(self.samples, len(channels)))
        _check_inputs(self, channels)
        end = self.t0_ns + round(self.samples.shape[0] * 1e9 / self.fs_hz)
        if end > INT64_MAX:
            raise WireTimeError(f"block end time {end} ns overflows int64")

    @property
    def n_samples(self) -> int:
        return int(self.samples.shape[0])

    @property
    def n_channels(self) -> int:
        return int(self.samples.shape[1])

    @property
    def end_ns(self) -> int:
        """Time just after the last sample, ``t0_ns + n_samples / fs_hz`` [ns], rounded."""
        return self.t0_ns + round(self.n_samples * 1e9 / self.fs_hz)

    def times_ns(self) -> np.ndarray:
        """Sample times, shape (n_samples,), int64 [ns], rounded to the nearest ns."""
        offsets = np.rint(np.arange(self.n_samples) * (1e9 / self.fs_hz)).astype(np.int64)
        return np.int64(self.t0_ns) + offsets

    @property
    def has_inputs(self) -> bool:
        return bool(self.input_channels)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, AccelBlock):
            return NotImplemented
        return (
            (self.run_id, self.seq, self.t0_ns, self.fs_hz, self.channels, self.units)
            == (other.run_id, other.seq, other.t0_ns, other.fs_hz, other.channels, other.units)
            and self.samples.shape == other.samples.shape
            and self.samples.tobytes() == other.samples.tobytes()
            and _inputs_key(self) == _inputs_key(other)
        )

    __hash__ = None  # type: ignore[assignment]


INPUT_KINDS = ("force", "command")


def _inputs_key(b: AccelBlock) -> tuple[Any, ...]:
    data = b"" if b.inputs is None else b.inputs.tobytes()
    return (b.input_channels, b.input_units, b.input_points, b.input_kinds, data)


def _check_inputs(b: AccelBlock, channels: tuple[str, ...]) -> None:
    """Validate and normalise the exciter input channels of a block (issue 19)."""
    names = _texts("input_channels", b.input_channels)
    units = _texts("input_units", b.input_units)
    points = _texts("input_points", b.input_points)
    kinds = _texts("input_kinds", b.input_kinds)
    if not names:
        if units or points or kinds or b.inputs is not None:
            raise WireChannelError("input units, points, kinds or samples without input channels")
        return
    for what, vals in (("input_units", units), ("input_points", points), ("input_kinds", kinds)):
        if len(vals) != len(names):
            raise WireChannelError(
                f"{len(names)} input channels but {len(vals)} {what}; give one per input channel"
            )
    if len(set(names)) != len(names):
        dup = sorted({c for c in names if names.count(c) > 1})
        raise WireChannelError(f"input channel names must be unique; repeated: {dup}")
    clash = sorted(set(names) & set(channels))
    if clash:
        raise WireChannelError(
            f"input channel names must differ from the accelerometer channels; both: {clash}"
        )
    bad = [k for k in kinds if k not in INPUT_KINDS]
    if bad:
        raise WireValueError(f"input_kinds {bad} must each be one of {INPUT_KINDS}")
    if b.inputs is None:
        raise WireEmptyError("input channels given without input samples")
    arr = _samples(b.inputs, len(names))
    if arr.shape[0] != b.samples.shape[0]:
        raise WireSizeError(
            f"inputs have {arr.shape[0]} rows but the block has "
            f"{b.samples.shape[0]} samples; inputs are sampled with the "
            "accelerations"
        )
    for name, value in (
        ("input_channels", names),
        ("input_units", units),
        ("input_points", points),
        ("input_kinds", kinds),
        ("inputs", arr),
    ):
        _set(b, name, value)


def _samples(value: Any, n_channels: int) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise WireValueError(f"samples must be a real array: {exc}") from None
    if arr.dtype.kind not in "fiu" or arr.dtype.kind == "b":
        raise WireValueError(f"samples must be a real array, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise WireSizeError(f"samples must have shape (n_samples, n_channels), got {arr.shape}")
    if arr.shape[0] == 0:
        raise WireEmptyError("an accel block needs at least one sample")
    if arr.shape[1] != n_channels:
        raise WireChannelError(
            f"samples have {arr.shape[1]} columns but there are {n_channels} channels"
        )
    if arr.shape[0] > MAX_BLOCK_SAMPLES or arr.size > MAX_BLOCK_VALUES:
        raise WireSizeError(
            f"block of {arr.shape[0]} x {arr.shape[1]} samples exceeds the limits "
            f"({MAX_BLOCK_SAMPLES} rows, {MAX_BLOCK_VALUES} values)"
        )
    if not (arr.dtype == np.dtype("<f4") and arr.flags.c_contiguous and not arr.flags.writeable):
        with np.errstate(over="ignore", invalid="ignore"):
            arr = np.array(arr, dtype="<f4", order="C")  # a private copy
        arr.flags.writeable = False
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise WireValueError(
            f"samples[{bad[0]}, {bad[1]}] = {arr[bad[0], bad[1]]} must be finite (as float32)"
        )
    return arr


@dataclass(frozen=True, slots=True)
class FlightState:
    """Air data and test-point identity at one instant.

    Attributes
    ----------
    run_id, seq : publisher run and message number within it (consecutive from 0)
    time_ns : time of the air data [ns]
    airspeed_true_m_s : true airspeed, >= 0 [m/s]
    airspeed_eas_m_s : equivalent airspeed, >= 0 [m/s]; must equal
        ``airspeed_true_m_s * sqrt(density_kg_m3 / 1.225)`` within 1 %
    density_kg_m3 : air density, > 0 [kg/m^3]
    mach : Mach number, >= 0 [-]
    altitude_m : pressure altitude [m]
    test_point_id : current test point, empty between points
    """

    run_id: str
    seq: int
    time_ns: int
    airspeed_true_m_s: float
    airspeed_eas_m_s: float
    density_kg_m3: float
    mach: float
    altitude_m: float
    test_point_id: str = ""

    def __post_init__(self) -> None:
        _set(self, "run_id", _text("run_id", self.run_id))
        _set(self, "seq", _int("seq", self.seq, 0, UINT64_MAX))
        _set(self, "time_ns", _int("time_ns", self.time_ns, 0, MAX_DATA_TIME_NS, WireTimeError))
        tas = _real("airspeed_true_m_s", self.airspeed_true_m_s, lo=0.0, hi=1e4)
        eas = _real("airspeed_eas_m_s", self.airspeed_eas_m_s, lo=0.0, hi=1e4)
        rho = _real("density_kg_m3", self.density_kg_m3, lo=0.0, hi=100.0, lo_open=True)
        _set(self, "airspeed_true_m_s", tas)
        _set(self, "airspeed_eas_m_s", eas)
        _set(self, "density_kg_m3", rho)
        _set(self, "mach", _real("mach", self.mach, lo=0.0, hi=100.0))
        _set(self, "altitude_m", _real("altitude_m", self.altitude_m, lo=-1e4, hi=1e6))
        _set(self, "test_point_id", _text("test_point_id", self.test_point_id, empty=True))
        expected = tas * math.sqrt(rho / SEA_LEVEL_DENSITY_KG_M3)
        if abs(eas - expected) > EAS_CONSISTENCY_RTOL * expected + EAS_CONSISTENCY_ATOL_M_S:
            raise WireValueError(
                f"airspeed_eas_m_s = {eas} disagrees with airspeed_true_m_s * sqrt(density / "
                f"{SEA_LEVEL_DENSITY_KG_M3}) = {expected:.4g} by more than 1 %"
            )


@dataclass(frozen=True, slots=True)
class ModeMsg:
    """One identified mode on the wire.

    Attributes
    ----------
    frequency_hz, frequency_hz_std : damped natural frequency (> 0) and its std (>= 0) [Hz]
    damping_ratio, damping_ratio_std : zeta in [-1, 1] and its std (>= 0) [-]
    predicted_mode : matched predicted (loci) mode number >= 1, or None
    mac : modal assurance criterion in [0, 1] with the matched predicted shape, or None
    quality : data-quality flags, empty when clean
    method : the estimator, ``"ssi-cov"``, ``"io-lscf"`` or ``"era"``; ``""`` in older sessions
    """

    frequency_hz: float
    frequency_hz_std: float
    damping_ratio: float
    damping_ratio_std: float
    predicted_mode: int | None = None
    mac: float | None = None
    quality: tuple[str, ...] = ()
    method: str = ""

    def __post_init__(self) -> None:
        f = _real("frequency_hz", self.frequency_hz, lo=0.0, hi=1e7, lo_open=True)
        _set(self, "frequency_hz", f)
        _set(self, "frequency_hz_std", _real("frequency_hz_std", self.frequency_hz_std, lo=0.0))
        _set(self, "damping_ratio", _real("damping_ratio", self.damping_ratio, lo=-1.0, hi=1.0))
        _set(self, "damping_ratio_std", _real("damping_ratio_std", self.damping_ratio_std, lo=0))
        if self.predicted_mode is not None:
            _set(self, "predicted_mode", _int("predicted_mode", self.predicted_mode, 1, 2**32 - 1))
        if self.mac is not None:
            _set(self, "mac", _real("mac", self.mac, lo=0.0, hi=1.0))
        _set(self, "quality", _texts("quality", self.quality, max_count=64))
        _set(self, "method", _text("method", self.method, empty=True))

    @classmethod
    def from_estimate(cls, estimate: Any) -> ModeMsg:
        """From a :class:`flutterwatch.identify.estimate.ModalEstimate` (drops the shape)."""
        return cls(
            estimate.frequency_hz,
            estimate.frequency_hz_std,
            estimate.damping_ratio,
            estimate.damping_ratio_std,
            estimate.predicted_mode,
            estimate.mac,
            tuple(estimate.quality),
            getattr(estimate, "method", ""),
        )


@dataclass(frozen=True, slots=True)
class EstimateMsg:
    """One identified set of modes for a test point or a sliding window.

    Attributes
    ----------
    run_id, seq : publisher (monitor) run and message number within it
    time_ns : time the estimate was made, on the service clock [ns]
    test_point_id : test point of the data, empty for none
    airspeed_eas_m_s : mean equivalent airspeed over the data, >= 0 [m/s]
    window : ``"test_point"`` or ``"sliding"``
    window_start_ns, window_end_ns : span of the data used, start < end [ns]
    modes : identified modes (may be empty)
    quality : data-quality flags of the window
    """

    run_id: str
    seq: int
    time_ns: int
    test_point_id: str
    airspeed_eas_m_s: float
    window: WindowKind
    window_start_ns: int
    window_end_ns: int
    modes: tuple[ModeMsg, ...] = ()
    quality: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _set(self, "run_id", _text("run_id", self.run_id))
        _set(self, "seq", _int("seq", self.seq, 0, UINT64_MAX))
        _set(self, "time_ns", _int("time_ns", self.time_ns, INT64_MIN, INT64_MAX, WireTimeError))
        _set(self, "test_point_id", _text("test_point_id", self.test_point_id, empty=True))
        _set(self, "airspeed_eas_m_s", _real("airspeed_eas_m_s", self.airspeed_eas_m_s, lo=0.0))
        if self.window not in WINDOW_KINDS:
            raise WireValueError(f"window = {self.window!r} must be one of {WINDOW_KINDS}")
        start = _int("window_start_ns", self.window_start_ns, INT64_MIN, INT64_MAX, WireTimeError)
        end = _int("window_end_ns", self.window_end_ns, INT64_MIN, INT64_MAX, WireTimeError)
        if not start < end:
            raise WireTimeError(f"window_start_ns = {start} must be before window_end_ns = {end}")
        _set(self, "window_start_ns", start)
        _set(self, "window_end_ns", end)
        modes = tuple(self.modes) if isinstance(self.modes, Iterable) else self.modes
        if not isinstance(modes, tuple) or not all(isinstance(m, ModeMsg) for m in modes):
            raise WireValueError("modes must be a sequence of ModeMsg")
        if len(modes) > MAX_MODES:
            raise WireSizeError(f"{len(modes)} modes, more than {MAX_MODES}")
        _set(self, "modes", modes)
        _set(self, "quality", _texts("quality", self.quality, max_count=64))


@dataclass(frozen=True, slots=True)
class AlarmMsg:
    """A flutter alarm with its evidence.

    Attributes
    ----------
    run_id, seq : publisher (monitor) run and message number within it
    time_ns : time the alarm fired, on the service clock [ns]
    level : ``"advisory"``, ``"caution"`` or ``"warning"``
    kind : the rule that fired, e.g. ``"damping_threshold"``, ``"trend"``, ``"deviation"``
    mode : predicted mode number concerned (>= 1), or None
    airspeed_eas_m_s : equivalent airspeed when it fired, >= 0 [m/s]
    message : one line for the test engineer
    evidence_json : evidence as a JSON object (finite numbers only); see :meth:`evidence`
    quality : data-quality flags
    """

    run_id: str
    seq: int
    time_ns: int
    level: AlarmLevel
    kind: str
    mode: int | None
    airspeed_eas_m_s: float
    message: str
    evidence_json: str = "{}"
    quality: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _set(self, "run_id", _text("run_id", self.run_id))
        _set(self, "seq", _int("seq", self.seq, 0, UINT64_MAX))
        _set(self, "time_ns", _int("time_ns", self.time_ns, INT64_MIN, INT64_MAX, WireTimeError))
        if self.level not in ALARM_LEVELS:
            raise WireValueError(f"level = {self.level!r} must be one of {ALARM_LEVELS}")
        _set(self, "kind", _text("kind", self.kind))
        if self.mode is not None:
            _set(self, "mode", _int("mode", self.mode, 1, 2**32 - 1))
        _set(self, "airspeed_eas_m_s", _real("airspeed_eas_m_s", self.airspeed_eas_m_s, lo=0.0))
        _set(self, "message", _text("message", self.message, max_len=MAX_TEXT_LEN, empty=True))
        _set(self, "evidence_json", _json_object("evidence_json", self.evidence_json))
        _set(self, "quality", _texts("quality", self.quality, max_count=64))

    def evidence(self) -> dict[str, Any]:
        """The evidence as a fresh dict."""
        return dict(json.loads(self.evidence_json))


@dataclass(frozen=True, slots=True)
class StatusMsg:
    """Service health and state as a JSON object (the status queryable's reply).

    Attributes
    ----------
    run_id, seq : publisher (monitor) run and message number within it
    time_ns : time of the snapshot [ns]
    payload_json : a JSON object (finite numbers only); see :meth:`payload`
    """

    run_id: str
    seq: int
    time_ns: int
    payload_json: str

    def __post_init__(self) -> None:
        _set(self, "run_id", _text("run_id", self.run_id))
        _set(self, "seq", _int("seq", self.seq, 0, UINT64_MAX))
        _set(self, "time_ns", _int("time_ns", self.time_ns, INT64_MIN, INT64_MAX, WireTimeError))
        _set(self, "payload_json", _json_object("payload_json", self.payload_json))

    def payload(self) -> dict[str, Any]:
        return dict(json.loads(self.payload_json))


WireValue: TypeAlias = AccelBlock | FlightState | EstimateMsg | AlarmMsg | StatusMsg

# python type -> protobuf message name
SCHEMA_OF: dict[type, str] = {
    AccelBlock: "AccelBlock",
    FlightState: "FlightState",
    EstimateMsg: "Estimate",
    AlarmMsg: "Alarm",
    StatusMsg: "Status",
}


def schema_name(value_or_type: WireValue | type) -> str:
    """Fully qualified schema name, e.g. ``"flutterwatch.v1.AccelBlock"``."""
    t = value_or_type if isinstance(value_or_type, type) else type(value_or_type)
    try:
        return schemas.full_name(SCHEMA_OF[t])
    except KeyError:
        raise WireValueError(f"{t.__name__} is not a wire value type") from None


def new_run_id() -> str:
    """A fresh run identifier (random UUID4 hex, 32 characters)."""
    return uuid.uuid4().hex


# ---------------------------------------------------------------------------------------------
# encoding

_WINDOW_TO_WIRE = {"test_point": 1, "sliding": 2}
_WINDOW_FROM_WIRE = {v: k for k, v in _WINDOW_TO_WIRE.items()}
_LEVEL_TO_WIRE = {"advisory": 1, "caution": 2, "warning": 3}
_LEVEL_FROM_WIRE = {v: k for k, v in _LEVEL_TO_WIRE.items()}


def encode(value: WireValue) -> bytes:
    """Protobuf bytes of a wire value (deterministic serialization).

    Raises
    ------
    WireValueError
        If ``value`` is not one of the wire value types.
    """
    name = SCHEMA_OF.get(type(value))
    if name is None:
        raise WireValueError(f"cannot encode a {type(value).__name__}; not a wire value type")
    msg = schemas.message_class(name)(schema_version=SCHEMA_VERSION)
    _ENCODERS[name](value, msg)
    return msg.SerializeToString(deterministic=True)


def _enc_accel(v: AccelBlock, m: Any) -> None:
    m.run_id, m.seq, m.t0_ns, m.fs_hz = v.run_id, v.seq, v.t0_ns, v.fs_hz
    m.channels.extend(v.channels)
    m.units.extend(v.units)
    m.n_samples = v.n_samples
    m.samples_f32le = v.samples.tobytes()
    if v.input_channels and v.inputs is not None:  # absent otherwise: older bytes unchanged
        m.input_channels.extend(v.input_channels)
        m.input_units.extend(v.input_units)
        m.input_points.extend(v.input_points)
        m.input_kinds.extend(v.input_kinds)
        m.input_samples_f32le = v.inputs.tobytes()


def _enc_flight(v: FlightState, m: Any) -> None:
    for name in FlightState.__dataclass_fields__:
        setattr(m, name, getattr(v, name))


def _enc_mode(v: ModeMsg, m: Any) -> None:
    m.frequency_hz, m.frequency_hz_std = v.frequency_hz, v.frequency_hz_std
    m.damping_ratio, m.damping_ratio_std = v.damping_ratio, v.damping_ratio_std
    m.predicted_mode = v.predicted_mode or 0
    if v.mac is not None:
        m.mac = v.mac
    m.quality.extend(v.quality)
    m.method = v.method


def _enc_estimate(v: EstimateMsg, m: Any) -> None:
    m.run_id, m.seq, m.time_ns, m.test_point_id = v.run_id, v.seq, v.time_ns, v.test_point_id
    m.airspeed_eas_m_s, m.window = v.airspeed_eas_m_s, _WINDOW_TO_WIRE[v.window]
    m.window_start_ns, m.window_end_ns = v.window_start_ns, v.window_end_ns
    for mode in v.modes:
        _enc_mode(mode, m.modes.add())
    m.quality.extend(v.quality)


def _enc_alarm(v: AlarmMsg, m: Any) -> None:
    m.run_id, m.seq, m.time_ns = v.run_id, v.seq, v.time_ns
    m.level, m.kind, m.mode = _LEVEL_TO_WIRE[v.level], v.kind, v.mode or 0
    m.airspeed_eas_m_s, m.message, m.evidence_json = v.airspeed_eas_m_s, v.message, v.evidence_json
    m.quality.extend(v.quality)


def _enc_status(v: StatusMsg, m: Any) -> None:
    m.run_id, m.seq, m.time_ns, m.payload_json = v.run_id, v.seq, v.time_ns, v.payload_json


_ENCODERS: dict[str, Callable[[Any, Any], None]] = {
    "AccelBlock": _enc_accel,
    "FlightState": _enc_flight,
    "Estimate": _enc_estimate,
    "Alarm": _enc_alarm,
    "Status": _enc_status,
}


# ---------------------------------------------------------------------------------------------
# decoding


def _parse(name: str, data: Any) -> Any:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireDecodeError(f"{name} payload must be bytes, got {type(data).__name__}")
    msg: Message = schemas.message_class(name)()
    try:
        msg.ParseFromString(bytes(data))
    except (DecodeError, RuntimeError, ValueError, OverflowError) as exc:
        raise WireDecodeError(f"not a valid {name} message ({len(data)} bytes): {exc}") from None
    version = msg.schema_version
    if version not in SUPPORTED_SCHEMA_VERSIONS:
        what = "absent (0)" if version == 0 else str(version)
        raise WireVersionError(
            f"{name} schema_version {what} is not supported; supported: "
            f"{sorted(SUPPORTED_SCHEMA_VERSIONS)}"
        )
    return msg


def decode_accel(data: bytes) -> AccelBlock:
    """Parse and validate an :class:`AccelBlock`; raises a :class:`WireError` subclass."""
    m = _parse("AccelBlock", data)
    channels = tuple(m.channels)
    if m.n_samples == 0:
        raise WireEmptyError("accel block has n_samples = 0")
    if not channels:
        raise WireEmptyError("accel block has no channels")
    if len(channels) > MAX_CHANNELS or m.n_samples > MAX_BLOCK_SAMPLES:
        raise WireSizeError(
            f"accel block of {m.n_samples} x {len(channels)} exceeds the limits "
            f"({MAX_BLOCK_SAMPLES} rows, {MAX_CHANNELS} channels)"
        )
    expected = m.n_samples * len(channels) * 4
    if len(m.samples_f32le) != expected:
        raise WireSizeError(
            f"accel block has {len(m.samples_f32le)} sample bytes; n_samples = {m.n_samples} x "
            f"{len(channels)} channels x 4 bytes = {expected}"
        )
    samples = np.frombuffer(m.samples_f32le, dtype="<f4").reshape(m.n_samples, len(channels))
    names = tuple(m.input_channels)
    inputs = None
    if names or m.input_samples_f32le:
        if len(names) > MAX_CHANNELS:
            raise WireSizeError(
                f"accel block has {len(names)} input channels, more than {MAX_CHANNELS}"
            )
        want = m.n_samples * len(names) * 4
        if len(m.input_samples_f32le) != want:
            raise WireSizeError(
                f"accel block has {len(m.input_samples_f32le)} input sample bytes; n_samples = "
                f"{m.n_samples} x {len(names)} inputs x 4 bytes = {want}"
            )
        if names:
            inputs = np.frombuffer(m.input_samples_f32le, dtype="<f4").reshape(
                m.n_samples, len(names)
            )
    return AccelBlock(
        m.run_id,
        m.seq,
        m.t0_ns,
        m.fs_hz,
        channels,
        tuple(m.units),
        samples,
        names,
        tuple(m.input_units),
        tuple(m.input_points),
        tuple(m.input_kinds),
        inputs,
    )


def decode_flight(data: bytes) -> FlightState:
    """Parse and validate a :class:`FlightState`; raises a :class:`WireError` subclass."""
    m = _parse("FlightState", data)
    return FlightState(**{name: getattr(m, name) for name in FlightState.__dataclass_fields__})


def _dec_mode(m: Any) -> ModeMsg:
    return ModeMsg(
        m.frequency_hz,
        m.frequency_hz_std,
        m.damping_ratio,
        m.damping_ratio_std,
        m.predicted_mode or None,
        m.mac if m.HasField("mac") else None,
        tuple(m.quality),
        m.method,
    )


def decode_estimate(data: bytes) -> EstimateMsg:
    """Parse and validate an :class:`EstimateMsg`; raises a :class:`WireError` subclass."""
    m = _parse("Estimate", data)
    if m.window not in _WINDOW_FROM_WIRE:
        raise WireValueError(f"estimate window kind {m.window} is not one of {_WINDOW_FROM_WIRE}")
    if len(m.modes) > MAX_MODES:
        raise WireSizeError(f"{len(m.modes)} modes, more than {MAX_MODES}")
    return EstimateMsg(
        m.run_id,
        m.seq,
        m.time_ns,
        m.test_point_id,
        m.airspeed_eas_m_s,
        _WINDOW_FROM_WIRE[m.window],  # type: ignore[arg-type]
        m.window_start_ns,
        m.window_end_ns,
        tuple(_dec_mode(x) for x in m.modes),
        tuple(m.quality),
    )


def decode_alarm(data: bytes) -> AlarmMsg:
    """Parse and validate an :class:`AlarmMsg`; raises a :class:`WireError` subclass."""
    m = _parse("Alarm", data)
    if m.level not in _LEVEL_FROM_WIRE:
        raise WireValueError(f"alarm level {m.level} is not one of {_LEVEL_FROM_WIRE}")
    return AlarmMsg(
        m.run_id,
        m.seq,
        m.time_ns,
        _LEVEL_FROM_WIRE[m.level],  # type: ignore[arg-type]
        m.kind,
        m.mode or None,
        m.airspeed_eas_m_s,
        m.message,
        m.evidence_json,
        tuple(m.quality),
    )


def decode_status(data: bytes) -> StatusMsg:
    """Parse and validate a :class:`StatusMsg`; raises a :class:`WireError` subclass."""
    m = _parse("Status", data)
    return StatusMsg(m.run_id, m.seq, m.time_ns, m.payload_json)


DECODERS: dict[str, Callable[[bytes], WireValue]] = {
    schemas.full_name("AccelBlock"): decode_accel,
    schemas.full_name("FlightState"): decode_flight,
    schemas.full_name("Estimate"): decode_estimate,
    schemas.full_name("Alarm"): decode_alarm,
    schemas.full_name("Status"): decode_status,
}


def decode(schema: str, data: bytes) -> WireValue:
    """Decode ``data`` by fully qualified schema name (as recorded in MCAP or a zenoh encoding)."""
    try:
        decoder = DECODERS[schema]
    except KeyError:
        raise WireVersionError(
            f"unknown schema {schema!r}; this build decodes {sorted(DECODERS)}"
        ) from None
    return decoder(data)


# ---------------------------------------------------------------------------------------------
# key expressions

Stream: TypeAlias = Literal["accel", "flight", "estimate", "alarm", "status"]
STREAMS: tuple[Stream, ...] = ("accel", "flight", "estimate", "alarm", "status")
STREAM_TYPES: dict[Stream, type] = {
    "accel": AccelBlock,
    "flight": FlightState,
    "estimate": EstimateMsg,
    "alarm": AlarmMsg,
    "status": StatusMsg,
}
_CHUNK = re.compile(r"[A-Za-z0-9_.\-]+")


@dataclass(frozen=True, slots=True)
class Keys:
    """The zenoh key expressions (and MCAP topics) of one aircraft.

    ``Keys("flutterwatch", "bah").accel == "flutterwatch/bah/accel"``. The prefix is one or more
    ``/``-separated chunks and the aircraft one chunk, each of ``A-Z a-z 0-9 _ . -`` (no wildcards,
    no ``$``, no empty chunks).
    """

    prefix: str = "flutterwatch"
    aircraft: str = "default"

    def __post_init__(self) -> None:
        from flutterwatch.service.errors import ConfigError

        for what, text, multi in (
            ("prefix", self.prefix, True),
            ("aircraft", self.aircraft, False),
        ):
            if not isinstance(text, str):
                raise ConfigError(f"key {what} must be a string, got {type(text).__name__}")
            chunks = text.split("/") if multi else [text]
            if not all(_CHUNK.fullmatch(c) for c in chunks):
                raise ConfigError(
                    f"key {what} {text!r} must be {'/-separated chunks ' if multi else ''}"
                    "of letters, digits, '_', '.', '-' (no wildcards, no empty chunks)"
                )

    def key(self, stream: Stream) -> str:
        """The key expression of ``stream``."""
        if stream not in STREAMS:
            from flutterwatch.service.errors import ConfigError

            raise ConfigError(f"stream {stream!r} must be one of {STREAMS}")
        return f"{self.prefix}/{self.aircraft}/{stream}"

    @property
    def accel(self) -> str:
        return self.key("accel")

    @property
    def flight(self) -> str:
        return self.key("flight")

    @property
    def estimate(self) -> str:
        return self.key("estimate")

    @property
    def alarm(self) -> str:
        return self.key("alarm")

    @property
    def status(self) -> str:
        return self.key("status")

    @property
    def decision(self) -> str:
        """The monitor's go / no-go after each test point (a JSON :class:`StatusMsg`)."""
        return f"{self.prefix}/{self.aircraft}/decision"

    @property
    def model_update(self) -> str:
        """The monitor's updated flutter speed after each test point (a JSON :class:`StatusMsg`)."""
        return f"{self.prefix}/{self.aircraft}/model_update"

    @property
    def all(self) -> str:
        """Key expression matching every stream of this aircraft."""
        return f"{self.prefix}/{self.aircraft}/*"

    def stream_of(self, key: str) -> Stream | None:
        """The stream a concrete key belongs to, or None if it is not one of ours."""
        head, _, tail = str(key).rpartition("/")
        if head == f"{self.prefix}/{self.aircraft}" and tail in STREAMS:
            return tail  # type: ignore[return-value]
        return None
