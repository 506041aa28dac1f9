"""The monitor matches against the loci at the flight's density (loci over several densities)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.predictor import atmosphere
from flutterwatch.predictor.boundary import densities_from_altitudes, flutter_boundary
from flutterwatch.predictor.locifile import boundary_to_dict, read_loci, write_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.service.config import MatchConfig
from flutterwatch.service.steps.match import Matcher

BAH = Path(__file__).resolve().parents[3] / "models" / "bah_wing.json"


def test_matching_uses_the_loci_at_the_flight_density(tmp_path):
    bah = load_model(BAH)
    speeds = np.linspace(100.0, 2000.0, 400)
    rhos = densities_from_altitudes(bah, np.array([0.0, 3000.0, 6000.0]))
    b = flutter_boundary(bah, speeds, rhos, n_modes=3)
    write_loci(tmp_path / "b.json", b.loci[0], bah.units, boundary_to_dict(b, bah.units))
    lf = read_loci(tmp_path / "b.json")
    eas_m_s = 300.0
    rho_3000 = float(atmosphere.density_kg_m3(3000.0))
    # the truth at 3000 m: mode 2 of the 3000 m loci at the TAS of that EAS
    tas_ft_s = eas_m_s / 0.3048 * math.sqrt(atmosphere.RHO0_KG_M3 / rho_3000)
    f_alt = np.interp(tas_ft_s, b.loci[1].speeds, b.loci[1].frequency_rad_s[1]) / (2 * math.pi)
    f_sea = np.interp(eas_m_s / 0.3048, b.loci[0].speeds, b.loci[0].frequency_rad_s[1]) / (
        2 * math.pi
    )
    assert abs(f_alt / f_sea - 1) > 0.005  # the density matters at this EAS (0.6 %)
    est = ModalEstimate(
        frequency_hz=float(f_alt),
        frequency_hz_std=0.01,
        damping_ratio=0.02,
        damping_ratio_std=0.003,
        shape=np.ones(2, complex),
        channels=("x", "y"),
    )
    m = Matcher(lf, MatchConfig())
    (alt,), flags = m.match((est,), eas_m_s, ("x", "y"), density_kg_m3=rho_3000)
    assert flags == () and alt.estimate.predicted_mode == 2
    assert alt.predicted_frequency_hz == pytest.approx(f_alt, rel=1e-9)
    (sea,), _ = m.match((est,), eas_m_s, ("x", "y"), density_kg_m3=atmosphere.RHO0_KG_M3)
    assert sea.predicted_frequency_hz == pytest.approx(f_sea, rel=1e-6)
    # without a density: the reference-density loci, as for a single-density file
    (ref,), _ = m.match((est,), eas_m_s, ("x", "y"))
    assert ref.predicted_frequency_hz == pytest.approx(sea.predicted_frequency_hz, rel=1e-3)
