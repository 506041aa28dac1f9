"""The paper's example: the BAH jet transport wing (Rodden & Stahl, 'Example Flutter Solution').

Published figures (in ../shared/data/bah_wing.json, from the paper's text): vibration
frequencies 12.798, 22.322, 45.744, 73.504 rad/s; divergence 1419.9 ft/s; mode 1's frequency
vanishes for 1431.0 < V < 1432.5 ft/s; flutter modes are the 2nd, 3rd and 5th; the 4th stays stable;
4th and 5th mode frequencies close near 1200 ft/s.
"""

import numpy as np
import pytest

from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.structure import vibration_frequencies


@pytest.fixture(scope="module")
def loci(bah):
    return compute_loci(bah, np.arange(50.0, 2500.0 + 1e-9, 10.0))


def test_vibration_frequencies(bah):
    pub = bah.published_results["vibration_omega_rad_s"]
    w = vibration_frequencies(bah)[:4]
    # printed to 5 significant figures from matrices converted from inches / lb-weight: allow
    # 1e-4 relative (two units in the last printed digit of 22.322)
    np.testing.assert_allclose(w, pub, rtol=1e-4)


def test_divergence_speed(bah, loci):
    pub = bah.published_results["divergence_speed_ft_s"]
    first = loci.divergence[0]
    assert first.speed == pytest.approx(pub, rel=2e-3)  # issue tolerance: 0.2 %
    assert first.root_crossing_confirmed  # a real root of Eq. (53) really crosses zero there


def test_first_mode_frequency_vanishes_just_above_divergence(bah, loci):
    lo, hi = bah.published_results["first_mode_frequency_vanishes_between_ft_s"]
    zf = [z for z in loci.zero_frequency if z.mode == 1]
    assert len(zf) == 1
    assert lo <= zf[0].start_speed < zf[0].end_speed <= hi
    # ... and then the frequency rises again (the mode is followed onto the new complex pair)
    i = np.searchsorted(loci.speeds, 1500.0)
    assert loci.frequency_rad_s[0, i] > 15.0


def test_flutter_modes_are_2_3_5_and_4_stays_stable(loci):
    first_five = {c.mode for c in loci.flutter if c.mode <= 5}
    assert first_five == {2, 3, 5}
    assert np.all(loci.damping_ratio[3] > 0)  # mode 4 over 50..2500 ft/s
    # flutter of the 2nd mode is the first instability, below divergence
    assert loci.flutter[0].mode == 2 and loci.flutter[0].speed < loci.divergence[0].speed


def test_tracking_through_close_4th_and_5th_modes_is_grid_independent(bah, loci):
    # Near 1200 ft/s modes 4 and 5 come within a few rad/s (paper: the shift method failed to
    # converge there). The same modes must come out of a coarse grid (adaptive refinement) and a
    # 1 ft/s grid: equal poles at the common speeds, no swap.
    fine = compute_loci(bah, np.arange(1000.0, 1400.0 + 1e-9, 1.0), n_modes=6)
    coarse = compute_loci(bah, np.arange(1000.0, 1400.0 + 1e-9, 50.0), n_modes=6)
    common = np.isin(fine.speeds, coarse.speeds)
    keep = np.isin(coarse.speeds, fine.speeds)
    np.testing.assert_allclose(coarse.poles[:, keep], fine.poles[:, common], rtol=1e-9)
    gap = np.min(np.abs(fine.frequency_rad_s[4] - fine.frequency_rad_s[3]))
    assert gap < 5.0  # they really are close in this range (the hard case)
    assert fine.confidence[3:5].min() > 0.5


def test_transient_and_k_method_agree_on_second_mode_flutter(bah, loci):
    # Fig. 5: for the first flutter mode (2nd vibration mode) true and artificial damping agree
    # closely; at zero damping both are harmonic, so the speeds differ only by the Jones
    # approximation's error in C(k): |Delta C| <= 0.021, ~3 % of |C| ~ 0.75 at the flutter
    # k ~ 0.09, which moves the speed by ~1 % (1.1 % here); bound 1.5 %. (Converges with more
    # terms: see test_pk.py.)
    from flutterwatch.predictor.pk import k_method

    vg = k_method(bah, k=np.linspace(0.05, 0.12, 400), n_modes=3)
    g, v = vg.g[1], vg.speed[1]
    i = np.flatnonzero((g[:-1] < 0) & (g[1:] >= 0) | (g[:-1] >= 0) & (g[1:] < 0))
    v_k = v[i[np.argmin(np.abs(v[i] - loci.flutter[0].speed))]]
    assert loci.flutter[0].speed == pytest.approx(v_k, rel=1.5e-2)


def test_loci_file_carries_speed_dependent_shapes(bah, loci, tmp_path):
    # Mode 2's shape changes with speed (bending-torsion coupling toward flutter): the loci file
    # must give the shape at the speed asked, not only at the lowest speed, for MAC matching.
    from flutterwatch.predictor.locifile import read_loci, write_loci
    from flutterwatch.predictor.tracking import mac

    write_loci(tmp_path / "l.json", loci, bah.units)
    lf = read_loci(tmp_path / "l.json")
    j = 1  # mode 2
    i = int(np.searchsorted(loci.speeds, 1100.0))
    # the exact shape at that speed: the eigenvector of a dense solution there (Eq. 53)
    from flutterwatch.predictor.eigen import solve_dense
    from flutterwatch.predictor.statespace import Aeroelastic

    ae = Aeroelastic(bah)
    sol = solve_dense(ae.matrices(float(loci.speeds[i])))
    k = int(np.argmin(np.abs(sol.poles - loci.poles[j, i])))
    exact = ae.form.phi @ sol.vectors[:, k]
    got = lf.at_speed(float(loci.speeds[i]))[j][3]
    # interpolated between stored speeds (at most 200 of the grid): MAC > 0.999
    assert (
        mac(exact[:, None] / np.linalg.norm(exact), got[:, None] / np.linalg.norm(got))[0, 0]
        > 0.999
    )
    low = lf.modes[j].shape
    assert mac(low[:, None] / np.linalg.norm(low), got[:, None] / np.linalg.norm(got))[0, 0] < 0.9


@pytest.mark.parametrize(
    "grid", [np.arange(1400.0, 1500.0 + 1e-9, 2.0), np.linspace(50.0, 2500.0, 3000)]
)
def test_first_mode_rejoins_on_any_grid(bah, grid):
    # Whether mode 1 is carried onto the complex pair that forms from one of its real roots and a
    # lag root (1432.3 ft/s) must not depend on a grid speed falling just after the pair forms:
    # the step where a pair forms next to the real mode is refined (it used to stay real to the
    # end on these grids). Interval within the paper's 1431.0-1432.5 ft/s on every grid.
    lo = compute_loci(bah, grid, n_modes=2)
    (zf,) = [z for z in lo.zero_frequency if z.mode == 1]
    assert 1431.0 <= zf.start_speed < zf.end_speed <= 1432.5
    i = int(np.searchsorted(lo.speeds, 1500.0 - 1e-9))
    assert (
        lo.frequency_rad_s[0, i] > 15.0
    )  # the new pair's frequency rises again: 21.6 rad/s at 1500 ft/s
