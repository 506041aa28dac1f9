"""The discrete-time (Matsuzaki-Torii) flutter margin: Jury's inner determinant, known answers."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from flutterwatch.service.config import DiscreteMarginConfig, QualityConfig
from flutterwatch.service.steps.alarms import flutter_partner
from flutterwatch.service.steps.alarms.discrete_margin import (
    check_discrete_margin,
    discrete_margin_of_modes,
    discrete_margin_of_poles,
    discrete_poles,
    jury_inner_matrices,
)
from tests.service.steps.test_zw_partner import alarm_loci, exact_history


@pytest.mark.parametrize("n_modes", [2, 3, 4])
def test_product_form_equals_jurys_inner_determinant(n_modes):
    rng = np.random.default_rng(n_modes)
    for _ in range(20):
        r = rng.uniform(0.3, 0.999, n_modes)
        th = rng.uniform(0.05, 3.0, n_modes)
        z = np.concatenate([r * np.exp(1j * th), r * np.exp(-1j * th)])
        a = np.real(np.poly(z))
        x, y = jury_inner_matrices(a)
        det = np.linalg.det(x - y) / (1 - a[-1]) ** 2
        assert discrete_margin_of_poles(z) == pytest.approx(det, rel=1e-9)
        assert det > 0  # every pole inside the unit circle


def test_zero_exactly_at_flutter_and_negative_beyond():
    dt = 0.02
    f = [3.0, 7.0]
    assert discrete_margin_of_modes(f, [0.02, 0.05], dt) > 0
    assert abs(discrete_margin_of_modes(f, [0.0, 0.05], dt)) < 1e-12  # |z| = 1: flutter
    assert discrete_margin_of_modes(f, [-0.01, 0.05], dt) < 0
    # either mode: the margin needs no pair
    assert abs(discrete_margin_of_modes(f, [0.03, 0.0], dt)) < 1e-12
    # one pair alone: 1 - |z|^2 = 1 - exp(-2 zeta w_n dt)
    z = discrete_poles([3.0], [0.02], dt)
    assert discrete_margin_of_poles(z) == pytest.approx(1 - abs(z[0]) ** 2, rel=1e-12)


def test_typical_section_margin_extrapolates_to_the_predicted_flutter(tmp_path):
    al, _ = alarm_loci("typical_section.json", np.linspace(2.0, 200.0, 199), tmp_path)
    _, v_f = flutter_partner(al, 2)
    hist = exact_history(al, (1, 2), [x * v_f for x in (0.4, 0.5, 0.6, 0.7)])
    a = check_discrete_margin(hist, 0.75 * v_f, DiscreteMarginConfig(), QualityConfig(), [2])
    assert a is not None and a.mode == 2 and a.evidence["modes"] == [1, 2]
    margins = a.evidence["margins"]
    assert all(x > y > 0 for x, y in itertools.pairwise(margins))
    # from the exact predicted poles at 0.4-0.7 of the flutter speed: within 1 % (0.3 % measured;
    # with Wagner lags F_z is not exactly quadratic in q) and inside 2 sigma
    v = a.evidence["flutter_eas_m_s"]
    assert v == pytest.approx(v_f, rel=0.01)
    assert abs(v - v_f) <= 2 * a.evidence["flutter_eas_std_m_s"]
    assert a.alarm is None  # evaluated and reported; alarms are off by default
    cfg = dataclasses.replace(DiscreteMarginConfig(), alarm=True)
    hist = exact_history(al, (1, 2), [x * v_f for x in (0.5, 0.6, 0.7, 0.8, 0.9)])
    a = check_discrete_margin(hist, 0.95 * v_f, cfg, QualityConfig(), [2])
    assert a.alarm is not None and a.alarm.level == "warning"  # F_z = 0 before 1.15 x 0.95


def test_bah_margin_needs_no_pair(tmp_path):
    # the BAH wing's flutter partner (mode 1) cannot be identified: the discrete-time margin of
    # the modes that can be (2 and 4) still extrapolates to the flutter of mode 2: from exact
    # poles at 0.4-0.7 of it, within 5 % (3.1 % low measured: F_z follows mode 4 too)
    al, _ = alarm_loci("bah_wing.json", np.linspace(0.0, 1400.0, 141), tmp_path)
    _, v_f = flutter_partner(al, 2)
    hist = exact_history(al, (2, 4), [x * v_f for x in (0.4, 0.5, 0.6, 0.7)])
    a = check_discrete_margin(hist, 0.75 * v_f, DiscreteMarginConfig(), QualityConfig(), [2])
    assert a.mode == 2 and a.evidence["flutter_eas_m_s"] == pytest.approx(v_f, rel=0.05)
    # a mode missing at one test point leaves the fit to the modes present at all of them
    hist[1] = tuple(p for p in hist[1] if p.mode != 4)
    a = check_discrete_margin(hist, 0.75 * v_f, DiscreteMarginConfig(), QualityConfig(), [2])
    assert a.evidence["modes"] == [2]


def test_pairs_of_roots_are_all_in_the_product():
    z = discrete_poles([2.0, 5.0, 9.0], [0.03, 0.04, 0.05], 0.02)
    expect = np.prod([1 - a * b for a, b in itertools.combinations(z, 2)]) / (1 - np.prod(z)) ** 2
    assert discrete_margin_of_poles(z) == pytest.approx(expect.real, rel=1e-12)
