"""MAC, MPC, MPD on vectors with known values."""

import numpy as np
import pytest

from flutterwatch.identify.shapes import mac, mac_matrix, mpc, mpd, normalise_shape


def test_mac_values():
    a = np.array([1.0, 2.0, -1.0])
    assert mac(a, -3j * a) == pytest.approx(1.0)  # invariant to complex scaling
    assert mac(a, np.array([2.0, -1.0, 0.0])) == pytest.approx(0.0)  # orthogonal
    b = np.array([1.0, 0.0, 0.0])
    assert mac(a, b) == pytest.approx(1 / 6)  # |a.b|^2 / (|a|^2 |b|^2) = 1 / 6
    assert mac_matrix(np.eye(3), np.eye(3)) == pytest.approx(np.eye(3))


def test_phase_measures():
    real = np.array([1.0, -0.5, 0.3]) * np.exp(0.7j)  # mono-phase, rotated
    assert float(mpc(real)) == pytest.approx(1.0)
    assert mpd(real) == pytest.approx(0.0, abs=1e-6)
    circ = np.array([1.0, 1j])  # two components 90 deg apart, equal modulus
    assert float(mpc(circ)) == pytest.approx(0.0, abs=1e-15)
    assert mpd(circ) == pytest.approx(45.0)  # each 45 deg from the best line


def test_normalise_shape():
    s = normalise_shape(np.array([0.1, -2j, 0.5]))
    assert np.linalg.norm(s) == pytest.approx(1.0)
    assert s[1].imag == pytest.approx(0.0) and s[1].real > 0
