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
            out.append(ModeObservation(float(v), m, w * (1 + rel_f * rng.standard_normal()),
                                       rel_f * w, z + sd_z * rng.standard_normal(), sd_z))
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
    obs = [ModeObservation(o.speed, o.mode, o.frequency_rad_s, o.frequency_std_rad_s,
                           o.damping_ratio, 0.5) for o in observations(bah, [600, 800], seed=4)]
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
