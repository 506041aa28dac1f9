"""After each test point: go / no-go for the next planned point, and the flutter-speed estimates.

For every **watched** mode (the modes with a predicted flutter in the loci, the modes with an
active alarm, and, without loci, every mode identified so far) the decision is

* **no-go** when a warning-level alarm on the mode is active (threshold, trend, flutter margin or
  deviation: e.g. the damping trend reaches zero before the check speed);
* **hold** (review before going on) when a caution-level alarm on it is active, when the mode was
  not identified at this test point, or when its damping estimate is too uncertain to clear the
  next point (its lower 2-sigma bound not above zero: the data cannot tell it is damped);
* **go** otherwise,

and the test point's decision is the worst of its modes' (no modes watched: hold). The check speed
is the next planned point's EAS plus the 15 % margin (``trend.margin_fraction``), as for the trend
alarm. The evidence for each mode: the damping extrapolated by the trend fit to the check speed
and its lower ``z`` sigma bound, the Zimmerman-Weissenburger margin and its extrapolated flutter
speed, the alarms active on it.

The same assessments give the **flutter-speed estimates** the data alone support (each with its
sigma, per mode and method): ``damping_trend`` (the fitted damping's zero crossing) and
``flutter_margin`` (the margin's extrapolation to F = 0, attributed to the pair's first mode).
Assessments that could not apply (a flutter partner that cannot be identified, the minimum
damping for a mode the loci predict below it and not falling) become **notes**.

Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from flutterwatch.service.config import AlarmConfig
from flutterwatch.service.steps.alarms.types import (
    LEVEL_RANK,
    Alarm,
    Assessment,
    ModePoint,
    check_speed,
    sigma_missing,
)

Decision = Literal["go", "hold", "no-go"]
DECISION_RANK: Mapping[str, int] = {"go": 0, "hold": 1, "no-go": 2}
FlutterMethod = Literal["damping_trend", "flutter_margin", "discrete_margin"]


@dataclass(frozen=True, slots=True)
class FlutterEstimate:
    """A flutter speed extrapolated from the measurements by one method [m/s EAS]."""

    mode: int
    method: FlutterMethod
    flutter_speed_eas_m_s: float
    flutter_speed_std_eas_m_s: float | None
    pair: tuple[int, int] | None = None


@dataclass(frozen=True, slots=True)
class ModeDecision:
    """One watched mode's verdict on the next test point, with its evidence."""

    mode: int
    decision: Decision
    reasons: tuple[str, ...]
    evidence: dict[str, Any] = field(default_factory=dict, hash=False)


@dataclass(frozen=True, slots=True)
class NextPointDecision:
    """The verdict after a test point (see the module docstring)."""

    decision: Decision
    next_eas_m_s: float | None
    check_eas_m_s: float
    modes: tuple[ModeDecision, ...]
    flutter_estimates: tuple[FlutterEstimate, ...]
    notes: tuple[str, ...]
    note_keys: tuple[str, ...] = ()  # what each note is about (e.g. "flutter_margin:2-1"), to
    # say it once however its figures change from one test point to the next


def _fin(x: object) -> float | None:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


def _concerns(alarm: Alarm, mode: int) -> bool:
    m = alarm.mode
    return m == mode or (isinstance(m, tuple) and mode in m)


def flutter_estimates(assessments: Iterable[Assessment]) -> tuple[FlutterEstimate, ...]:
    """The data-only flutter-speed extrapolations among a test point's assessments."""
    out = []
    for a in assessments:
        ev = a.evidence
        if a.kind == "trend" and isinstance(a.mode, int):
            v = _fin(ev.get("zero_crossing_eas_m_s"))
            if v is not None:
                out.append(
                    FlutterEstimate(
                        a.mode, "damping_trend", v, _fin(ev.get("zero_crossing_eas_std_m_s"))
                    )
                )
        elif a.kind == "discrete_margin" and isinstance(a.mode, int):
            v = _fin(ev.get("flutter_eas_m_s"))
            if v is not None:
                out.append(
                    FlutterEstimate(
                        a.mode, "discrete_margin", v, _fin(ev.get("flutter_eas_std_m_s"))
                    )
                )
        elif a.kind == "flutter_margin" and isinstance(a.mode, tuple) and ev.get("applicable"):
            v = _fin(ev.get("flutter_eas_m_s"))
            if v is not None:
                out.append(
                    FlutterEstimate(
                        int(a.mode[0]),
                        "flutter_margin",
                        v,
                        _fin(ev.get("flutter_eas_std_m_s")),
                        (int(a.mode[0]), int(a.mode[1])),
                    )
                )
    return tuple(out)


