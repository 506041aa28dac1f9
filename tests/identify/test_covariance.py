"""Streaming covariances: exact against the definition, block-size invariant, bounded windows."""

import numpy as np
import pytest

from flutterwatch.identify import ssi
from flutterwatch.identify.covariance import CovarianceAccumulator
from flutterwatch.identify.ssi import SSICov
from tests.identify.synthetic import simulate_modal


def direct(y, refs, n_lags, lead_from=0):
    """R_l = 1/N_l sum_{k+l >= lead_from} y_{k+l} y_k^ref^T - m m^ref^T (the definition)."""
    p, out = y.shape[1], []
    lead = y[lead_from:]
    m = lead.mean(0)
    for lag in range(n_lags + 1):
        start = max(lead_from, lag)
        a, b = y[start:], y[start - lag : len(y) - lag][:, refs]
        out.append(a.T @ b / len(a) - np.outer(m, m[refs]))
    return np.array(out).reshape(n_lags + 1, p, len(refs))


def random_split(n, rng):
    cuts = np.sort(rng.choice(np.arange(1, n), size=min(n - 1, 60), replace=False))
    return np.split(np.arange(n), cuts)


def test_matches_definition_and_any_block_sizes():
    rng = np.random.default_rng(0)
    y = rng.standard_normal((3000, 4)) + 0.3  # with an offset: the mean term matters
    refs = (1, 3)
    batch = CovarianceAccumulator(4, 15, refs, block_length=700, n_blocks=3)
    batch.update(y)
    want = direct(y, list(refs), 15)
    got = batch.snapshot().covariances()
    # same sums in another order: rounding only, ~1e-16 relative per term
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())

    for trial in range(3):
        acc = CovarianceAccumulator(4, 15, refs, block_length=700, n_blocks=3)
        # start with blocks shorter than the lag count (the tail is then shorter than n_lags)
        head = np.cumsum(rng.integers(1, 4, size=20))
        for idx in np.split(np.arange(head[-1]), head[:-1]):
            acc.update(y[idx])
        for idx in random_split(len(y) - head[-1], rng):
            acc.update(y[head[-1] + idx])
        acc.update(y[:0])  # an empty block is harmless
        s1, s2 = acc.snapshot(), batch.snapshot()
        np.testing.assert_array_equal(s1.n, s2.n)  # same sub-block boundaries
        np.testing.assert_array_equal(s1.pairs, s2.pairs)
        np.testing.assert_allclose(s1.sums, s2.sums, rtol=1e-12, atol=1e-12 * np.abs(s2.sums).max())


@pytest.mark.parametrize(
    ("p", "refs", "n_lags"), [(10, tuple(range(10)), 25), (4, (1, 3), 14), (3, (2,), 1)]
)
def test_single_precision_products_match_the_definition(p, refs, n_lags):
    """``single=True``: float32 products (paired two lags a product for pieces of >= 1024
    samples, one product per lag for shorter ones), float64 sums. Against the definition to
    float32 rounding, whatever the block sizes: long pieces (batch), short ones and the start
    of the record (tail shorter than the lags); odd and even lag counts, reference subsets."""
    rng = np.random.default_rng(7)
    y = rng.standard_normal((12_000, p)) @ rng.standard_normal((p, p))  # correlated channels
    want = direct(y, list(refs), n_lags)
    scale = np.abs(want).max()
    batch = CovarianceAccumulator(p, n_lags, refs, block_length=5_000, n_blocks=4, single=True)
    batch.update(y)  # pieces of ~1000-5000 samples: the paired products
    double = CovarianceAccumulator(p, n_lags, refs, block_length=5_000, n_blocks=4)
    double.update(y)
    streamed = CovarianceAccumulator(p, n_lags, refs, block_length=5_000, n_blocks=4, single=True)
    head = np.cumsum(rng.integers(1, 4, size=20))  # blocks shorter than the lags first
    for idx in np.split(np.arange(head[-1]), head[:-1]):
        streamed.update(y[idx])
    for idx in random_split(len(y) - head[-1], rng):
        streamed.update(y[head[-1] + idx])
    for acc in (batch, streamed):
        snap = acc.snapshot()
        np.testing.assert_array_equal(snap.pairs, double.snapshot().pairs)
        err = np.abs(snap.covariances() - want).max() / scale
        # float32: 2^-24 = 6e-8 per rounding; measured 1-2e-7 of the largest covariance
        assert err < 1e-6
        assert err > 1e-12  # (single precision was used: double gives ~1e-16)
    # the paired and the per-lag products agree as closely (the odd lags' two corrections)
    s1, s2 = batch.snapshot(), streamed.snapshot()
    np.testing.assert_allclose(
        s1.sums.sum(0), s2.sums.sum(0), rtol=0, atol=1e-6 * np.abs(s2.sums).max()
    )


