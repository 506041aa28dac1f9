"""A p-k that never aborts: a non-converging point is flagged and the run goes on.

The Goland wing (models/goland_wing.json: Goland 1945, data of Patil, Hodges & Cesnik 2001,
Table 1; 20 strips, 8 modes) has a first (bending) mode so heavily damped near 560 ft/s (zeta ~ 0.85)
that the p-k matching condition w = Im p(w) has no solution on its branch for a few ft/s: the two
fixed points merge and vanish before the pair becomes real. On the 0.5 ft/s grid the p-k used to
stop there ("mode 1 did not converge at V=557.5", issue 15).
"""

import json

import numpy as np
import pytest

from flutterwatch.predictor.locifile import write_loci
from flutterwatch.predictor.pk import _quadratic_poles, harmonic_aero, pk_loci
from flutterwatch.predictor.statespace import Aeroelastic

from .conftest import GOLAND
from .test_model_file import run_cli


@pytest.fixture(scope="module")
def fine(goland):
    return pk_loci(goland, np.arange(400.0, 600.0 + 1e-9, 0.5), n_modes=2)


def test_pk_flags_the_non_converging_mode_and_completes(goland, fine):
    bad = np.argwhere(~fine.converged)
    assert bad.size and fine.n_unconverged == len(bad)
    assert set(bad[:, 0]) == {0}  # only mode 1, the heavily damped bending mode
    v_bad = fine.speeds[bad[:, 1]]
    assert 555.0 < v_bad.min() and v_bad.max() < 565.0
    assert fine.damping_ratio[0, bad[:, 1] - 1].min() > 0.8  # last converged neighbour: zeta > 0.8
    # ... and the speeds above are solved again (the run went on)
    assert fine.converged[:, fine.speeds > 565.0].all()


def test_flagged_points_really_have_no_pk_solution(goland, fine):
    # The flag is not a solver weakness hiding a root: along the branch of the flagged pole,
    # r(w) = Im p(w) - w stays below zero for every trial frequency between 26 and 60 rad/s (below
    # 26 rad/s that branch's pair is about to turn real; mode 2 sits near 60-67 rad/s).
    ae = Aeroelastic(goland)
    f = ae.form
    i = int(np.flatnonzero(~fine.converged[0])[len(np.flatnonzero(~fine.converged[0])) // 2])
    v, g = fine.speeds[i], fine.poles[0, i]
    r = []
    for w in np.linspace(26.0, 60.0, 69):
        qa = harmonic_aero(ae, v, goland.reference.density, w)
        p, _ = _quadratic_poles(f.ms, f.cs - qa.imag / w, f.ks - qa.real)
        p = p[(p.imag > 1e-6) & (p.imag < 50.0)]
        r.append(p[np.argmin(np.abs(p - g))].imag - w)
    assert max(r) < 0


def test_flutter_speed_unchanged_by_the_flagged_points(goland, fine):
    # The same mode-2 flutter as on a 5 ft/s grid, where no point fails: both are refined by
    # regula falsi on re-solved roots to |zeta| < 1e-10, so they agree to the root tolerance.
    coarse = pk_loci(goland, np.arange(5.0, 700.0 + 1e-9, 5.0), n_modes=2)
    assert coarse.n_unconverged == 0
    (f_fine,), (f_coarse,) = fine.flutter, coarse.flutter
    assert f_fine.mode == f_coarse.mode == 2
    assert f_fine.speed == pytest.approx(f_coarse.speed, rel=1e-7)
    # published strip-theory flutter of the Goland wing: 445 ft/s at 70.2 rad/s (Patil, Hodges &
    # Cesnik 2001), Goland's exact solution 450 ft/s at 70.7 rad/s; issue 15 measured 449.46 ft/s at
    # 70.0 rad/s: within 1.5 % (the beam model's first frequencies, 48.2, 95.7 rad/s, are a few
    # per cent below those usually quoted for this wing)
    assert f_fine.speed == pytest.approx(447.5, rel=1.5e-2)
    assert f_fine.frequency_rad_s == pytest.approx(70.2, rel=1.5e-2)


def test_loci_file_carries_the_flags(goland, fine, tmp_path):
    write_loci(tmp_path / "pk.json", fine, goland.units)
    raw = json.loads((tmp_path / "pk.json").read_text())
    assert raw["n_unconverged"] == fine.n_unconverged
    flags = np.array(raw["modes"][0]["converged"])
    np.testing.assert_array_equal(flags, fine.converged[0])


def test_predict_command_warns_and_writes(tmp_path):
    out = tmp_path / "pk.json"
    r = run_cli(
        "predict",
        str(GOLAND),
        "--speeds",
        "540:580:0.5",
        "--method",
        "pk",
        "--modes",
        "1",
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "points not converged" in r.stdout
    (line,) = [ln for ln in r.stderr.splitlines() if ln.startswith("warning:")]
    assert "mode 1" in line and "did not converge" in line
    assert json.loads(out.read_text())["n_unconverged"] > 0


def test_secant_converges_where_the_fixed_point_crawls(goland):
    # Just below the vanishing fixed point (555-557.5 ft/s) the plain iteration w <- Im p(w)
    # contracts by a factor near 1: it needs 38-88 quadratic eigenproblems to meet 1e-9 (the
    # old p-k's 100-iteration limit, issue 15); the secant on r(w) = Im p(w) - w needs <= 8,
    # and lands on the same root (|dp| of the fixed point's own tolerance, ~1e-7).
    from flutterwatch.predictor.pk import _pk_root

    ae = Aeroelastic(goland)
    f = ae.form
    rho = goland.reference.density
    g = pk_loci(goland, np.arange(540.0, 555.0 + 1e-9, 0.5), n_modes=1).poles[0, -1]
    for v in (555.5, 557.0, 557.5):
        root = _pk_root(ae, v, rho, g, None, 1e-9, 100)
        w, plain = g.imag, 0
        for plain in range(1, 500):
            qa = harmonic_aero(ae, v, rho, w)
            p, _ = _quadratic_poles(f.ms, f.cs - qa.imag / w, f.ks - qa.real)
            p = p[p.imag > 0]
            p_sel = p[np.argmin(np.abs(p - g))]
            if abs(p_sel.imag - w) <= 1e-9 * w:
                break
            w = p_sel.imag
        assert root.converged and root.iterations <= 8 and plain >= 30
        assert abs(root.pole - p_sel) < 1e-6 * abs(p_sel)
        g = root.pole
