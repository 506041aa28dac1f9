"""Exciter signals: cycle counts, cut-off, impulse, multisine RMS and band, purity in time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flutterwatch.predictor.errors import ConfigError
from flutterwatch.simulator.excitation import (
    BurstRandom,
    Exciter,
    SineDwell,
    SineSweep,
    StickRap,
    burst_lines,
    burst_random,
    force_matrix,
    linear_sweep,
    log_sweep,
    sine_dwell,
    stick_rap,
)

FS = 2000.0


def _upward_crossings(x):
    return int(np.sum((x[:-1] < 0) & (x[1:] >= 0)))


def test_linear_sweep_cycle_count():
    # cycles = integral of f dt = (f0 + f1) T / 2 = 110 (counting may differ by one at the ends)
    t = np.arange(0, 21, 1 / FS)
    x = linear_sweep(t, 1.0, 10.0, 20.0, 3.0, start_s=0.5)
    assert abs(_upward_crossings(x) - 110) <= 1
    assert np.max(np.abs(x)) == pytest.approx(3.0, rel=1e-4)
    assert np.all(x[(t < 0.5) | (t >= 20.5)] == 0)


def test_log_sweep_cycle_count_and_end_frequency():
    # cycles = f0 T (k - 1) / ln k with k = f1/f0 = 20: 20 * 19 / ln 20 = 126.85
    t = np.arange(0, 20, 1 / FS)
    x = log_sweep(t, 1.0, 20.0, 20.0, 1.0)
    assert abs(_upward_crossings(x) - 19 * 20 / math.log(20)) <= 1
    # the last cycle lasts ~1/f1: its mean frequency is within 0.4 % of f1 and the crossings are
    # quantised to one sample (1/2000 s, 1 % of the period)
    up = t[1:][(x[:-1] < 0) & (x[1:] >= 0)]
    assert np.diff(up)[-1] == pytest.approx(1 / 20.0, rel=0.03)


def test_sine_dwell_cuts_off_at_a_zero_after_whole_cycles():
    d = SineDwell(3.3, 10.0, 2.0, start_s=1.0)
    assert d.cutoff_s == pytest.approx(1.0 + 33 / 3.3)
    t = np.arange(0, 15, 1 / FS)
    x = d.force(t)
    assert np.all(x[t >= d.cutoff_s] == 0)
    # the force goes to zero continuously: last on-sample within one sample's slope of 0
    last = x[t < d.cutoff_s][-1]
    assert abs(last) <= 2 * math.pi * 3.3 * 2.0 / FS
    assert _upward_crossings(np.where(t >= 1.0, x, 0) + 0.0) >= 32


def test_stick_rap_impulse():
    # impulse of a half-sine: 2 A w / pi (trapezoid, 400 intervals: error (pi/400)^2/12 = 5e-6)
    t = np.arange(0, 1, 1 / 20_000.0)
    x = stick_rap(t, 50.0, 0.02, start_s=0.1)
    assert np.trapezoid(x, t) == pytest.approx(2 * 50.0 * 0.02 / math.pi, rel=1e-4)
    assert np.all(x[(t < 0.1) | (t >= 0.12)] == 0)


def test_burst_random_rms_band_and_gating():
    rms, period, frac = 7.0, 2.0, 0.5
    fs = 256.0
    t = np.arange(0, 3 * period, 1 / fs)
    x = burst_random(t, rms, 2.0, 20.0, period, frac, seed=5)
    on = (t % period) < frac * period
    assert np.all(x[~on] == 0)
    first = x[(t < frac * period)]
    # a multisine with whole cycles in the on-time: discrete Parseval makes the RMS exact
    assert np.sqrt(np.mean(first**2)) == pytest.approx(rms, rel=1e-10)
    # its DFT over one burst has energy only in the band (lines every 1/on-time = 1 Hz)
    spec = np.abs(np.fft.rfft(first)) ** 2
    f = np.fft.rfftfreq(first.size, 1 / fs)
    inside = (f >= 2.0 - 1e-9) & (f <= 20.0 + 1e-9)
    assert spec[~inside].sum() < 1e-20 * spec[inside].sum()
    assert np.allclose(spec[inside], spec[inside][0], rtol=1e-8)  # flat amplitude spectrum
    # every burst is a fresh realisation
    second = x[(t >= period) & (t < period + frac * period)]
    assert not np.allclose(first, second)


def test_burst_random_is_a_pure_function_of_time():
    t = np.arange(0, 10, 1 / 128.0)
    whole = burst_random(t, 1.0, 1.0, 10.0, 2.0, 0.6, seed=3)
    pieces = np.concatenate(
        [burst_random(c, 1.0, 1.0, 10.0, 2.0, 0.6, seed=3) for c in np.array_split(t, 17)]
    )
    assert np.array_equal(whole, pieces)
    limited = burst_random(t, 1.0, 1.0, 10.0, 2.0, 0.6, seed=3, n_bursts=2)
    assert np.all(limited[t >= 4.0] == 0) and np.array_equal(limited[t < 4], whole[t < 4])


def test_force_matrix_places_and_weights_signals():
    t = np.arange(0, 1, 0.01)
    rap = StickRap(2.0, 0.1)
    sweep = SineSweep(1.0, 5.0, 1.0, 1.0)
    f = force_matrix(
        (Exciter(rap, ("b", "c"), (1.0, -2.0)), Exciter(sweep, ("b",))), ("a", "b", "c"), t
    )
    np.testing.assert_array_equal(f[:, 0], 0)
    np.testing.assert_allclose(f[:, 1], rap.force(t) + sweep.force(t))
    np.testing.assert_allclose(f[:, 2], -2 * rap.force(t))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: SineSweep(0.0, 5.0, 1.0, 1.0), "f0_hz must be"),
        (lambda: SineSweep(1.0, 5.0, 1.0, 1.0, spacing="cubic"), "spacing"),
        (lambda: SineDwell(3.0, -1.0, 1.0), "dwell_s must be"),
        (lambda: StickRap(1.0, 0.0), "width_s must be"),
        (lambda: BurstRandom(1.0, 5.0, 4.0, 1.0), "f_high_hz must be > f_low_hz"),
        (lambda: BurstRandom(1.0, 1.0, 1.2, 1.0, 0.5), "holds no line"),
        (lambda: BurstRandom(1.0, 1.0, 10.0, 1.0, 1.5), "on_fraction"),
        (lambda: BurstRandom(1.0, 1.0, 10.0, 1.0, seed=-1), "seed"),
        (lambda: Exciter(StickRap(1.0, 0.1), ()), "at least one"),
        (lambda: Exciter(StickRap(1.0, 0.1), ("a",), (1.0, 2.0)), "gains must match"),
        (
            lambda: force_matrix((Exciter(StickRap(1.0, 0.1), ("z",)),), ("a",), [0.0]),
            "'z' is not in the model",
        ),
        (lambda: burst_lines(1.0, 2.0, 0.0), "on_time_s"),
    ],
)
def test_excitation_errors(call, match):
    with pytest.raises(ConfigError, match=match):
        call()


def test_sine_dwell_function_matches_value():
    t = np.linspace(0, 3, 301)
    np.testing.assert_array_equal(sine_dwell(t, 2.0, 1.0, 4.0), SineDwell(2.0, 1.0, 4.0).force(t))