def test_single_precision_falls_back_for_samples_float32_cannot_hold():
    """A channel in units whose squares underflow float32 (1e-25: squares 1e-50 < 1e-38) or
    overflow it (1e25): that piece's products are taken in double, so every channel's
    covariances stay exact to double rounding relative to its own scale."""
    rng = np.random.default_rng(8)
    y = rng.standard_normal((6_000, 3))
    for scale in (1e-25, 1e25):
        ys = y * np.array([1.0, scale, 1.0])
        acc = CovarianceAccumulator(3, 9, (0, 1, 2), block_length=3_000, n_blocks=4, single=True)
        acc.update(ys)
        got, want = acc.snapshot().covariances(), direct(ys, [0, 1, 2], 9)
        norm = np.sqrt(np.outer(np.diag(want[0]), np.diag(want[0])))  # per channel pair
        assert np.abs((got - want) / norm).max() < 1e-12


def test_growing_mode_merges_and_keeps_the_total():
    rng = np.random.default_rng(1)
    y = rng.standard_normal((10_000, 2))
    acc = CovarianceAccumulator(2, 5, (0, 1), block_length=100, n_blocks=4)
    for idx in random_split(len(y), rng):
        acc.update(y[idx])
        assert len(acc._groups) < 2 * 4  # bounded memory: never 2 n_blocks complete groups kept
    snap = acc.snapshot()
    # 10000 = 100 * 2^k doubling: 8 groups of 100 -> 4 of 200 ... complete groups are equal
    assert len(set(snap.n[:-1].tolist())) == 1 and 4 <= snap.n_groups <= 8
    np.testing.assert_allclose(snap.covariances(), direct(y, [0, 1], 5), atol=1e-13)


def test_a_long_batch_is_taken_in_sub_blocks_of_the_final_length(monkeypatch):
    """One update of a record needing several doublings: the merges are done first, so the
    products run over sub-blocks of the final length, with the same boundaries and sums as
    small blocks fed one by one (which merge as they go)."""
    rng = np.random.default_rng(5)
    y = rng.standard_normal((20_011, 3))
    refs = (0, 2)
    streamed = CovarianceAccumulator(3, 9, refs, block_length=37, n_blocks=4)
    for idx in random_split(len(y), rng):
        streamed.update(y[idx])
    batch = CovarianceAccumulator(3, 9, refs, block_length=37, n_blocks=4)
    batch.update(y[:500])  # some sub-blocks first: they are merged into the final length too
    calls = []
    add = CovarianceAccumulator._add
    monkeypatch.setattr(
        CovarianceAccumulator, "_add", lambda s, seg: (calls.append(1), add(s, seg))
    )
    batch.update(y[500:])
    s1, s2 = batch.snapshot(), streamed.snapshot()
    assert batch.block_length == streamed.block_length == 37 * 2**7  # 4736: 4 complete + partial
    np.testing.assert_array_equal(s1.n, s2.n)
    np.testing.assert_array_equal(s1.pairs, s2.pairs)
    np.testing.assert_allclose(s1.sums, s2.sums, rtol=1e-12, atol=1e-12 * np.abs(s2.sums).max())
    np.testing.assert_allclose(s1.covariances(), direct(y, list(refs), 9), atol=1e-13)
    # one call per final sub-block (5), not one per 37-sample sub-block at the start
    assert len(calls) <= 6


