"""SSI-COV on synthetic data with known poles (exact ZOH discretisation, seeded noise).

Tolerances from record length. For a mode of frequency f and damping ratio zeta, the modal
covariance decays as exp(-zeta 2 pi f tau): its correlation time is tau_c = 1 / (2 pi zeta f), so
a record of length T holds about T / tau_c = 2 pi zeta f T statistically independent stretches,
and any parameter estimated from the covariances has a relative random error ~ c / sqrt(2 pi zeta
f T) with c of order one. Damping ratio: sigma_zeta / zeta ~ c / sqrt(2 pi zeta f T). Frequency:
the half-power bandwidth is 2 zeta f, and the peak is located to the same relative precision of
the bandwidth, so sigma_f / f ~ c zeta / sqrt(2 pi zeta f T). bench/bench_identify.py measures
c ~ 1.3-1.6 for this estimator; the tests allow 5 / sqrt(2 pi zeta f T) (>= 3 sigma for c <= 1.6).
"""

import math

import numpy as np
import pytest

from flutterwatch.identify.multiband import default_estimator
from flutterwatch.identify.shapes import mac
from flutterwatch.identify.ssi import SSICov, identify
from flutterwatch.service.errors import ConfigError, DataError
from tests.identify.synthetic import simulate_modal


def scale(zeta, f, t):
    return 1.0 / math.sqrt(2 * math.pi * zeta * f * t)


def only_match(modes, f, rel=0.05):
    hits = [m for m in modes if abs(m.frequency_hz - f) < rel * f]
    assert len(hits) == 1, [m.frequency_hz for m in modes]
    return hits[0]


@pytest.mark.parametrize("shape", [[[1.0]], [[1.0], [0.6], [-0.8]]], ids=["1ch", "3ch"])
def test_single_dof_within_record_length_tolerance(shape):
    fn, zeta, T = 4.0, 0.015, 600.0
    y, truth = simulate_modal([fn], [zeta], shape, 50.0, T, seed=11)
    ident = identify(y, 50.0, band=(0.5, 12.0))
    assert len(ident.modes) == 1  # nothing invented besides the one mode
    m = ident.modes[0]
    s = scale(zeta, fn, T)
    assert abs(m.damping_ratio - zeta) < 5 * zeta * s
    assert abs(m.frequency_hz - truth.frequency_hz[0]) < 5 * zeta * s * fn
    # the reported sigma has the expected magnitude (c in [0.5, 3])
    assert 0.5 * zeta * s < m.damping_ratio_std < 3 * zeta * s
    assert 0.5 * zeta * s * fn < m.frequency_hz_std < 3 * zeta * s * fn
    assert m.quality == ()


def test_four_modes_two_of_them_close():
    fn = np.array([2.0, 2.15, 5.0, 9.0])  # the first two 7.5 % apart: bandwidths 2 zeta f ~ 4 %
    zeta = np.array([0.02, 0.02, 0.015, 0.01])
    x = np.linspace(0.1, 1.0, 6)[:, None]
    shapes = np.hstack(
        [np.sin(np.pi / 2 * x), np.cos(3 * x), np.sin(2.5 * np.pi * x), np.sin(4.2 * np.pi * x)]
    )
    T = 600.0
    y, truth = simulate_modal(fn, zeta, shapes, 40.0, T, seed=7)
    ident = identify(y, 40.0, band=(0.5, 12.0))
    assert len(ident.modes) == 4, [m.frequency_hz for m in ident.modes]
    for k in range(4):
        m = only_match(ident.modes, truth.frequency_hz[k], rel=0.03)
        s = scale(zeta[k], fn[k], T)
        assert abs(m.damping_ratio - zeta[k]) < 5 * zeta[k] * s, k
        assert abs(m.frequency_hz - truth.frequency_hz[k]) < 5 * zeta[k] * s * fn[k], k
        # shapes: MAC with the truth; 5 % sensor noise and 600 s keep the error small
        assert mac(m.shape, shapes[:, k]) > 0.95, k
    # the diagram holds every order and marks the selected poles
    d = ident.diagram
    assert d.orders == tuple(range(2, 41, 2))
    assert {int(v) for row in d.rows for v in row.mode if v >= 0} == {0, 1, 2, 3}


