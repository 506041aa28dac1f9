"""Model updating from measured modes (flutterwatch.predictor.update): known truths recovered, sigma honest."""

from __future__ import annotations

import numpy as np
import pytest

from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.predictor.update import (
    ModeObservation,
    corrected_model,
    sampled_flutter_std,
    update_model,
    updated_flutter,
)

from .conftest import BAH

FLUTTER_GRID = np.arange(700.0, 1600.0, 5.0)  # ft/s


def observations(truth, speeds, modes=(2, 3, 4), rel_f=0.005, sd_z=0.003, seed=1):
    """Measured modes of ``truth`` at ``speeds`` with Gaussian errors of the stated sigmas."""
    rng = np.random.default_rng(seed)
    lo = compute_loci(truth, np.asarray(speeds, float), n_modes=max(modes))
    out = []
    for j, v in enumerate(lo.speeds):
        for m in modes:
            w, z = lo.frequency_rad_s[m - 1, j], lo.damping_ratio[m - 1, j]
            out.append(
                ModeObservation(
                    float(v),
                    m,
                    w * (1 + rel_f * rng.standard_normal()),
                    rel_f * w,
                    z + sd_z * rng.standard_normal(),
                    sd_z,
                )
            )
    return out


@pytest.fixture(scope="module")
def bah():
    return load_model(BAH)


def flutter_of(model, mode=2):
    lo = compute_loci(model, FLUTTER_GRID)
    return min(c.speed for c in lo.flutter if c.mode == mode)


def test_a_softer_aircraft_is_found_and_its_flutter_speed_predicted(bah):
    # the truth has 85 % of the model's stiffness: its flutter is at 1064.7 ft/s against the
    # pre-test 1154.8; test points up to ~90 % of the true flutter speed
    truth = corrected_model(bah, 0.85, 0.0)
    v_true = flutter_of(truth)
    assert v_true == pytest.approx(1064.7, abs=1.0)
    res = update_model(bah, observations(truth, [600, 700, 800, 900, 950]))
    s, s_std = res.parameters["stiffness_scale"], res.std["stiffness_scale"]
    assert abs(s - 0.85) <= 2 * s_std and s_std < 0.01  # frequencies determine it to < 1 %
    (f2,) = [f for f in updated_flutter(bah, res, FLUTTER_GRID) if f.mode == 2]
    assert abs(f2.speed / v_true - 1) < 0.03 and abs(f2.speed - v_true) <= 2 * f2.std
    v_pre = flutter_of(bah)
    assert abs(v_pre - v_true) > 2 * f2.std  # the pre-test prediction is not inside the band


def test_added_damping_is_found(bah):
    # 0.4 % added damping moves the hump mode's flutter from 1154.8 to ~1225 ft/s (1 % would
    # remove it below 2500 ft/s)
    truth = corrected_model(bah, 1.0, 0.004)
    res = update_model(bah, observations(truth, [600, 700, 800, 900, 1000], seed=2))
    z, z_std = res.parameters["added_damping_ratio"], res.std["added_damping_ratio"]
    assert res.identifiable["added_damping_ratio"]
    assert abs(z - 0.004) <= 2 * z_std and z_std < 0.002
    (f2,) = [f for f in updated_flutter(bah, res, FLUTTER_GRID) if f.mode == 2]
    v_true = flutter_of(truth)
    assert abs(f2.speed - v_true) <= 2 * f2.std + 2.0


def test_when_the_aircraft_is_the_model_the_flutter_speed_does_not_move(bah):
    res = update_model(bah, observations(bah, [600, 700, 800, 900], seed=3))
    (f2,) = [f for f in updated_flutter(bah, res, FLUTTER_GRID) if f.mode == 2]
    assert abs(f2.speed - flutter_of(bah)) <= f2.std + 2.5  # + half the 5 ft/s grid step


def test_a_parameter_the_measurements_cannot_determine_is_held_at_its_prior(bah):
    # dampings measured with a sigma of 0.5 (no information): the added damping is held at 0
    obs = [
        ModeObservation(
            o.speed, o.mode, o.frequency_rad_s, o.frequency_std_rad_s, o.damping_ratio, 0.5
        )
        for o in observations(bah, [600, 800], seed=4)
    ]
    res = update_model(bah, obs)
    assert res.identifiable == {"stiffness_scale": True, "added_damping_ratio": False}
    assert res.parameters["added_damping_ratio"] == 0.0
    assert res.std["added_damping_ratio"] == pytest.approx(0.02)
    assert "held at the prior" in res.reasons["added_damping_ratio"]


@pytest.mark.slow
def test_linear_sigma_agrees_with_sampling(bah):
    truth = corrected_model(bah, 0.9, 0.005)
    res = update_model(bah, observations(truth, [600, 700, 800, 900], seed=5))
    (f2,) = [f for f in updated_flutter(bah, res, FLUTTER_GRID) if f.mode == 2]
    s = sampled_flutter_std(bah, res, FLUTTER_GRID, 2, n_samples=60, seed=1)
    # 60 samples estimate a sigma to ~9 % (1/sqrt(2 x 59)); the flutter speed is nearly linear
    # in the parameters over their few-percent sigmas: within 35 %
    assert s == pytest.approx(f2.std, rel=0.35)


def test_modes_numbered_as_the_loci_number_them_goland(goland):
    # The Goland wing's modes are numbered at the loci's first speed (5 ft/s) and followed up; at
    # the test speeds (0.5-0.85 of flutter) their frequency order is another. With the
    # observations numbered as the loci number them and ``track_from`` the loci's first speed,
    # a truth with 90 % stiffness and 0.2 % added damping measured exactly (sigmas 0.5 %, 0.003)
    # is recovered, and the flutter speed of its mode 2 (the loci's flutter mode) found within
    # its 2 sigma (exact data: only the prior's small pull). (Without ``track_from`` the fit
    # matches the wrong modes: stiffness scale 2.66, chi2 4.9e5 for 32 values.)
    grid = np.arange(5.0, 700.0, 5.0)
    v_f = min(c.speed for c in compute_loci(goland, grid).flutter)
    truth = corrected_model(goland, 0.9, 0.002)
    sp = [0.5 * v_f, 0.65 * v_f, 0.75 * v_f, 0.85 * v_f]
    lo = compute_loci(
        truth, np.unique(np.concatenate([np.linspace(5.0, sp[-1], 60), sp])), n_modes=4
    )
    obs = []
    for v in sp:
        j = int(np.flatnonzero(lo.speeds == v)[0])
        for m in range(1, 5):
            w, z = lo.frequency_rad_s[m - 1, j], lo.damping_ratio[m - 1, j]
            obs.append(ModeObservation(v, m, w, 0.005 * w, z, 0.003))
    res = update_model(goland, obs, track_from=5.0)
    assert abs(res.parameters["stiffness_scale"] - 0.9) <= 2 * res.std["stiffness_scale"]
    flutter_grid = np.unique(
        np.concatenate([np.arange(5.0, 0.6 * v_f, 0.05 * v_f), v_f * np.linspace(0.6, 1.5, 91)])
    )
    (f2,) = [f for f in updated_flutter(goland, res, flutter_grid) if f.mode == 2]
    v_true = min(c.speed for c in compute_loci(truth, grid).flutter if c.mode == 2)
    assert abs(f2.speed - v_true) <= 2 * f2.std