def test_sliding_window_covers_exactly_the_last_sub_blocks():
    rng = np.random.default_rng(2)
    y = rng.standard_normal((5_050, 3))
    acc = CovarianceAccumulator(3, 7, (0,), block_length=500, n_blocks=4, sliding=True)
    for idx in random_split(len(y), rng):
        acc.update(y[idx])
    snap = acc.snapshot()
    # 10 complete blocks of 500 seen; the last 4 kept, the 50-sample partial one merged in
    assert snap.n_samples == 4 * 500 + 50
    want = direct(y, [0], 7, lead_from=len(y) - snap.n_samples)
    np.testing.assert_allclose(snap.covariances(), want, atol=1e-13)


def test_leave_one_out_equals_the_record_without_that_block():
    rng = np.random.default_rng(3)
    y = rng.standard_normal((2_000, 2))
    acc = CovarianceAccumulator(2, 3, (0, 1), block_length=500, n_blocks=8)
    acc.update(y)
    snap = acc.snapshot()
    # deleting the first block: pairs whose leading sample lies in 500..1999
    np.testing.assert_allclose(
        snap.covariances(exclude=0), direct(y, [0, 1], 3, lead_from=500), atol=1e-13
    )


@pytest.mark.parametrize(
    ("band", "single"), [((1.0, 20.0), True), ((1.0, 20.0), False), ((0.0, 5.0), False)]
)
def test_estimator_blocks_equal_batch(band, single, monkeypatch):
    """Decimation and high-pass carry state: any block sizes give the batch covariances and modes
    (to rounding: double precision ~1e-15, the high-passed default's single-precision products
    ~1e-7 of the sums)."""
    monkeypatch.setattr(ssi, "SINGLE_PRODUCTS", single)
    y, _ = simulate_modal(
        [3.0, 4.1], [0.02, 0.03], [[1, 0.4], [0.5, -1], [-0.7, 0.6]], 200.0, 200.0, seed=4
    )
    batch = SSICov(200.0, band=band).partial_fit(y)
    streamed = SSICov(200.0, band=band)
    rng = np.random.default_rng(5)
    for idx in random_split(len(y), rng):
        streamed.partial_fit(y[idx])
    assert batch.decimation == (13 if band[1] == 5.0 else 3)  # rate >= 3 x band top
    assert batch.covariances_.single is single  # single only where a high-pass is
    cb = batch.covariances_.snapshot().covariances()
    cs = streamed.covariances_.snapshot().covariances()
    # single: float32 rounding (2^-24 = 6e-8) of sums over pieces of <= ~4000 samples
    tol = 2e-6 if single else 1e-12
    np.testing.assert_allclose(cs, cb, rtol=0, atol=tol * np.abs(cb).max())
    eb, es = batch.estimate(), streamed.estimate()
    assert len(eb.modes) == len(es.modes) >= 1
    for a, b in zip(eb.modes, es.modes):
        if single:  # moved by far less than their own uncertainty
            assert abs(a.frequency_hz - b.frequency_hz) < 1e-3 * a.frequency_hz_std
            assert abs(a.damping_ratio - b.damping_ratio) < 1e-3 * a.damping_ratio_std
        else:
            # covariances equal to ~1e-15 propagate to the poles amplified by at most ~1e4
            assert a.frequency_hz == pytest.approx(b.frequency_hz, rel=1e-9)
            assert a.damping_ratio == pytest.approx(b.damping_ratio, rel=1e-7)
        # (the sigma: a ratio of the sub-blocks' differences, each ~1/sqrt(n_blocks) of the sums)
        assert a.damping_ratio_std == pytest.approx(
            b.damping_ratio_std, rel=1e-3 if single else 1e-5
        )