def decide_next_point(
    points: Sequence[ModePoint],
    assessments: Sequence[Assessment],
    active: Iterable[Alarm],
    watched: Iterable[int],
    config: AlarmConfig,
    last_eas_m_s: float,
    next_eas_m_s: float | None,
) -> NextPointDecision:
    """The go / no-go after a test point.

    Parameters
    ----------
    points : the test point's identified modes (:func:`~flutterwatch.service.steps.alarms.types.mode_points`)
    assessments : the alarm checks evaluated on it (``MonitorUpdate.assessments``)
    active : the latched alarms after it
    watched : mode numbers to decide on (besides those with an active alarm)
    last_eas_m_s, next_eas_m_s : this test point's and the next planned one's EAS [m/s]
    """
    active = tuple(active)
    modes = set(watched) | {
        m
        for a in active
        for m in (
            (a.mode,) if isinstance(a.mode, int) else a.mode if isinstance(a.mode, tuple) else ()
        )
    }
    check = check_speed(config.trend.margin_fraction, last_eas_m_s, next_eas_m_s)
    present = {p.mode: p for p in points if p.mode is not None}
    trend = {a.mode: a for a in assessments if a.kind == "trend"}
    margins = [a for a in assessments if a.kind == "flutter_margin"]
    out = []
    for m in sorted(modes):
        found: list[tuple[Decision, str]] = []  # (verdict, why) of each finding
        evidence: dict[str, Any] = {}
        for a in sorted((a for a in active if _concerns(a, m)), key=lambda a: -LEVEL_RANK[a.level]):
            found.append(
                ("no-go" if a.level == "warning" else "hold", f"{a.level} {a.kind}: {a.message}")
            )
        p = present.get(m)
        if p is None:
            found.append(("hold", f"mode {m} was not identified at this test point"))
        elif sigma_missing(p):  # e.g. ERA from one decay: how sure is unknown
            evidence["damping_ratio"] = p.damping_ratio
            evidence["damping_ratio_std"] = None
            found.append(
                (
                    "hold",
                    f"mode {m}: damping {100 * p.damping_ratio:.2f} % has no standard deviation "
                    f"(its only estimate, {', '.join(p.quality) or 'no flags'}): not confidently "
                    "positive",
                )
            )
        else:
            evidence["damping_ratio"] = p.damping_ratio
            evidence["damping_ratio_std"] = p.damping_ratio_std
            z_low = p.damping_ratio - config.trend.z * p.damping_ratio_std
            if z_low <= 0:
                why = (
                    f"mode {m}: damping {100 * p.damping_ratio:.2f} % +- "
                    f"{100 * p.damping_ratio_std:.2f} % is not confidently positive (its "
                    f"{config.trend.z:g}-sigma lower bound {100 * z_low:.2f} %)"
                )
                found.append(("hold", why))
        t = trend.get(m)
        if t is not None:
            z, s = (
                _fin(t.evidence.get("damping_at_check")),
                _fin(t.evidence.get("damping_at_check_std")),
            )
            evidence["damping_at_check"] = z
            evidence["damping_at_check_std"] = s
            if z is not None and s is not None:
                evidence["damping_at_check_lower"] = z - config.trend.z * s
            # the fit itself, for the plots' trend line and band (service/sinks/decision_aids.py)
            for key in ("coefficients", "coefficients_covariance", "airspeeds_eas_m_s"):
                if key in t.evidence:
                    evidence[f"trend_{key}"] = t.evidence[key]
        for dm in assessments:
            if dm.kind == "discrete_margin" and dm.mode == m:
                fs, ss = dm.evidence.get("margins"), dm.evidence.get("margin_stds")
                if isinstance(fs, list) and fs and isinstance(ss, list):
                    evidence["discrete_margin"] = fs[-1]
                    evidence["discrete_margin_std"] = ss[-1]
                    evidence["discrete_margin_eas_m_s"] = _fin(dm.evidence.get("flutter_eas_m_s"))
        for zw in margins:
            if isinstance(zw.mode, tuple) and m in zw.mode:
                ev = zw.evidence
                if ev.get("applicable"):
                    fs, ss, qs = (
                        ev.get(k) for k in ("margins", "margin_stds", "dynamic_pressures_pa")
                    )
                    if (
                        isinstance(fs, list)
                        and fs
                        and isinstance(ss, list)
                        and isinstance(qs, list)
                    ):
                        # the latest test point at which both modes were measured
                        evidence["flutter_margin"] = fs[-1]
                        evidence["flutter_margin_std"] = ss[-1]
                        evidence["flutter_margin_dynamic_pressure_pa"] = qs[-1]
                    evidence["flutter_margin_pair"] = list(zw.mode)
                    evidence["flutter_margin_eas_m_s"] = _fin(ev.get("flutter_eas_m_s"))
                else:
                    evidence["flutter_margin_note"] = ev.get("reason")
        decision: Decision = max((d for d, _ in found), key=DECISION_RANK.__getitem__, default="go")
        reasons = [why for _, why in found] or [f"mode {m}: no alarm, damping identified"]
        out.append(ModeDecision(m, decision, tuple(reasons), evidence))
    overall: Decision = max(
        (d.decision for d in out), key=DECISION_RANK.__getitem__, default="hold"
    )
    # what could not apply: a flutter partner that cannot be identified, a minimum damping the
    # loci predict a non-critical mode below (threshold.py, "as_predicted")
    na = [
        a
        for a in assessments
        if a.kind in ("flutter_margin", "threshold")
        and a.evidence.get("applicable") is False
        and a.evidence.get("reason")
    ]
    notes = tuple(str(a.evidence["reason"]) for a in na)
    keys = tuple(
        f"{a.kind}:{'-'.join(map(str, a.mode))}"
        if isinstance(a.mode, tuple)
        else f"{a.kind}:{a.mode}"
        for a in na
    )
    return NextPointDecision(
        overall, next_eas_m_s, check, tuple(out), flutter_estimates(assessments), notes, keys
    )


def decision_to_dict(d: NextPointDecision) -> dict[str, Any]:
    """Plain JSON data (speeds EAS [m/s], damping ratios as fractions)."""
    return {
        "decision": d.decision,
        "next_eas_m_s": d.next_eas_m_s,
        "check_eas_m_s": d.check_eas_m_s,
        "modes": [
            {"mode": m.mode, "decision": m.decision, "reasons": list(m.reasons), **m.evidence}
            for m in d.modes
        ],
        "flutter_estimates": [
            {
                "mode": f.mode,
                "method": f.method,
                "flutter_speed_eas_m_s": f.flutter_speed_eas_m_s,
                "flutter_speed_std_eas_m_s": f.flutter_speed_std_eas_m_s,
                **({"pair": list(f.pair)} if f.pair else {}),
            }
            for f in d.flutter_estimates
        ],
        "notes": list(d.notes),
    }
