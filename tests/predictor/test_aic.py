"""AICs built as T^T (load matrix) T against the printed closed forms, Eqs. (35-46).

Read with the paper's OCR damage corrected where the derivation is unambiguous:
- Eq. (24): the circulatory column prints "{2 1/2 - 1/2, 1/2}"; Eqs. (17-19) give (1, 2 xi - 1/2, 1/2).
- Eq. (26): the displacement row multiplies (h, b alpha, zeta), printed "{h, b-dot}".
- Eq. (32a): b alpha = (h_te - h_le)/2 (printed h_le - h_le); Eq. (32b) -h1 + h3 is right.
- Eq. (39): H = [3/2 - r, -1, 1/2 + r] (printed with a misplaced bracket).
- Eq. (48): K' multiplies {h}, not {h-dot}; Eq. (53): the lag rows start with -H (printed "-II").
Every printed matrix of Eqs. (35-46) is then reproduced to rounding (1e-12 relative: the same
arithmetic in a different order).
"""

import math

import numpy as np
import pytest

from flutterwatch.predictor.aero.strip import T_CAMBERED, strip_aic
from flutterwatch.predictor.model import Strip

CASES = [(2 * math.pi, 0.25, 0.0), (5.3, 0.31, 20.0), (4.1, 0.18, -35.0)]
B, DY, S, BR = 3.0, 2.0, 50.0, 2.5


@pytest.mark.parametrize("cla,xi,sweep", CASES)
def test_cambered_strip_matches_eqs_35_to_40(cla, xi, sweep):
    s = Strip(B, DY, cla, xi, sweep, "cambered")
    r = s.r
    a = strip_aic(s, S, BR)
    f, fr, pi = B * DY / S, BR * DY / S, math.pi
    eq35 = 2 * cla * fr * np.array(
        [[2 * xi - 2, -8 * xi + 8, 6 * xi - 6], [1, -4, 3], [-2 * xi, 8 * xi, -6 * xi]]
    ) + 8 * pi * fr * np.array([[1, -2, 1], [-1, 2, -1], [0, 0, 0]])
    eq36 = cla * f * np.array(
        [
            [-2 * (3 - 2 * r) * (1 - xi), 4 * (1 - xi), -2 * (1 + 2 * r) * (1 - xi)],
            [3 - 2 * r, -2, 1 + 2 * r],
            [-2 * (3 - 2 * r) * xi, 4 * xi, -2 * (1 + 2 * r) * xi],
        ]
    ) + pi * f * np.array([[3 - 2 * r, -4, 2 * r + 1], [2, 0, -2], [2 * r - 3, 4, -2 * r - 1]])
    eq37 = (pi / 12) * (B**2 * DY / (BR * S)) * np.array([[-11, 4, -5], [4, -8, 4], [-5, 4, -11]])
    eq38 = 2 * cla * f * np.array([2 * xi - 2, 1, -2 * xi])
    np.testing.assert_allclose(a.c_hs, eq35, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.c_hdh, eq36, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.c_hd2h, eq37, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.c_hb, eq38, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.h, [1.5 - r, -1, 0.5 + r], rtol=1e-12)  # Eq. (39)
    np.testing.assert_allclose(
        a.w_over_v * B, [1, -4, 3], rtol=1e-12
    )  # Eq. (40), W = (V/b)[1 -4 3]


@pytest.mark.parametrize("cla,xi,sweep", CASES)
def test_rigid_strip_matches_eqs_41_to_46(cla, xi, sweep):
    s = Strip(B, DY, cla, xi, sweep, "rigid")
    r = s.r
    a = strip_aic(s, S, BR)
    f, fr, pi = B * DY / S, BR * DY / S, math.pi
    eq41 = 2 * cla * fr * np.array([[1.5 - 2 * xi, 2 * xi - 1.5], [2 * xi - 0.5, 0.5 - 2 * xi]])
    eq42 = cla * f * np.array(
        [[(1 - r) * (4 * xi - 3), r * (4 * xi - 3)], [(1 - r) * (1 - 4 * xi), r * (1 - 4 * xi)]]
    ) + 2 * pi * f * np.array([[1 - r, r - 1], [r, -r]])
    eq43 = -(pi / 4) * (B**2 * DY / (BR * S)) * np.array([[3, 1], [1, 3]])
    eq44 = 2 * cla * f * np.array([2 * xi - 1.5, 0.5 - 2 * xi])
    np.testing.assert_allclose(a.c_hs, eq41, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.c_hdh, eq42, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.c_hd2h, eq43, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.c_hb, eq44, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.h, [1 - r, r], rtol=1e-12)  # Eq. (45)
    np.testing.assert_allclose(a.w_over_v * B, [-1, 1], rtol=1e-12)  # Eq. (46)


def test_force_transform_is_transpose_of_displacement_transform():
    # Eq. (27) maps (F1, F2, F3) to (L, M, N); its inverse Eq. (28) must equal T^T of Eq. (34).
    eq27 = np.array([[1, 1, 1], [0, 0.5, 1], [0.75, 1, 0.75]])  # M row in units of b
    eq28 = np.array([[2.5, -1, -2], [-3, 0, 4], [1.5, 1, -2]])
    np.testing.assert_allclose(np.linalg.inv(eq27), eq28, atol=1e-12)
    np.testing.assert_allclose(eq28, T_CAMBERED.T, atol=0)


def test_yates_r_reduces_to_one_for_incompressible_unswept_quarter_chord():
    assert Strip(1.0, 1.0).r == pytest.approx(1.0, abs=1e-15)  # Eq. (25) with c_la = 2 pi, xi = 1/4
