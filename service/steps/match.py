"""The match step: identified modes -> predicted modes of the loci, at the data's airspeed.

A thin layer over :mod:`flutterwatch.identify.matching` (frequency proximity and MAC, one prediction
per estimate) that does the one unit conversion where loci meet measurements: loci speeds are in
the model's speed unit at the model's reference density; ``loci.speed_m_s`` converts them to m/s,
and **they are taken as equivalent airspeeds**. That is exact when the reference density is the
ISA sea-level density (1.225 kg/m^3, e.g. the BAH wing's 0.002378 slug/ft^3), where TAS = EAS;
for loci computed at another density the prediction is compared at the same EAS, i.e. at the same
dynamic pressure but another Mach/TAS, which strip theory without compressibility does not
distinguish. :func:`loci_reference_density_ratio` tells how far from sea level the loci are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.identify.matching import match_modes, predictions_at
from flutterwatch.predictor.atmosphere import RHO0_KG_M3
from flutterwatch.service.config import MatchConfig
from flutterwatch.service.errors import DataError, ModelError
from flutterwatch.service.steps.alarms import PredictedLocus

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile

#: 1 slug/ft^3 in kg/m^3, to tell the loci's reference density in SI
SLUG_FT3_KG_M3 = 515.3788184


@dataclass(frozen=True, slots=True)
class MatchedMode:
    """An identified mode with its match: the estimate and the prediction at the same EAS.

    Attributes
    ----------
    estimate : the identified mode, ``predicted_mode`` and ``mac`` filled (None when unmatched)
    predicted_frequency_hz, predicted_damping_ratio : the matched prediction at the data's EAS
        [Hz], [-]; None when unmatched
    """

    estimate: ModalEstimate
    predicted_frequency_hz: float | None = None
    predicted_damping_ratio: float | None = None


def loci_reference_density_ratio(loci: LociFile) -> float | None:
    """The loci's reference density over ISA sea level, when the loci units are ft/slug or SI."""
    units = getattr(loci, "raw", {}).get("units", {})
    rho = float(getattr(loci, "density", float("nan")))
    if units.get("length") == "ft" and units.get("mass") == "slug":
        return rho * SLUG_FT3_KG_M3 / RHO0_KG_M3
    if units.get("length") == "m" and units.get("mass") == "kg":
        return rho / RHO0_KG_M3
    return None


class Matcher:
    """Match estimates to a loci file's predictions at an EAS.

    Parameters
    ----------
    loci : a :class:`flutterwatch.predictor.locifile.LociFile`, or None (nothing is matched)
    config : admissibility limits
    """

    def __init__(self, loci: LociFile | None, config: MatchConfig | None = None) -> None:
        self.loci = loci
        self.config = config if config is not None else MatchConfig()
        self.speed_m_s = float(loci.speed_m_s) if loci is not None else 1.0  # type: ignore[attr-defined]
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s > 0):
            raise ModelError(f"loci speed_m_s = {self.speed_m_s!r} must be > 0")

    def match(
        self,
        estimates: tuple[ModalEstimate, ...],
        airspeed_eas_m_s: float,
        channels: tuple[str, ...],
        density_kg_m3: float | None = None,
    ) -> tuple[tuple[MatchedMode, ...], tuple[str, ...]]:
        """The estimates matched at an EAS [m/s]; and flags (``outside_loci``) for the record.

        ``density_kg_m3``: the flight's density; a loci file computed at several densities
        (``predict --densities/--altitudes``) is then viewed at that density
        (``LociFile.at_density_kg_m3(rho, eas=True)``: interpolated in density at equal EAS);
        a single-density file is used at its reference density as it is.
        """
        if self.loci is None or not estimates:
            return tuple(MatchedMode(e) for e in estimates), ()
        loci = self.loci
        try:
            if density_kg_m3 is not None and getattr(loci, "by_density", None):
                loci = loci.at_density_kg_m3(density_kg_m3, eas=True)  # type: ignore[attr-defined]
            speed = airspeed_eas_m_s / float(loci.speed_m_s)  # type: ignore[attr-defined]
            predictions = predictions_at(loci, speed)
        except ModelError:
            return tuple(MatchedMode(e) for e in estimates), ("outside_loci",)
        matched = match_modes(
            estimates,
            predictions,
            channels,
            max_frequency_error=self.config.max_frequency_error,
            min_mac=self.config.min_mac,
        )
        by_mode = {p.mode: p for p in predictions}
        out = []
        for e in matched:
            p = by_mode.get(e.predicted_mode) if e.predicted_mode is not None else None
            if p is None:
                out.append(MatchedMode(e))
            else:
                z = p.damping_ratio if math.isfinite(p.damping_ratio) else None
                out.append(MatchedMode(e, p.frequency_hz, z))
        return tuple(out), ()

    def alarm_loci(self) -> dict[int, PredictedLocus]:
        """Predicted loci for the alarms, speeds converted to EAS [m/s]; unusable modes left out."""
        if self.loci is None:
            return {}
        out: dict[int, PredictedLocus] = {}
        v = [float(s) * self.speed_m_s for s in self.loci.speeds]  # type: ignore[attr-defined]
        for m in self.loci.modes:  # type: ignore[attr-defined]
            try:
                out[int(m.mode)] = PredictedLocus.from_arrays(
                    int(m.mode), v, m.frequency_rad_s, m.damping_ratio
                )
            except DataError:
                continue  # a mode with fewer than two finite points cannot be compared
        return out
