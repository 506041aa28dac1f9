"""SampleBuffer.slice: the samples in a time range, from the newest blocks when they are in order.

The search from the newest block stops at the first block ending before the range; it is only
valid when the blocks come in time order, so the reference here is a plain filter over every
stored sample, for blocks in order and out of order (where the buffer must scan them all).
"""

from __future__ import annotations

import numpy as np
import pytest

from flutterwatch.service import wire
from flutterwatch.service.steps.identify_step import SampleBuffer

FS = 100.0
DT_NS = round(1e9 / FS)


def _block(seq: int, t0_ns: int, n: int) -> wire.AccelBlock:
    x = (np.arange(n, dtype=np.float32)[:, None] + t0_ns / 1e6) * np.ones((1, 2), np.float32)
    return wire.AccelBlock("run", seq, t0_ns, FS, ("a", "b"), ("m/s^2", "m/s^2"), x)


def _reference(blocks, start, end, inclusive):
    t = np.concatenate([b.times_ns() for b in blocks])
    x = np.concatenate([b.samples for b in blocks])
    sel = (t >= start) & ((t <= end) if inclusive else (t < end))
    return t[sel], x[sel]


@pytest.mark.parametrize("order", ["in_order", "shuffled"])
def test_slice_matches_a_filter_over_every_sample(order):
    rng = np.random.default_rng(3)
    lengths = rng.integers(1, 40, size=60)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]) * DT_NS
    blocks = [_block(k, int(s), int(n)) for k, (s, n) in enumerate(zip(starts, lengths))]
    feed = list(blocks)
    if order == "shuffled":
        feed[10], feed[30] = feed[30], feed[10]
    buf = SampleBuffer(keep_s=1e3)
    for b in feed:
        buf.append(b)
    assert buf._ordered is (order == "in_order")
    end_all = int(starts[-1] + lengths[-1] * DT_NS)
    for _ in range(200):
        a, b = sorted(rng.integers(-5 * DT_NS, end_all + 5 * DT_NS, size=2))
        inclusive = bool(rng.integers(2))
        t, x, _ = buf.slice(int(a), int(b), inclusive=inclusive)
        want_t, want_x = _reference(feed, a, b, inclusive)
        if order == "in_order":
            np.testing.assert_array_equal(t, want_t)
            np.testing.assert_array_equal(x, want_x)
        else:  # in the order the blocks were stored
            np.testing.assert_array_equal(np.sort(t), np.sort(want_t))
            assert len(x) == len(want_x)


def test_a_shorter_block_inside_a_longer_one_disables_the_search_from_the_end():
    buf = SampleBuffer(keep_s=1e3)
    buf.append(_block(0, 0, 50))  # 0 .. 0.5 s
    buf.append(_block(1, 10 * DT_NS, 5))  # starts later, ends earlier
    assert not buf._ordered
    t, _, _ = buf.slice(20 * DT_NS, 30 * DT_NS)
    np.testing.assert_array_equal(t, np.arange(20, 30) * DT_NS)