def test_sliding_window_bounded_and_tracks_the_recent_data():
    """Damping changes half-way; the sliding window sees only the new system."""
    rate, T = 50.0, 400.0
    y1, _ = simulate_modal([4.0], [0.04], [[1.0], [0.5]], rate, T, seed=1)
    y2, _t2 = simulate_modal([4.0], [0.01], [[1.0], [0.5]], rate, T, seed=2)
    est = SSICov(rate, band=(0.5, 12.0), window_s=200.0, block_duration_s=20.0)
    for y in (y1, y2):
        for blk in np.array_split(y, 40):
            est.partial_fit(blk)
            assert len(est.covariances_._groups) <= 10  # window / block duration
    m = only_match(est.estimate().modes, 4.0)
    s = scale(0.01, 4.0, 200.0)
    assert abs(m.damping_ratio - 0.01) < 5 * 0.01 * s  # the 0.04 half is forgotten


def test_bad_data_gives_clear_errors():
    rate = 50.0
    y, _ = simulate_modal([4.0], [0.02], [[1.0], [0.5]], rate, 100.0, seed=3)
    est = SSICov(rate, band=(0.5, 12.0))
    bad = y.copy()
    bad[10, 1] = np.nan
    with pytest.raises(DataError, match="non-finite.*sample 10, channel 1"):
        est.partial_fit(bad)
    with pytest.raises(DataError, match="no data"):
        est.estimate()
    with pytest.raises(DataError, match="too short"):
        SSICov(rate, band=(0.5, 12.0)).partial_fit(y[:500]).estimate()
    const = y.copy()
    const[:, 0] = 1.5
    with pytest.raises(DataError, match="constant channel.*ch0"):
        SSICov(rate, band=(0.5, 12.0)).partial_fit(const).estimate()
    with pytest.raises(DataError, match="3 channels, expected 2"):
        SSICov(rate).partial_fit(y).partial_fit(np.zeros((5, 3)))


def test_clipped_channel_is_flagged_not_hidden():
    rate = 50.0
    y, _ = simulate_modal([4.0], [0.02], [[1.0], [0.5]], rate, 300.0, seed=3)
    y[:, 1] = np.clip(y[:, 1], -1.0, 1.0)  # ~ 30 % of samples saturated
    ident = identify(y, rate, band=(0.5, 12.0), channels=("a", "b"))
    assert ident.quality[0] == "clipped:b"
    assert all("clipped:b" in m.quality for m in ident.modes)
    # the default multi-band path tracks clipping once for all its sub-bands
    multi = default_estimator(rate, channels=("a", "b")).partial_fit(y).estimate()
    assert multi.quality[0] == "clipped:b"
    assert multi.modes and all("clipped:b" in m.quality for m in multi.modes)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"band": (5.0, 2.0)}, "band"),
        ({"band": (1.0, 30.0)}, "0.4"),
        ({"max_order": 7}, "max_order"),
        ({"references": (0, 0)}, "references"),
        ({"channels": ("a", "a")}, "channels"),
        ({"decimation": 0}, "decimation"),
        ({"window_s": -1.0}, "window_s"),
        ({"uncertainty": "bootstrap"}, "uncertainty"),
    ],
)
def test_config_validated_in_constructor(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        SSICov(50.0, **kwargs)
    with pytest.raises(ConfigError, match="rate_hz"):
        SSICov(-1.0)


def test_pure_noise_gives_no_modes():
    """White noise has no poles: whatever is reported would be invented."""
    rng = np.random.default_rng(9)
    ident = identify(rng.standard_normal((30_000, 3)), 50.0, band=(0.5, 12.0))
    assert ident.modes == ()
