"""Flutter boundary over density/altitude, the ISA atmosphere, and loci files at any density."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from flutterwatch.predictor import atmosphere
from flutterwatch.predictor.boundary import densities_from_altitudes, flutter_boundary
from flutterwatch.predictor.errors import ConfigError, ModelError
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.locifile import boundary_to_dict, read_loci, write_loci
from flutterwatch.predictor.model import Structure

from .conftest import BAH
from .test_model_file import run_cli
from .test_pk import typical_section


def test_isa_published_values():
    # ICAO / ISO 2533 tables by geopotential altitude: rho(0) = 1.2250, rho(5 km) = 0.73612,
    # rho(11 km) = 0.36392, rho(20 km) = 0.088035 kg/m^3; T(11 km) = 216.65 K; a(0) = 340.294 m/s
    # (tables printed to 5 significant figures: rtol 2e-5). The U.S. 1976 table's 0.73643 at 5 km
    # is by geometric altitude: geopotential r z / (r + z) = 4996.07 m with r = 6356.766 km.
    np.testing.assert_allclose(
        atmosphere.density_kg_m3([0.0, 5000.0, 11000.0, 20000.0]),
        [1.2250, 0.73612, 0.36392, 0.088035],
        rtol=2e-5,
    )
    assert atmosphere.density_kg_m3(6356766.0 * 5000.0 / (6356766.0 + 5000.0)) == pytest.approx(
        0.73643, rel=2e-5
    )
    assert atmosphere.temperature_k(11000.0) == pytest.approx(216.65, abs=1e-9)
    assert atmosphere.speed_of_sound_m_s(0.0) == pytest.approx(340.294, abs=1e-3)
    h = np.array([-1500.0, 0.0, 4321.0, 11000.0, 15000.0, 19999.0])
    np.testing.assert_allclose(
        atmosphere.altitude_from_density(atmosphere.density_kg_m3(h)), h, atol=1e-6
    )
    with pytest.raises(ConfigError, match="outside the standard atmosphere"):
        atmosphere.density_kg_m3(25000.0)
    # EAS: same dynamic pressure
    assert atmosphere.dynamic_pressure(
        atmosphere.eas_from_tas(200.0, 0.5, 1.225), 1.225
    ) == pytest.approx(atmosphere.dynamic_pressure(200.0, 0.5), rel=1e-14)


def scaled(sec, s):
    """The section with mass and stiffness scaled by s: the same frequencies, mass ratio x s."""
    st = sec.structure
    return dataclasses.replace(
        sec, structure=Structure("stiffness", mass=st.mass * s, stiffness=st.stiffness * s)
    )


def test_boundary_follows_the_mass_ratio_scaling():
    # The typical section's flutter in reduced terms, V_F / (b w_a) and w_F / w_a, depends on the
    # density only through the mass ratio mu = m / (pi rho b^2) (the equations of motion divided by
    # m b^2 contain rho only in mu; the Wagner lag depends on V/b alone). So the boundary at
    # densities rho_i equals, point by point, the flutter of sections with mass and stiffness
    # scaled by rho_ref / rho_i (same mu, same frequencies) at the reference density. The two
    # are different eigenproblems with the same eigenvalues to rounding; both flutter speeds are
    # refined to |zeta| < 1e-10: agreement to 1e-8 relative.
    sec = typical_section()  # mu = 20 at rho_ref = 1.225
    rho_ref = sec.reference.density
    speeds = np.linspace(5.0, 600.0, 240)
    rhos = rho_ref * np.array([1.0, 0.7, 0.4, 0.2])  # mu = 20, 28.6, 50, 100
    b = flutter_boundary(sec, speeds, rhos)
    for rho, pt in zip(rhos, b.points):
        ref = compute_loci(scaled(sec, rho_ref / rho), speeds)
        assert pt.first_flutter.speed == pytest.approx(ref.flutter[0].speed, rel=1e-8)
        assert pt.first_flutter.frequency_rad_s == pytest.approx(
            ref.flutter[0].frequency_rad_s, rel=1e-8
        )
    # the flutter speed rises as the air thins (mu up) but its EAS falls: the classical boundary
    assert np.all(np.diff(b.flutter_tas()) > 0) and np.all(np.diff(b.flutter_eas()) < 0)


def test_divergence_eas_is_density_independent(bah):
    # Static divergence is at a fixed dynamic pressure q_D (det K' = 0, Eq. 51): V_D = sqrt(2 q_D /
    # rho), i.e. one EAS at every altitude (exact; the BAH wing: q_D of V_D = 1419.84 ft/s at sea level)
    rhos = densities_from_altitudes(bah, np.array([0.0, 4000.0, 8000.0]))
    b = flutter_boundary(bah, np.linspace(50.0, 3000.0, 600), rhos, n_modes=3)
    q = np.array([p.first_divergence.dynamic_pressure for p in b.points])
    np.testing.assert_allclose(q, q[0], rtol=1e-12)
    np.testing.assert_allclose(b.divergence_tas(), np.sqrt(2 * q[0] / rhos), rtol=1e-12)
    np.testing.assert_allclose(b.divergence_eas(), b.divergence_eas()[0], rtol=1e-12)
    np.testing.assert_allclose(b.altitudes_m, [0.0, 4000.0, 8000.0], atol=1e-6)


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    sec = typical_section()
    rhos = sec.reference.density * np.array([1.0, 0.5, 0.25])
    speeds = np.linspace(5.0, 600.0, 400)
    b = flutter_boundary(sec, speeds, rhos)
    path = tmp_path_factory.mktemp("multi") / "loci.json"
    write_loci(
        path,
        b.loci[0],
        sec.units,
        boundary_to_dict(b, sec.units, {"altitude_m": [0, 8000], "max_eas": [150, 150]}),
    )
    return sec, b, read_loci(path), speeds


def test_loci_file_carries_the_boundary(multi):
    sec, b, lf, _ = multi
    raw = lf.raw
    assert raw["density_unit"] == "kg/m^3"
    pts = raw["boundary"]["points"]
    np.testing.assert_allclose([p["flutter_tas"] for p in pts], b.flutter_tas(), rtol=1e-12)
    np.testing.assert_allclose([p["flutter_eas"] for p in pts], b.flutter_eas(), rtol=1e-12)
    assert raw["boundary"]["margin"] == 0.15 and raw["boundary"]["envelope"]["max_eas"] == [
        150,
        150,
    ]
    np.testing.assert_allclose(lf.densities, np.sort(b.densities))
    # the top-level loci are unchanged for readers of version-1 files
    assert lf.density == pytest.approx(sec.reference.density)


def test_at_density_exact_at_computed_densities(multi):
    _, b, lf, _ = multi
    for rho, lo in zip(b.densities, b.loci):
        v = lf.at_density(rho)
        assert v.density == rho and v.speed_kind == "tas"
        np.testing.assert_allclose(v.speeds, lo.speeds, rtol=1e-12)
        np.testing.assert_allclose(v.modes[0].frequency_rad_s, lo.frequency_rad_s[0], rtol=1e-12)
        assert v.flutter[0]["speed"] == pytest.approx(lo.flutter[0].speed, rel=1e-12)
        e = lf.at_density(rho, eas=True)
        f = math.sqrt(rho / atmosphere.RHO0_KG_M3)
        np.testing.assert_allclose(e.speeds, lo.speeds * f, rtol=1e-12)
        assert e.at_speed(float(e.speeds[10]))[0][1] == pytest.approx(
            lo.frequency_rad_s[0, 10], rel=1e-12
        )


def test_at_density_between_and_outside(multi):
    sec, b, lf, speeds = multi
    rho = 0.75 * sec.reference.density  # halfway between the 1.0 and 0.5 sets
    v = lf.at_density(rho, eas=True)
    # linear in density at the same EAS: the flutter EAS is the mean of the neighbours' (the
    # lowest flutter is mode 2 at rho_ref and mode 1 at rho_ref / 2: the boundary is followed)
    assert v.flutter[0]["speed"] == pytest.approx(
        0.5 * (b.flutter_eas()[0] + b.flutter_eas()[1]), rel=1e-12
    )
    # ... and close to the directly computed one: the flutter EAS is smooth in density, its
    # interpolation error is second order in the density step (measured 0.22 % here)
    direct = compute_loci(sec, speeds, density=rho)
    eas_direct = direct.flutter[0].speed * math.sqrt(rho / atmosphere.RHO0_KG_M3)
    assert v.flutter[0]["speed"] == pytest.approx(eas_direct, rel=0.01)
    # frequency and damping of both modes up to 0.9 of the flutter EAS (where flight tests are:
    # beyond flutter the branches of the two densities differ, and so may their mix): within
    # 1 % of the direct ones (frequency; measured 0.36 %) and 0.005 (damping ratio; measured 0.0037)
    grid = v.speeds[(v.speeds > v.speeds[0]) & (v.speeds < 0.9 * v.flutter[0]["speed"])]
    got = np.array([[(x[1], x[2]) for x in v.at_speed(float(e))] for e in grid])  # (n, mode, 2)
    eas_direct_grid = direct.speeds * math.sqrt(rho / atmosphere.RHO0_KG_M3)
    for j in range(2):
        np.testing.assert_allclose(
            got[:, j, 0], np.interp(grid, eas_direct_grid, direct.frequency_rad_s[j]), rtol=0.01
        )
        np.testing.assert_allclose(
            got[:, j, 1], np.interp(grid, eas_direct_grid, direct.damping_ratio[j]), atol=0.005
        )
    with pytest.raises(ModelError, match="outside the loci densities"):
        lf.at_density(0.1 * sec.reference.density)
    assert lf.at_density_kg_m3(rho).density == pytest.approx(rho)  # SI model: same number


def test_single_density_file_at_any_density(bah, tmp_path):
    lo = compute_loci(bah, np.linspace(100.0, 1300.0, 61), n_modes=3)
    write_loci(tmp_path / "one.json", lo, bah.units)
    lf = read_loci(tmp_path / "one.json")
    assert lf.at_density(0.001) is lf and lf.densities.tolist() == [lo.density]
    e = lf.at_density(0.001, eas=True)  # its own density: EAS = TAS sqrt(0.002378 / 0.0023769)
    np.testing.assert_allclose(
        e.speeds, lf.speeds * math.sqrt(lo.density / (1.225 / 515.3788184)), rtol=1e-6
    )


def test_predict_altitudes_command(tmp_path):
    out, png, csvf = tmp_path / "b.json", tmp_path / "b.png", tmp_path / "s.csv"
    r = run_cli(
        "predict",
        str(BAH),
        "--speeds",
        "100:3000:10",
        "--altitudes",
        "0:30000:15000ft",
        "--modes",
        "3",
        "--envelope",
        "0:900,10000:850",
        "--plot",
        str(png),
        "--summary",
        str(csvf),
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "flutter boundary, 3 densities" in r.stdout and "KEAS" in r.stdout
    assert (tmp_path / "b-boundary.png").stat().st_size > 10_000
    rows = list(csv.DictReader(csvf.open()))
    fl = [x for x in rows if x["event"] == "flutter" and x["mode"] == "2"]
    assert [float(x["altitude_ft"]) for x in fl] == pytest.approx([0, 15000, 30000], abs=1)
    first = fl[0]
    # sea level: TAS = EAS (up to 0.002378 vs 0.0023769 slug/ft^3), 1 ft/s = 0.592484 kt,
    # f = omega / 2 pi, k = omega b_r / V with b_r = 5.468 ft
    tas, keas = float(first["tas_ft/s"]), float(first["keas"])
    assert keas == pytest.approx(tas * 0.3048 * 3600 / 1852, rel=1e-3)
    assert float(first["frequency_hz"]) == pytest.approx(
        float(first["frequency_rad_s"]) / (2 * math.pi), rel=1e-5
    )
    assert float(first["reduced_frequency"]) == pytest.approx(
        float(first["frequency_rad_s"]) * 5.468 / tas, rel=1e-4
    )
    assert tas == pytest.approx(1154.8, rel=1e-3)
    raw = json.loads(out.read_text())
    assert len(raw["loci_by_density"]) == 3 and raw["boundary"]["envelope"]["max_eas"] == [
        900.0,
        850.0,
    ]


def test_predict_boundary_bad_input_is_one_line(tmp_path):
    for opt, val in (
        ("--altitudes", "0:90000:1000"),
        ("--densities", "0.002,-1"),
        ("--envelope", "0:900"),
        ("--summary", str(tmp_path)),
    ):
        args = [
            "predict",
            str(BAH),
            "--speeds",
            "100:300:10",
            "--out",
            str(tmp_path / "x.json"),
            opt,
            val,
        ]
        if opt == "--envelope":
            args += ["--altitudes", "0,1000"]
        r = run_cli(*args, cwd=tmp_path)
        assert r.returncode == 2, (opt, r.stderr)
        assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_monitor_call_at_the_flight_density(bah, tmp_path):
    # The call the monitor is to make per flight state (docs/predictor.md): the loci at the
    # state's density, speeds as EAS, then the usual prediction at the data's EAS. At 3000 m
    # (a computed density) the predicted frequency must be the loci's at the TAS of that EAS.
    from flutterwatch.identify.matching import predictions_at

    speeds = np.linspace(100.0, 2000.0, 400)
    rhos = densities_from_altitudes(bah, np.array([0.0, 3000.0, 6000.0]))
    b = flutter_boundary(bah, speeds, rhos, n_modes=3)
    write_loci(tmp_path / "b.json", b.loci[0], bah.units, boundary_to_dict(b, bah.units))
    lf = read_loci(tmp_path / "b.json")
    rho_kg_m3 = float(atmosphere.density_kg_m3(3000.0))
    view = lf.at_density_kg_m3(rho_kg_m3, eas=True)
    eas_m_s = 250.0
    pred = predictions_at(view, eas_m_s / view.speed_m_s)
    tas_ft_s = eas_m_s / 0.3048 * math.sqrt(atmosphere.RHO0_KG_M3 / rho_kg_m3)
    direct = np.interp(tas_ft_s, b.loci[1].speeds, b.loci[1].frequency_rad_s[0]) / (2 * math.pi)
    assert pred[0].mode == 1 and pred[0].frequency_hz == pytest.approx(direct, rel=1e-9)
