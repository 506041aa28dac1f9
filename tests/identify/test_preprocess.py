"""Decimation: the sub-bands' cascade against one filter per factor, block-size invariance."""

import numpy as np
import pytest

from flutterwatch.identify.preprocess import (
    LOWPASS_FRACTION,
    ClipTracker,
    DecimationCascade,
    Decimator,
)


def tone(f_hz, rate_hz, n):
    """Two channels of a tone, channel-major (2, n) as the streaming filters take them."""
    return np.ones((2, 1)) * np.sin(2 * np.pi * f_hz * np.arange(n) / rate_hz)[None, :]


def gain(y, f_hz, rate_hz):
    """Amplitude of the tone ``f_hz`` in channel 0 of ``y`` (its second half: the filter has
    settled)."""
    y = y[0, y.shape[1] // 2 :]
    t = np.arange(len(y)) / rate_hz
    basis = np.column_stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t)])
    coef = np.linalg.lstsq(basis, y, rcond=None)[0]
    return float(np.hypot(*coef))


def test_cascade_stages_take_each_factor_from_its_largest_divisor():
    c = DecimationCascade([4, 2, 32, 8, 16, 12, 7])
    assert c._parent == {2: 1, 4: 2, 7: 1, 8: 4, 12: 4, 16: 8, 32: 16}
    assert {q: s.q for q, s in c._stage.items()} == {2: 2, 4: 2, 7: 7, 8: 2, 12: 3, 16: 2, 32: 2}


@pytest.mark.parametrize("q", [2, 4, 8, 32])
def test_cascade_passes_the_band_and_stops_what_would_fold(q):
    """A tone at the sub-band's top (rate / (3 q)) passes at least as well as through the single
    low-pass of that factor (to 0.1 dB: the earlier stages' corners are >= 2x higher; the last
    stage, designed at a higher relative corner, is flatter up to it), and one that
    would fold onto it (from 2x the band top and above) is stopped by >= 35 dB, as the single
    filter's design promises (preprocess.OVERSAMPLING)."""
    rate, n = 200.0, 40_000 * q // 4
    top = rate / (3 * q)
    for f, want in ((top, "pass"), (2 * top * 1.01, "stop"), (rate / q - top, "stop")):
        x = tone(f, rate, n)
        cascaded = DecimationCascade([2**k for k in range(1, int(np.log2(q)) + 1)])(x)[q]
        single = Decimator(q)(x)
        g_c, g_s = gain(cascaded, f, rate / q), gain(single, f, rate / q)
        if want == "pass":
            assert g_s * 10 ** (-0.1 / 20) <= g_c <= 1.001, (q, f, g_c, g_s)
        else:
            assert g_c < 10 ** (-35 / 20), (q, f, g_c)
    assert LOWPASS_FRACTION * rate / (2 * q) >= 1.2 * top  # the corner the claim rests on


def test_cascade_gives_the_same_samples_for_any_block_sizes():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((3, 5_003)) + 2.0  # an offset: the start-up steady state matters
    factors = [2, 4, 6, 8, 12, 5]
    whole = DecimationCascade(factors)(x)
    parts = {q: [] for q in factors}
    c = DecimationCascade(factors)
    cuts = np.sort(rng.choice(np.arange(1, x.shape[1]), size=70, replace=False))
    for idx in np.split(np.arange(x.shape[1]), cuts):
        for q, y in c(x[:, idx]).items():
            if q in parts:
                parts[q].append(y)
    for q in factors:
        got = np.concatenate(parts[q], axis=1)
        assert got.shape == whole[q].shape == (3, len(range(0, x.shape[1], q)))
        np.testing.assert_allclose(got, whole[q], rtol=0, atol=1e-12)


def test_clip_tracker_counts_the_extremes_over_blocks():
    """``update_channels`` (channel-major blocks, as the estimators have them) keeps the running
    extremes and how many samples sit at them, whatever the block split (an extreme repeated in
    a later block adds to the count, a new one restarts it); a saturated channel is reported,
    an unsaturated one is not."""
    rng = np.random.default_rng(2)
    y = rng.standard_normal((5_000, 3))
    y[:, 1] = np.clip(y[:, 1], -1.0, 1.5)  # saturated: ~16 % at -1, ~7 % at 1.5
    chans = ClipTracker(3)
    for idx in np.array_split(np.arange(len(y)), [7, 1000, 1001, 3000]):
        chans.update_channels(np.ascontiguousarray(y[idx].T))
    np.testing.assert_array_equal(chans.max_, y.max(0))
    np.testing.assert_array_equal(chans.min_, y.min(0))
    np.testing.assert_array_equal(chans.n_at_max_, np.sum(y == y.max(0), axis=0))
    np.testing.assert_array_equal(chans.n_at_min_, np.sum(y == y.min(0), axis=0))
    assert chans.n_ == len(y)
    assert chans.n_at_min_[1] == np.sum(y[:, 1] == -1.0) > 500
    assert list(chans.clipped()) == [False, True, False]
