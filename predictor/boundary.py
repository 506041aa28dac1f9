"""Flutter boundary: the loci at several densities (altitudes) and their flutter and divergence
speeds, as true and equivalent airspeeds.

Each density is an independent loci computation (:func:`flutterwatch.predictor.loci.compute_loci` or
:func:`flutterwatch.predictor.pk.pk_loci`) on the same TAS grid. EAS = TAS sqrt(rho / rho_SL), with rho_SL the
ISA sea-level density in the model's units (flutterwatch.predictor.atmosphere). The altitude of a density is
its ISA altitude.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from flutterwatch.predictor import atmosphere
from flutterwatch.predictor.eigen import Method
from flutterwatch.predictor.errors import ConfigError
from flutterwatch.predictor.loci import Crossing, Divergence, Loci, compute_loci
from flutterwatch.predictor.model import Model


@dataclass(frozen=True, slots=True)
class BoundaryPoint:
    """Flutter and divergence at one density (model units); speeds are TAS in model units."""

    density: float
    altitude_m: float  # ISA altitude of the density (NaN outside -2 .. 20 km)
    eas_factor: float  # EAS = TAS * eas_factor = TAS sqrt(density / rho_SL)
    flutter: tuple[Crossing, ...]
    divergence: tuple[Divergence, ...]
    mach: float = math.nan  # Mach of the tabulated C(k) whose Wagner fit was used (NaN: no tables)
    flutter_mach: float = (
        math.nan
    )  # Mach number of the lowest flutter point (NaN: no tables or no flutter)

    @property
    def first_flutter(self) -> Crossing | None:
        return min(self.flutter, key=lambda c: c.speed) if self.flutter else None

    @property
    def first_divergence(self) -> Divergence | None:
        return min(self.divergence, key=lambda d: d.speed) if self.divergence else None


@dataclass(frozen=True, slots=True)
class FlutterBoundary:
    """Loci and events per density, in the order the densities were given."""

    points: tuple[BoundaryPoint, ...]
    loci: tuple[Loci, ...]
    sea_level_density: float  # ISA sea-level density in model units

    @property
    def densities(self) -> np.ndarray:
        return np.array([p.density for p in self.points])

    @property
    def altitudes_m(self) -> np.ndarray:
        return np.array([p.altitude_m for p in self.points])

    def flutter_tas(self) -> np.ndarray:
        """Lowest flutter speed (TAS, model units) per density; NaN where none in the range."""
        return np.array(
            [p.first_flutter.speed if p.first_flutter else math.nan for p in self.points]
        )

    def flutter_eas(self) -> np.ndarray:
        return self.flutter_tas() * np.array([p.eas_factor for p in self.points])

    def divergence_tas(self) -> np.ndarray:
        return np.array(
            [p.first_divergence.speed if p.first_divergence else math.nan for p in self.points]
        )

    def divergence_eas(self) -> np.ndarray:
        return self.divergence_tas() * np.array([p.eas_factor for p in self.points])

    def nearest_to(self, density: float) -> int:
        """Index of the point whose density is nearest ``density``."""
        return int(np.argmin(np.abs(self.densities - density)))


def densities_from_altitudes(model: Model, altitudes_m: np.ndarray) -> np.ndarray:
    """ISA densities of ``altitudes_m`` [m] in the model's density unit."""
    return (
        np.atleast_1d(atmosphere.density_kg_m3(np.asarray(altitudes_m, float)))
        / model.units.density_kg_m3
    )


def sea_level_density(model: Model) -> float:
    """ISA sea-level density (1.225 kg/m^3) in the model's density unit."""
    return atmosphere.RHO0_KG_M3 / model.units.density_kg_m3


def envelope_top_speed(model: Model, envelope, density: float) -> float:
    """The flight envelope's highest EAS as true airspeed at ``density`` (model units)."""
    return float(np.max(envelope.max_eas)) * math.sqrt(sea_level_density(model) / density)


