"""How numbers are shown to people: damping in % of critical, airspeeds in a chosen unit, Hz with rad/s.

Machine files (wire, MCAP, report.json, loci.json) keep SI values and fractions and say so in
their ``units``; everything a person reads (console lines, summary and tables, plots, alarm
texts) uses these helpers. The airspeed unit is a process-wide display preference, set once by
the command line's ``--units si|knots|ft/s`` (:func:`set_speed_unit`), like numpy's print options;
values never change, only their printing.
"""

from __future__ import annotations

import math
from typing import Literal

from flutterwatch.service.errors import ConfigError

SpeedUnit = Literal["si", "knots", "ft/s"]
SPEED_UNITS: tuple[str, ...] = ("si", "knots", "ft/s")
# exact by definition: 1 kn = 1852 m / 3600 s, 1 ft = 0.3048 m
_PER_M_S = {"si": 1.0, "knots": 3600.0 / 1852.0, "ft/s": 1.0 / 0.3048}
_LABEL = {"si": "m/s", "knots": "kn", "ft/s": "ft/s"}

_speed_unit: str = "si"


def set_speed_unit(unit: str) -> None:
    """The airspeed unit of everything printed from now on (``si`` = m/s, ``knots``, ``ft/s``)."""
    global _speed_unit
    if unit not in _PER_M_S:
        raise ConfigError(f"--units {unit!r}: choose one of {', '.join(SPEED_UNITS)}")
    _speed_unit = unit


def speed_unit() -> str:
    return _speed_unit


def speed_label(unit: str | None = None) -> str:
    """``m/s``, ``kn`` or ``ft/s``."""
    return _LABEL[unit or _speed_unit]


def to_display(v_m_s: float, unit: str | None = None) -> float:
    """An airspeed [m/s] in the display unit."""
    return float(v_m_s) * _PER_M_S[unit or _speed_unit]


def speed(v_m_s: float | None, digits: int = 1, unit: str | None = None, eas: bool = True) -> str:
    """``182.9 m/s EAS`` (or ``355.6 kn EAS``, ``600.1 ft/s EAS``); ``-`` for None."""
    if v_m_s is None or not math.isfinite(v_m_s):
        return "-"
    return f"{to_display(v_m_s, unit):.{digits}f} {speed_label(unit)}" + (" EAS" if eas else "")


def pct(ratio: float | None, digits: int = 2) -> str:
    """A damping ratio (fraction of critical) as ``2.99 %``; ``-`` for None."""
    if ratio is None or not math.isfinite(ratio):
        return "-"
    return f"{100.0 * ratio:.{digits}f} %"


def pct_pm(ratio: float, std: float | None, digits: int = 2) -> str:
    """``2.99 ± 0.80 %`` (``± ?`` when the sigma is unknown)."""
    s = "?" if std is None or not math.isfinite(std) else f"{100.0 * std:.{digits}f}"
    return f"{100.0 * ratio:.{digits}f} ± {s} %"


def hz_rad(f_hz: float, digits: int = 2) -> str:
    """``3.40 Hz (21.36 rad/s)``: Hz with rad/s beside it."""
    return f"{f_hz:.{digits}f} Hz ({2 * math.pi * f_hz:.{digits}f} rad/s)"
