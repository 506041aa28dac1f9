"""ERA on free decays with known poles."""

import numpy as np
import pytest

from flutterwatch.identify.era import era
from flutterwatch.identify.shapes import mac
from flutterwatch.predictor.poles import poles_from_modal
from flutterwatch.service.errors import DataError

FS = 200.0
T = np.arange(0, 10, 1 / FS)
LAM = poles_from_modal(2 * np.pi * np.array([3.0, 7.5]), np.array([0.02, 0.04]))
PHI = np.array([[1, 0.5], [0.6, -1.0], [-0.3, 0.8]])
F_TRUE = LAM.imag / (2 * np.pi)


def decay(seed, noise=0.0):
    """Exact free decay y(t) = Phi Re(c exp(lambda t)) from a random initial state."""
    rng = np.random.default_rng(seed)
    c = rng.standard_normal(2) + 1j * rng.standard_normal(2)
    y = np.real(np.exp(np.outer(T, LAM)) * c) @ PHI.T
    return y + noise * y.std() * rng.standard_normal(y.shape)


def test_noise_free_decay_is_identified_to_rounding():
    ident = era(decay(0), FS)
    assert len(ident.modes) == 2
    for k, m in enumerate(ident.modes):
        # exact data: only rounding in the SVD/eig (condition ~1e4) limits the agreement
        assert m.frequency_hz == pytest.approx(F_TRUE[k], rel=1e-8)
        assert m.damping_ratio == pytest.approx([0.02, 0.04][k], rel=1e-7)
        assert mac(m.shape, PHI[:, k]) > 1 - 1e-10
        # one record: no honest scatter, so no standard deviation
        assert np.isnan(m.damping_ratio_std) and "no_uncertainty" in m.quality


def test_several_noisy_decays_give_calibrated_looking_sigmas():
    recs = [decay(s, noise=0.02) for s in range(10)]
    ident = era(recs, FS, block_rows=60)
    assert len(ident.modes) == 2
    for k, m in enumerate(ident.modes):
        assert np.isfinite(m.frequency_hz_std) and m.frequency_hz_std > 0
        # 10 records: the standardised error is ~ Student t, 9 dof, P(|t| > 4) = 0.3 %
        assert abs(m.frequency_hz - F_TRUE[k]) < 4 * m.frequency_hz_std
        assert abs(m.damping_ratio - [0.02, 0.04][k]) < 4 * m.damping_ratio_std


def test_era_bad_input():
    with pytest.raises(DataError, match="constant"):
        era(np.ones((500, 2)), FS)
    with pytest.raises(DataError, match="too short"):
        era(decay(0)[:20], FS)  # fewer samples than 2 x 16 block rows + 1
    with pytest.raises(DataError, match="non-finite"):
        y = decay(0)
        y[3, 0] = np.inf
        era(y, FS)
