"""The sizing rule, the sub-band plans, the merge and the sizing flags (issue 11).

Analytic tier: the rule's numbers follow from its definition (decimated rate >= 3 x band top;
longest lag (2 i - 1) / rate >= 2 periods of the band bottom); the plans cover the range with
cores that partition it. Synthetic tier: a three-mode record identified in sub-bands gives each
mode once, within 5 sigma (the tests' scaling bound of test_ssi.py) -- and a mode whose lags
span less than 2 of its periods is flagged ``short_lags``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flutterwatch.identify.bands import (
    SubBand,
    octave_bands,
    plan_bands,
    predicted_bands,
)
from flutterwatch.identify.multiband import MultiBandSSI, default_estimator
from flutterwatch.identify.sizing import LAG_PERIODS, default_block_rows, lag_span_s
from flutterwatch.identify.ssi import SSICov
from flutterwatch.service.errors import ConfigError
from tests.identify.synthetic import simulate_modal


@pytest.mark.parametrize(
    "rate, band",
    [(200.0, (2.0, 8.0)), (512.0, (10.0, 40.0)), (2000.0, (1.0, 4.0)), (200.0, (20.0, 80.0))],
)
def test_decimation_and_block_rows_follow_the_rule(rate, band):
    est = SSICov(rate, band=band, max_order=20).partial_fit(
        np.random.default_rng(0).standard_normal((4000, 4))
    )
    q = est.decimation
    # as far as the band allows (no decimation when even the input rate is < 3 x the top)
    assert rate / q >= 3 * band[1] > rate / (q + 1) or (q == 1 and rate < 3 * band[1])
    span = lag_span_s(est.block_rows_, est.rate_out_hz_)
    assert span * band[0] >= LAG_PERIODS  # lags span 2 periods of the band bottom ...
    # ... with the fewest rows that do (or what the order needs: 20 / 4 + 2 = 7)
    assert est.block_rows_ == max(7, math.ceil((LAG_PERIODS * est.rate_out_hz_ / band[0] + 1) / 2))


def test_block_rows_are_capped_and_short_lags_then_flagged():
    # a band from 0.05 Hz would need 2000 rows at 100 Hz: capped at 60 -> lags 1.19 s
    assert default_block_rows(100.0, 0.05, 40, 4, 4) == 60
    assert default_block_rows(100.0, 0.05, 40, 10, 10) == 40  # Hankel <= 400 rows
    fn, zeta, T = 1.0, 0.02, 600.0
    y, _ = simulate_modal(
        [fn, 6.0], [zeta, 0.02], [[1.0, 0.5], [0.4, -1.0], [0.8, 0.7]], 40.0, T, seed=3
    )
    ident = SSICov(40.0, band=(0.5, 12.0), block_rows=14, max_order=20).partial_fit(y).estimate()
    by_f = {round(m.frequency_hz): m for m in ident.modes}
    # lags to 27 / 40 = 0.675 s: 0.68 periods of 1 Hz (flagged), 4 periods of 6 Hz (not)
    assert "short_lags" in by_f[1].quality
    assert "short_lags" not in by_f[6].quality
    ident = SSICov(40.0, band=(0.5, 12.0), max_order=20).partial_fit(y).estimate()
    assert all("short_lags" not in m.quality for m in ident.modes)


def test_octave_plan_cores_partition_the_range():
    bands = octave_bands(0.5, 80.0)
    assert bands[0].lo_hz == 0.5 and bands[-1].hi_hz == pytest.approx(80.0)
    for a, b in zip(bands, bands[1:]):
        assert a.core_hi_hz == pytest.approx(b.core_lo_hz)
        assert b.lo_hz / a.lo_hz <= 2.0 + 1e-9  # at most an octave apart
    for b in bands:
        assert b.hi_hz / b.lo_hz == pytest.approx(4.0)  # two octaves wide
        # inner cores are >= 2^(1/2) from their own band's edges
        if b is not bands[0]:
            assert b.core_lo_hz / b.lo_hz >= math.sqrt(2) - 1e-9
        if b is not bands[-1]:
            assert b.hi_hz / b.core_hi_hz >= math.sqrt(2) - 1e-9
    assert octave_bands(2.0, 8.0) == (SubBand(2.0, 8.0, 2.0, 8.0),)  # two octaves: one band
    # the last sub-band ends at hi exactly: lo 2^(k step) x 4 rounding below hi made its core
    # end above it (a ConfigError for ~15 % of random ranges)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        hi = float(np.exp(rng.uniform(0.0, 8.0)))
        lo = float(hi * 2.0 ** -rng.uniform(2.6, 12.0))
        bands = octave_bands(lo, hi)
        assert bands[0].lo_hz == lo and bands[-1].hi_hz == hi == bands[-1].core_hi_hz


def test_the_default_plan_ends_its_sub_bands_where_the_decimation_lands():
    # with the rate, every sub-band but the top one is decimated to exactly OVERSAMPLING x its
    # top; two octaves wide (the lowest 1-2.25, from lo); consecutive tops 2^0.68..2.4 apart
    from flutterwatch.identify.bands import MAX_ALIGNED_STEP
    from flutterwatch.identify.preprocess import OVERSAMPLING, choose_decimation

    assert [round(b.hi_hz, 3) for b in plan_bands(200.0)] == [
        2.083,
        4.167,
        8.333,
        16.667,
        33.333,
        80.0,
    ]
    # the default range's first step is MAX_ALIGNED_STEP exactly (0.4 x rate to rate / 6): at
    # 512 Hz it rounded above it, and a 42.7-171 Hz sub-band at the full rate crept in
    assert [round(b.hi_hz, 3) for b in plan_bands(512.0)][-3:] == [42.667, 85.333, 204.8]
    assert len(plan_bands(512.0)) == 8
    rng = np.random.default_rng(0)
    for _ in range(2000):
        rate = float(np.exp(rng.uniform(np.log(20.0), np.log(20_000.0))))
        hi = float(rate * rng.uniform(0.01, 0.4))
        lo = float(hi * 2.0 ** -rng.uniform(2.6, 12.0))
        bands = plan_bands(rate, (lo, hi))
        assert bands[0].lo_hz == lo and bands[-1].hi_hz == hi
        for a, b in zip(bands, bands[1:]):
            assert a.core_hi_hz == pytest.approx(b.core_lo_hz)
            assert 2.0**0.67 < b.hi_hz / a.hi_hz <= MAX_ALIGNED_STEP * (1 + 1e-9)
        for b in bands[:-1]:
            q = choose_decimation(rate, b.band)
            assert rate / q == pytest.approx(OVERSAMPLING * b.hi_hz, rel=1e-9)
        for b in bands[1:]:
            assert b.hi_hz / b.lo_hz == pytest.approx(4.0)
        assert 1.98 < bands[0].hi_hz / bands[0].lo_hz <= 2.0**2.25 * (1 + 1e-9)


def test_predicted_plan_groups_close_modes():
    bands = predicted_bands([3.0, 7.3, 11.8, 13.2, 90.0], 0.5, 80.0)
    assert [b.predicted for b in bands] == [(3.0,), (7.3,), (11.8, 13.2)]  # 90 Hz out of range
    assert bands[0].band == (1.5, 6.0)
    assert bands[2].band == pytest.approx((5.9, 26.4))
    assert bands[0].core_hi_hz == pytest.approx(math.sqrt(3.0 * 7.3))
    assert predicted_bands([], 1.0, 10.0) == ()
    # no prediction inside: the octave plan
    assert plan_bands(200.0, (1.0, 4.0), [50.0]) == octave_bands(1.0, 4.0)
    with pytest.raises(ConfigError):
        plan_bands(200.0, (1.0, 90.0))


def test_multiband_finds_each_mode_once_within_its_sigma():
    fn = [1.2, 4.0, 15.0]
    zeta = [0.02, 0.015, 0.01]
    shapes = [[1.0, 0.6, 0.3], [0.5, -0.8, 1.0], [0.2, 1.0, -0.6], [0.9, 0.1, 0.8]]
    T = 600.0
    y, truth = simulate_modal(fn, zeta, shapes, 100.0, T, seed=7)
    est = default_estimator(100.0, channels=("a", "b", "c", "d"))
    assert isinstance(est, MultiBandSSI) and len(est.bands) > 1
    ident = est.partial_fit(y).estimate()
    assert len(ident.bands) == len(est.bands)
    for k, f in enumerate(truth.frequency_hz):
        near = [m for m in ident.modes if abs(m.frequency_hz / f - 1) < 0.05]
        assert len(near) == 1, (f, [m.frequency_hz for m in ident.modes])  # no edge duplicate
        m = near[0]
        s = 1 / math.sqrt(2 * math.pi * zeta[k] * fn[k] * T)  # sigma_zeta / zeta, c = 1
        assert abs(m.damping_ratio - zeta[k]) < 5 * zeta[k] * s
        assert abs(m.damping_ratio - zeta[k]) < 3 * m.damping_ratio_std
        assert not set(m.quality) & {"short_lags", "cut_band", "near_band_edge"}
    assert sum(b.n_modes for b in ident.bands) == len(ident.modes)


def test_a_mode_its_owner_rejects_comes_from_the_overlapping_sub_band(monkeypatch):
    # two overlapping sub-bands see the 4 Hz mode; it lies in the core of the upper one, whose
    # uncertainty step is made to reject it (as a too-uncertain frequency does on a hard record):
    # the lower sub-band, which skipped it as owned, must then give it, with its sigma
    fn, zeta = [2.0, 4.0], [0.02, 0.015]
    shapes = [[1.0, 0.5], [0.6, -0.8], [0.3, 1.0]]  # (channels, modes)
    y, truth = simulate_modal(fn, zeta, shapes, 50.0, 600.0, seed=3)
    lower = SubBand(1.0, 6.0, 1.0, 3.0)
    upper = SubBand(1.5, 8.0, 3.0, 8.0)
    est = MultiBandSSI(50.0, [lower, upper], channels=("a", "b", "c"))
    est.partial_fit(y)
    owner = est.estimators_[1]
    assert owner.band == upper.band
    real_finish = SSICov.finish

    def reject_4hz(self, nom, wanted=None):
        if self is not owner:
            return real_finish(self, nom, wanted)
        return real_finish(
            self, nom, lambda f: abs(f - 4.0) > 0.2 and (wanted is None or wanted(f))
        )

    monkeypatch.setattr(SSICov, "finish", reject_4hz)
    ident = est.estimate()
    near = [m for m in ident.modes if abs(m.frequency_hz / 4.0 - 1) < 0.05]
    assert len(near) == 1, [m.frequency_hz for m in ident.modes]
    m = near[0]
    assert abs(m.frequency_hz - truth.frequency_hz[1]) < 3 * m.frequency_hz_std
    assert abs(m.damping_ratio - zeta[1]) < 3 * m.damping_ratio_std
    # without the fallback the lower sub-band would not have computed it (owned by the upper)
    nom_lower = est.estimators_[0].nominal()
    assert any(abs(n.frequency_hz - 4.0) < 0.2 for n in nom_lower.modes)


def test_merge_drops_modes_of_no_followed_core_for_every_estimator():
    # the plan around followed predictions at 3 and 12 Hz, a mode predicted at 21 Hz not
    # followed (its midpoint cuts the upper core at 15.9 Hz); a mode found at 21 Hz, inside the
    # upper sub-band but outside its core, is dropped, whichever estimator found it (merge serves
    # SSI, the input-output fit and ERA alike: ERA once gave the demo a mode-6 alarm this way)
    from flutterwatch.identify.estimate import ModalEstimate
    from flutterwatch.identify.multiband import merge
    from flutterwatch.identify.result import Identification
    from flutterwatch.identify.stabilisation import StabilisationDiagram

    plan = predicted_bands([3.0, 12.0], 0.5, 80.0, [21.0])
    assert all(b.predicted for b in plan) and plan[1].hi_hz > 21.0 > plan[1].core_hi_hz

    def est(f, shape):
        return ModalEstimate(f, 0.01, 0.02, 0.002, np.array(shape, complex), ("a", "b"))

    def ident(*modes):
        return Identification(modes, StabilisationDiagram((), (0.0, 80.0)), 100.0, 1000, 10.0, 8)

    got, owners = merge([(plan[1], ident(est(12.0, [1, 0]), est(21.0, [0, 1])))], plan=plan)
    assert [m.frequency_hz for m in got] == [12.0] and owners == (plan[1],)
    # without the plan (or with an octave plan, which follows nothing) every mode is kept
    got, _ = merge([(plan[1], ident(est(12.0, [1, 0]), est(21.0, [0, 1])))])
    assert [m.frequency_hz for m in got] == [12.0, 21.0]
    octave = octave_bands(0.5, 80.0)
    band = next(b for b in octave if b.lo_hz < 12.0 and b.hi_hz > 21.0)
    got, _ = merge([(band, ident(est(12.0, [1, 0]), est(21.0, [0, 1])))], plan=octave)
    assert [m.frequency_hz for m in got] == [12.0, 21.0]
