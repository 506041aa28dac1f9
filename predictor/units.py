"""Declared unit systems: recognised names, SI factors and a consistency check.

Model files declare a consistent set (force = mass * length / time^2); nothing is guessed.
"""

from __future__ import annotations

from dataclasses import dataclass

from flutterwatch.predictor.errors import ModelError

LENGTH_M = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "km": 1e3, "ft": 0.3048, "in": 0.0254}
MASS_KG = {
    "kg": 1.0,
    "g": 1e-3,
    "t": 1e3,
    "tonne": 1e3,
    "slug": 14.593902937206364,
    "lbf*s^2/in": 175.12683524647636,
    "snail": 175.12683524647636,
}
FORCE_N = {"N": 1.0, "kN": 1e3, "mN": 1e-3, "lbf": 4.4482216152605, "kip": 4448.2216152605}
TIME_S = {"s": 1.0, "ms": 1e-3}


@dataclass(frozen=True, slots=True)
class Units:
    """A consistent unit set; ``*_si`` are the SI values of one unit."""

    length: str
    mass: str
    force: str
    time: str

    @property
    def length_m(self) -> float:
        return LENGTH_M[self.length]

    @property
    def time_s(self) -> float:
        return TIME_S[self.time]

    @property
    def speed_m_s(self) -> float:
        """SI value [m/s] of one model speed unit (length/time)."""
        return self.length_m / self.time_s

    @property
    def density_kg_m3(self) -> float:
        return MASS_KG[self.mass] / self.length_m**3

    def as_dict(self) -> dict[str, str]:
        return {
            "length": self.length,
            "mass": self.mass,
            "force": self.force,
            "time": self.time,
            "speed": f"{self.length}/{self.time}",
            "frequency": "rad/s" if self.time == "s" else f"rad/{self.time}",
        }


def parse_units(raw: object, where: str = "units") -> Units:
    """Validate a ``units`` object: known names and force = mass*length/time^2 (0.1 %)."""
    if not isinstance(raw, dict):
        raise ModelError(f"{where}: must be an object with length, mass, force, time")
    allowed = {"length", "mass", "force", "time", "note"}
    unknown = set(raw) - allowed
    if unknown:
        raise ModelError(f"{where}: unknown keys {sorted(unknown)}; allowed {sorted(allowed)}")
    tables = {"length": LENGTH_M, "mass": MASS_KG, "force": FORCE_N, "time": TIME_S}
    for key, table in tables.items():
        if key not in raw:
            raise ModelError(f"{where}.{key}: missing (units must be declared, never guessed)")
        if not isinstance(raw[key], str) or raw[key] not in table:
            raise ModelError(f"{where}.{key}: unknown unit {raw[key]!r}; known: {sorted(table)}")
    u = Units(raw["length"], raw["mass"], raw["force"], raw["time"])
    implied = MASS_KG[u.mass] * LENGTH_M[u.length] / TIME_S[u.time] ** 2
    if abs(FORCE_N[u.force] / implied - 1.0) > 1e-3:
        raise ModelError(
            f"{where}: inconsistent set: 1 {u.force} = {FORCE_N[u.force]:.6g} N but "
            f"1 {u.mass}*{u.length}/{u.time}^2 = {implied:.6g} N (force must be mass*length/time^2)"
        )
    return u
