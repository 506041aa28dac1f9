"""Test-point schedule of a simulated flight flutter test, parsed from a JSON-able dict.

A schedule is a list of test points flown in order: at each, steady flight at ``airspeed`` (and
``density``) for ``dwell_s`` seconds with its exciters; between consecutive points a linear
acceleration lasting ``acceleration_s`` seconds, simulated as ``transition_steps`` equal
sub-segments at the sub-segment mid-point speeds (exciters off, turbulence on).

Dict form (units: the model's consistent set for airspeed [length/time], density
[mass/length^3], forces, gust velocity and scale length; seconds and Hz for time and frequency)::

    {
      "acceleration_s": 10.0,                 # optional, default 10
      "transition_steps": 5,                  # optional, default 5
      "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},   # or null
      "truth": {"stiffness_scale": 1.0, "mass_scale": 1.0,                         # optional
                "damping_scale": 1.0, "added_damping_ratio": 0.0},
      "points": [
        {"airspeed": 400.0, "dwell_s": 60.0, "density": null, "name": "TP1",
         "excitation": {"kind": "sweep", "at": ["s5_h3"], "f0_hz": 1.0, "f1_hz": 15.0,
                        "duration_s": 30.0, "amplitude": 200.0, "spacing": "log"}},
        {"airspeed": 500.0, "dwell_s": 40.0,
         "excitation": [{"kind": "dwell", "at": ["s5_h1", "s5_h3"], "gains": [1, -1],
                         "frequency_hz": 3.6, "dwell_s": 10.0, "amplitude": 100.0}]}
      ]
    }

Excitation kinds and their keys (besides ``kind``, ``at``, optional ``gains`` and ``start_s``):
``sweep`` (f0_hz, f1_hz, duration_s, amplitude, spacing), ``dwell`` (frequency_hz, dwell_s,
amplitude), ``stick_rap`` (amplitude, width_s), ``burst_random`` (rms, f_low_hz, f_high_hz,
period_s, on_fraction, seed, n_bursts), ``none``.  Unknown keys are errors (they are usually typos).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from flutterwatch.predictor.deviation import TruthDeviation
from flutterwatch.predictor.errors import ConfigError, FlutterWatchError
from flutterwatch.simulator.excitation import BurstRandom, Exciter, SineDwell, SineSweep, StickRap
from flutterwatch.simulator.turbulence import Turbulence


@dataclass(frozen=True, slots=True)
class TestPoint:
    """One steady test point.

    Attributes
    ----------
    airspeed : true airspeed [length/time], > 0
    dwell_s : time at the point [s], > 0
    exciters : exciters active during the dwell (their times from the start of the dwell)
    density : air density [mass/length^3], or None for the model's reference density
    name : label (default "TP<k>", 1-based)
    """

    __test__ = False  # not a pytest test class

    airspeed: float
    dwell_s: float
    exciters: tuple[Exciter, ...] = ()
    density: float | None = None
    name: str = ""


@dataclass(frozen=True, slots=True)
class Segment:
    """A stretch of constant simulated flight condition (see :meth:`Schedule.segments`).

    Attributes
    ----------
    point : index of the test point (for a transition: of the point being approached)
    steady : True during a dwell, False during an acceleration
    airspeed [length/time], density (None: reference), duration_s [s]
    exciters : active exciters (empty in transitions), timed from the start of the segment
    """

    point: int
    steady: bool
    airspeed: float
    density: float | None
    duration_s: float
    exciters: tuple[Exciter, ...] = ()


@dataclass(frozen=True, slots=True)
class Schedule:
    """A test-point schedule (see module docstring for the dict form)."""

    points: tuple[TestPoint, ...]
    acceleration_s: float = 10.0
    transition_steps: int = 5
    turbulence: Turbulence | None = None
    truth: TruthDeviation = field(default_factory=TruthDeviation)

    def __post_init__(self) -> None:
        if not self.points:
            raise ConfigError("schedule.points must hold at least one test point")
        _number(self.acceleration_s, "schedule.acceleration_s", minimum=0.0)
        if (
            isinstance(self.transition_steps, bool)
            or not isinstance(self.transition_steps, int)
            or self.transition_steps < 1
        ):
            raise ConfigError(
                f"schedule.transition_steps must be an integer >= 1, got {self.transition_steps!r}"
            )
        given = [p.density is not None for p in self.points]
        if any(given) and not all(given) and self.acceleration_s > 0:
            raise ConfigError(
                "schedule.points: give density on every test point or on none (the acceleration "
                "between points interpolates density and cannot reach the model's reference value)"
            )

    @property
    def duration_s(self) -> float:
        """Total flight time [s]."""
        return sum(p.dwell_s for p in self.points) + self.acceleration_s * (len(self.points) - 1)

    def segments(self) -> tuple[Segment, ...]:
        """The run as constant-condition segments: dwell, transition steps, dwell, ..."""
        out: list[Segment] = []
        for k, p in enumerate(self.points):
            if k > 0 and self.acceleration_s > 0:
                prev = self.points[k - 1]
                n = self.transition_steps
                for j in range(n):
                    f = (j + 0.5) / n
                    v = prev.airspeed + f * (p.airspeed - prev.airspeed)
                    rho = None
                    if prev.density is not None and p.density is not None:
                        rho = prev.density + f * (p.density - prev.density)
                    out.append(Segment(k, False, v, rho, self.acceleration_s / n))
            out.append(Segment(k, True, p.airspeed, p.density, p.dwell_s, p.exciters))
        return tuple(out)

    def point_names(self) -> tuple[str, ...]:
        return tuple(p.name or f"TP{k + 1}" for k, p in enumerate(self.points))


# --------------------------------------------------------------------------- parsing

_SIGNAL_KEYS: dict[str, tuple[type, dict[str, str]]] = {
    # kind -> (class, {dict key: field name})
    "sweep": (
        SineSweep,
        {
            "f0_hz": "f0_hz",
            "f1_hz": "f1_hz",
            "duration_s": "duration_s",
            "amplitude": "amplitude",
            "spacing": "spacing",
            "start_s": "start_s",
        },
    ),
    "dwell": (
        SineDwell,
        {
            "frequency_hz": "frequency_hz",
            "dwell_s": "dwell_s",
            "amplitude": "amplitude",
            "start_s": "start_s",
        },
    ),
    "stick_rap": (StickRap, {"amplitude": "amplitude", "width_s": "width_s", "start_s": "start_s"}),
    "burst_random": (
        BurstRandom,
        {
            "rms": "rms",
            "f_low_hz": "f_low_hz",
            "f_high_hz": "f_high_hz",
            "period_s": "period_s",
            "on_fraction": "on_fraction",
            "seed": "seed",
            "start_s": "start_s",
            "n_bursts": "n_bursts",
        },
    ),
}
_KIND_OF = {
    SineSweep: "sweep",
    SineDwell: "dwell",
    StickRap: "stick_rap",
    BurstRandom: "burst_random",
}
_STRING_FIELDS = {"spacing"}
_INT_FIELDS = {"seed", "n_bursts"}


def _number(
    value: Any,
    where: str,
    *,
    minimum: float | None = None,
    strict: bool = False,
    allow_none: bool = False,
) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ConfigError(f"{where} must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
    return float(value)


def _mapping(value: Any, where: str, allowed: set[str], required: set[str]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be an object (dict), got {type(value).__name__}")
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(required - set(value))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {missing}")
    return value


def _exciter(spec: Any, where: str) -> Exciter | None:
    if not isinstance(spec, dict) or "kind" not in spec:
        raise ConfigError(f"{where} must be an object with a 'kind', got {spec!r}")
    kind = spec["kind"]
    if kind == "none":
        _mapping(spec, where, {"kind"}, {"kind"})
        return None
    if kind not in _SIGNAL_KEYS:
        raise ConfigError(
            f"{where}.kind must be one of {sorted([*_SIGNAL_KEYS, 'none'])}, got {kind!r}"
        )
    cls, keys = _SIGNAL_KEYS[kind]
    defaults = {f.name for f in fields(cls) if f.default is not MISSING}
    required = {k for k, f in keys.items() if f not in defaults}
    _mapping(spec, where, {"kind", "at", "gains", *keys}, {"kind", "at", *required})
    kwargs: dict[str, Any] = {}
    for key, fname in keys.items():
        if key not in spec:
            continue
        v = spec[key]
        if fname in _STRING_FIELDS:
            if not isinstance(v, str):
                raise ConfigError(f"{where}.{key} must be a string, got {v!r}")
        elif fname in _INT_FIELDS:
            if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
                raise ConfigError(f"{where}.{key} must be an integer, got {v!r}")
        else:
            v = _number(v, f"{where}.{key}")
        kwargs[fname] = v
    at = spec["at"]
    if isinstance(at, str):
        at = [at]
    if not isinstance(at, list) or not at or not all(isinstance(a, str) for a in at):
        raise ConfigError(
            f"{where}.at must be a non-empty list of control-point labels, got {at!r}"
        )
    gains = spec.get("gains", [])
    if not isinstance(gains, list):
        raise ConfigError(f"{where}.gains must be a list of numbers, got {gains!r}")
    gains = [_number(g, f"{where}.gains[{i}]") for i, g in enumerate(gains)]
    try:
        return Exciter(cls(**kwargs), tuple(at), tuple(gains))  # type: ignore[arg-type]
    except FlutterWatchError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _point(spec: Any, where: str) -> TestPoint:
    _mapping(
        spec,
        where,
        {"airspeed", "dwell_s", "density", "name", "excitation"},
        {"airspeed", "dwell_s"},
    )
    v = _number(spec["airspeed"], f"{where}.airspeed", minimum=0.0, strict=True)
    dwell = _number(spec["dwell_s"], f"{where}.dwell_s", minimum=0.0, strict=True)
    rho = _number(
        spec.get("density"), f"{where}.density", minimum=0.0, strict=True, allow_none=True
    )
    name = spec.get("name", "")
    if not isinstance(name, str):
        raise ConfigError(f"{where}.name must be a string, got {name!r}")
    exc = spec.get("excitation")
    if exc is None:
        specs: list[Any] = []
    elif isinstance(exc, list):
        specs = exc
    else:
        specs = [exc]
    exciters = []
    for i, s in enumerate(specs):
        e = _exciter(s, f"{where}.excitation" + (f"[{i}]" if isinstance(exc, list) else ""))
        if e is not None:
            exciters.append(e)
    return TestPoint(float(v), float(dwell), tuple(exciters), rho, name)  # type: ignore[arg-type]


def schedule_from_dict(spec: Any) -> Schedule:
    """Validate and build a :class:`Schedule` from its dict form.

    Raises
    ------
    ConfigError naming the offending path (e.g. ``schedule.points[2].dwell_s``) and constraint.
    """
    where = "schedule"
    _mapping(
        spec,
        where,
        {"points", "acceleration_s", "transition_steps", "turbulence", "truth"},
        {"points"},
    )
    pts = spec["points"]
    if not isinstance(pts, list) or not pts:
        raise ConfigError(f"{where}.points must be a non-empty list, got {pts!r}")
    points = tuple(_point(p, f"{where}.points[{i}]") for i, p in enumerate(pts))
    acc = _number(spec.get("acceleration_s", 10.0), f"{where}.acceleration_s", minimum=0.0)
    steps = spec.get("transition_steps", 5)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"{where}.transition_steps must be an integer >= 1, got {steps!r}")
    turb = spec.get("turbulence")
    turbulence = None
    if turb is not None:
        w = f"{where}.turbulence"
        _mapping(turb, w, {"kind", "sigma_w", "scale_length"}, {"kind", "sigma_w", "scale_length"})
        sig = _number(turb["sigma_w"], f"{w}.sigma_w", minimum=0.0)
        L = _number(turb["scale_length"], f"{w}.scale_length", minimum=0.0, strict=True)
        try:
            turbulence = Turbulence(turb["kind"], sig, L)  # type: ignore[arg-type]
        except FlutterWatchError as exc:
            raise ConfigError(f"{w}: {exc}") from None
    tr = spec.get("truth", {})
    allowed = {f.name for f in fields(TruthDeviation)}
    _mapping(tr, f"{where}.truth", allowed, set())
    truth = TruthDeviation(**{k: float(_number(v, f"{where}.truth.{k}")) for k, v in tr.items()})  # type: ignore[arg-type]
    names = [p.name for p in points if p.name]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{where}.points: duplicate test-point names {dup}")
    return Schedule(points, float(acc), steps, turbulence, truth)  # type: ignore[arg-type]


def schedule_to_dict(schedule: Schedule) -> dict[str, Any]:
    """The dict form of a schedule (inverse of :func:`schedule_from_dict`)."""

    def exciter(e: Exciter) -> dict[str, Any]:
        kind = _KIND_OF[type(e.signal)]
        d: dict[str, Any] = {"kind": kind, "at": list(e.at)}
        if e.gains:
            d["gains"] = list(e.gains)
        for key, fname in _SIGNAL_KEYS[kind][1].items():
            d[key] = getattr(e.signal, fname)
        return d

    out: dict[str, Any] = {
        "acceleration_s": schedule.acceleration_s,
        "transition_steps": schedule.transition_steps,
        "turbulence": None
        if schedule.turbulence is None
        else {
            "kind": schedule.turbulence.kind,
            "sigma_w": schedule.turbulence.sigma_w,
            "scale_length": schedule.turbulence.scale_length,
        },
        "truth": {f.name: getattr(schedule.truth, f.name) for f in fields(TruthDeviation)},
        "points": [],
    }
    for p in schedule.points:
        d: dict[str, Any] = {"airspeed": p.airspeed, "dwell_s": p.dwell_s}
        if p.density is not None:
            d["density"] = p.density
        if p.name:
            d["name"] = p.name
        if p.exciters:
            d["excitation"] = [exciter(e) for e in p.exciters]
        out["points"].append(d)
    return out
