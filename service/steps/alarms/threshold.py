"""Damping below a minimum.

MIL-A-8870C [1, Sec. 3.1.1] requires the damping coefficient g of every critical mode to be at
least 0.03 at speeds up to V_L (the limit speed); for light damping ``g = 2 zeta``, so the default
threshold is ``zeta_min = 0.015``. With the estimate's sigma:

- caution: ``zeta < zeta_min``
- warning: ``zeta + k sigma < zeta_min`` (below the minimum with confidence; default k = 2)

[1] MIL-A-8870C, Military Specification: Airplane Strength and Rigidity, Vibration, Flutter, and
    Divergence, US Department of Defense, 1993.
"""

from __future__ import annotations

from flutterwatch.service.config import QualityConfig, ThresholdConfig
from flutterwatch.service.steps.alarms.types import (
    Alarm,
    AlarmLevel,
    Assessment,
    ModePoint,
    fnum,
    sigma_missing,
)


def point_quality(p: ModePoint, quality: QualityConfig) -> list[str]:
    """Flags of one estimate: its own, plus large_sigma / low_mac / unmatched_mode."""
    flags = list(p.quality)
    if p.damping_ratio_std > quality.large_damping_sigma:
        flags.append("large_sigma")
    if p.mode is None:
        flags.append("unmatched_mode")
    elif p.mac is not None and p.mac < quality.mac_min:
        flags.append("low_mac")
    return flags


def check_threshold(
    point: ModePoint, config: ThresholdConfig, quality: QualityConfig
) -> Assessment:
    """Assess one estimate's damping against ``config.damping_ratio_min``."""
    z, s, zmin, k = (
        point.damping_ratio,
        point.damping_ratio_std,
        config.damping_ratio_min,
        config.k_sigma,
    )
    evidence: dict[str, object] = {
        "damping_ratio": fnum(z),
        "damping_ratio_std": fnum(s),
        "damping_ratio_min": zmin,
        "k_sigma": k,
        "upper_bound": fnum(z + k * s),
        "frequency_hz": fnum(point.frequency_hz),
    }
    unknown = sigma_missing(point)  # no sigma: below the minimum, but not "confidently"
    if unknown:
        evidence["damping_ratio_std"] = None
        evidence["upper_bound"] = None
    level: AlarmLevel | None = None
    if not unknown and z + k * s < zmin:
        level = "warning"
    elif z < zmin:
        level = "caution"
    alarm = None
    if level is not None:
        name = (
            f"mode {point.mode}"
            if point.mode is not None
            else f"unmatched mode at {point.frequency_hz:.2f} Hz"
        )
        bound = "confidently " if level == "warning" else ""
        alarm = Alarm(
            level=level,
            kind="threshold",
            mode=point.mode,
            airspeed_eas_m_s=point.airspeed_eas_m_s,
            time_ns=point.time_ns,
            message=(
                f"{name}: damping "
                + (
                    f"{100 * z:.2f} % (sigma unknown)"
                    if unknown
                    else f"{100 * z:.2f} ± {100 * s:.2f} %"
                )
                + f" is {bound}below the minimum {100 * zmin:g} % "
                f"at {point.airspeed_eas_m_s:.1f} m/s EAS"
            ),
            evidence=evidence,
            quality=tuple(dict.fromkeys(point_quality(point, quality))),
            unmatched_hz=point.frequency_hz if point.mode is None else None,
        )
    return Assessment(
        "threshold",
        point.mode,
        alarm,
        evidence,
        unmatched_hz=point.frequency_hz if point.mode is None else None,
    )