def _altitude(model: Model, density: float) -> float:
    try:
        return float(atmosphere.altitude_from_density(density * model.units.density_kg_m3))
    except ConfigError:
        return math.nan


def flutter_boundary(
    model: Model,
    speeds: np.ndarray,
    densities: np.ndarray,
    method: Literal["transient", "pk"] = "transient",
    n_modes: int | None = None,
    eigen: Method = "auto",
    progress: Callable[[int, int], None] | None = None,
) -> FlutterBoundary:
    """Loci at every density of ``densities`` (model units, > 0) on the TAS grid ``speeds``.

    ``progress(done, total)`` is called after each density.
    """
    rhos = np.atleast_1d(np.asarray(densities, float))
    if rhos.size < 1 or not np.all(np.isfinite(rhos)) or np.any(rhos <= 0):
        raise ConfigError(f"densities must be finite and > 0, got {rhos.tolist()}")
    if np.unique(rhos).size != rhos.size:
        raise ConfigError(f"densities must be distinct, got {rhos.tolist()}")
    rho_sl = sea_level_density(model)
    loci, points = [], []
    for k, rho in enumerate(rhos):
        lo, mach, m_f = matched_loci(model, speeds, float(rho), method, n_modes, eigen)
        loci.append(lo)
        points.append(
            BoundaryPoint(
                float(rho),
                _altitude(model, float(rho)),
                math.sqrt(rho / rho_sl),
                lo.flutter,
                lo.divergence,
                mach,
                m_f,
            )
        )
        if progress:
            progress(k + 1, rhos.size)
    return FlutterBoundary(tuple(points), tuple(loci), rho_sl)


MAX_MATCH_ITERATIONS = 4


def matched_loci(
    model: Model,
    speeds: np.ndarray,
    density: float,
    method: Literal["transient", "pk"] = "transient",
    n_modes: int | None = None,
    eigen: Method = "auto",
) -> tuple[Loci, float, float]:
    """Loci at one density; with per-Mach C(k) tables (``wagner.by_mach``), matched in Mach.

    The Wagner fit is that of the tabulated Mach number nearest the Mach number of the lowest
    flutter point, M_F = V_F / a(h), a the ISA speed of sound at the density's altitude: start
    from the lowest tabulated Mach, recompute until the selection repeats (at most
    MAX_MATCH_ITERATIONS loci; a matched-point analysis). (p-k uses the exact incompressible
    Theodorsen function: no tables.) Returns (loci, Mach of the fit used, flutter Mach);
    both Mach numbers are NaN without tables, the flutter Mach also without flutter.
    """

    def solve(m: Model) -> Loci:
        if method == "pk":
            from flutterwatch.predictor.pk import pk_loci

            return pk_loci(m, speeds, density=density, n_modes=n_modes)
        return compute_loci(m, speeds, density=density, method=eigen, n_modes=n_modes)

    if not model.wagner_by_mach or method == "pk":
        return solve(model), math.nan, math.nan
    h = _altitude(model, density)
    if not math.isfinite(h):
        raise ConfigError(
            f"density {density:g} has no standard-atmosphere altitude: cannot select C(k) by Mach"
        )
    a = float(atmosphere.speed_of_sound_m_s(h)) / model.units.speed_m_s  # model speed units
    current, mach = model.with_wagner_for_mach(model.wagner_by_mach[0][0])
    seen: set[float] = set()
    for i in range(MAX_MATCH_ITERATIONS):
        lo, used = solve(current), mach
        seen.add(used)
        if not lo.flutter:
            return lo, used, math.nan
        m_f = min(c.speed for c in lo.flutter) / a
        current, mach = model.with_wagner_for_mach(m_f)
        if mach in seen or i == MAX_MATCH_ITERATIONS - 1:  # the selection repeats (or a cycle)
            return lo, used, m_f
    raise AssertionError("unreachable")  # the loop always returns
