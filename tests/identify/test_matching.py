"""Mode matching by frequency and MAC (linear_sum_assignment), and loci predictions."""

import json

import numpy as np
import pytest

from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.identify.matching import Prediction, match_modes, point_name, predictions_at
from flutterwatch.predictor.locifile import read_loci
from flutterwatch.service.errors import ConfigError

CPS = ("s1_h1", "s1_h3", "s2_h1", "s2_h3")
BEND = np.array([1.0, 1.0, 2.0, 2.0])
TORS = np.array([1.0, -1.0, 2.0, -2.0])


def est(f, shape, channels=CPS):
    return ModalEstimate(f, 0.01, 0.02, 0.001, np.asarray(shape, complex), tuple(channels))


def test_assignment_uses_mac_when_frequencies_are_ambiguous():
    # two predictions 5 % apart, estimates in the "wrong" frequency order: MAC decides
    preds = [
        Prediction(1, 10.0, BEND.astype(complex), CPS),
        Prediction(2, 10.5, TORS.astype(complex), CPS),
    ]
    out = match_modes([est(10.4, BEND), est(10.1, TORS)], preds)
    assert [m.predicted_mode for m in out] == [1, 2]
    assert out[0].mac == pytest.approx(1.0) and out[1].mac == pytest.approx(1.0)


def test_thresholds_leave_estimates_unmatched():
    preds = [Prediction(1, 10.0, BEND.astype(complex), CPS)]
    far = match_modes([est(13.0, BEND)], preds)  # 30 % off in frequency
    assert far[0].predicted_mode is None and far[0].mac is None
    wrong_shape = match_modes([est(10.0, TORS)], preds)  # MAC 0 < 0.5
    assert wrong_shape[0].predicted_mode is None
    # each prediction is used at most once: the better (closer) estimate gets it
    two = match_modes([est(10.6, BEND), est(10.05, BEND)], preds)
    assert [m.predicted_mode for m in two] == [None, 1]


def test_partial_sensor_set_and_channel_suffixes():
    preds = [Prediction(3, 10.0, TORS.astype(complex), CPS)]
    chans = ("s2_h1.acc", "s2_h3.acc", "fuselage.acc")
    out = match_modes([est(10.2, [2.0, -2.0, 0.3], chans)], preds)
    assert out[0].predicted_mode == 3
    assert out[0].mac == pytest.approx(1.0)  # compared at the two common points only
    # one common point: frequency only, flagged
    out = match_modes([est(10.2, [2.0, 0.3], ("s2_h1.acc", "x"))], preds)
    assert out[0].predicted_mode == 3 and out[0].mac is None
    assert "matched_by_frequency_only" in out[0].quality
    assert point_name("s1_h1.disp") == "s1_h1" and point_name("x") == "x"
    with pytest.raises(ConfigError, match="min_mac"):
        match_modes([], preds, min_mac=1.5)


def write_loci(path):
    raw = {
        "format": "flutterwatch-loci",
        "version": 1,
        "model": "toy",
        "units": {"speed": "m/s"},
        "speed_m_s": 1.0,
        "density": 1.2,
        "method": "transient",
        "speeds": [0.0, 100.0],
        "control_points": list(CPS),
        "modes": [
            {
                "mode": 1,
                "frequency_rad_s": [2 * np.pi * 10, 2 * np.pi * 8],
                "damping_ratio": [0.01, 0.03],
                "shape": BEND.tolist(),
                "shape_imag": [0] * 4,
            },
            {
                "mode": 2,
                "frequency_rad_s": [2 * np.pi * 20, 2 * np.pi * 16],
                "damping_ratio": [0.01, 0.0],
                "shape": TORS.tolist(),
                "shape_imag": [0] * 4,
            },
        ],
    }
    path.write_text(json.dumps(raw))
    return path


def test_predictions_interpolate_frequency_linearly_in_speed(tmp_path):
    loci = read_loci(write_loci(tmp_path / "loci.json"))
    p = predictions_at(loci, 25.0)
    assert [q.mode for q in p] == [1, 2]
    assert p[0].frequency_hz == pytest.approx(9.5)  # 10 -> 8 Hz over 0 -> 100: 9.5 at 25
    assert p[1].frequency_hz == pytest.approx(19.0)
    assert p[1].damping_ratio == pytest.approx(0.0075)
