"""The canonical data-time order (flutterwatch.service.steps.order): exact, whatever the interleaving."""

from __future__ import annotations

import numpy as np
import pytest

from flutterwatch.service.errors import ConfigError
from flutterwatch.service.steps.order import DataTimeOrder

BLOCK = 125_000_000  # an accelerometer block of 0.125 s [ns]
FLIGHT = 100_000_000  # a flight state every 0.1 s [ns]


def streams(n_blocks: int = 80) -> dict[str, list[tuple[int, str]]]:
    """Accel blocks keyed by their end, flight states by their time, as (data time, label)."""
    accel = [((k + 1) * BLOCK, f"a{k}") for k in range(n_blocks)]
    flight = [(k * FLIGHT, f"f{k}") for k in range(n_blocks * BLOCK // FLIGHT + 1)]
    return {"accel": accel, "flight": flight}


def canonical(data: dict[str, list[tuple[int, str]]]) -> list[str]:
    rank = {"accel": 0, "flight": 1}
    keyed = [(t, rank[s], i, lab) for s, vals in data.items() for i, (t, lab) in enumerate(vals)]
    return [lab for *_, lab in sorted(keyed)]


def interleave(data, rng, max_lead: int) -> list[tuple[str, int, str]]:
    """A random arrival order keeping each stream's own order, where either stream may run
    ahead of the other by up to ``max_lead`` values."""
    idx = {s: 0 for s in data}
    out = []
    while any(idx[s] < len(data[s]) for s in data):
        live = [s for s in data if idx[s] < len(data[s])]
        s = live[rng.integers(len(live))]
        burst = int(rng.integers(1, max_lead + 1))
        for _ in range(burst):
            if idx[s] < len(data[s]):
                t, lab = data[s][idx[s]]
                out.append((s, t, lab))
                idx[s] += 1
    return out


def run(order: DataTimeOrder, arrivals, arrival_ns=lambda i: i) -> list[str]:
    out = []
    for i, (s, t, lab) in enumerate(arrivals):
        out += order.push(s, t, arrival_ns(i), lab)
    return out + order.flush()


@pytest.mark.parametrize("max_lead", [1, 5, 50, 400])
def test_any_interleaving_gives_the_canonical_order(max_lead):
    # leads of up to 400 values are 50 s of data: beyond the 30 s flight-lag allowance the
    # pipeline used to rely on; with no silence (arrival times 1 ns apart) nothing times out
    data = streams()
    want = canonical(data)
    rng = np.random.default_rng(max_lead)
    for _ in range(20):
        order = DataTimeOrder(("accel", "flight"), timeout_ns=10**9)
        got = run(order, interleave(data, rng, max_lead))
        assert got == want
        assert order.counts.silences == {"accel": 0, "flight": 0}
        assert order.counts.late == {"accel": 0, "flight": 0}


def test_a_block_waits_until_flight_state_covers_it():
    order = DataTimeOrder(("accel", "flight"), timeout_ns=10**9)
    assert order.push("accel", BLOCK, 0, "a0") == []  # no air data yet
    assert order.push("flight", 0, 1, "f0") == ["f0"]  # no block can end before 0.125 s now
    assert order.push("flight", FLIGHT, 2, "f1") == ["f1"]  # air data up to 0.1 s < 0.125 s
    # air data at the block's end: the block (ranked first at equal times) goes
    assert order.push("flight", BLOCK, 3, "f2") == ["a0"]
    assert order.held == 1  # f2 waits for a block ending after it
    assert order.push("accel", 2 * BLOCK, 4, "a1") == ["f2"]


def test_an_ended_stream_is_no_longer_waited_for():
    order = DataTimeOrder(("accel", "flight"), timeout_ns=10**9)
    order.push("flight", 0, 0, "f0")
    assert order.push("accel", BLOCK, 1, "a0") == ["f0"]  # a0 waits for air data at its end
    assert order.push("accel", 2 * BLOCK, 2, "a1") == []
    assert order.end("flight") == ["a0", "a1"]
    assert order.push("accel", 3 * BLOCK, 3, "a2") == ["a2"]


def test_silence_is_decided_on_receive_times_and_counted():
    order = DataTimeOrder(("accel", "flight"), timeout_ns=5)
    order.push("flight", 0, 0, "f0")
    got = []
    for k in range(10):  # accel keeps arriving, one receive-time unit apart; flight is silent
        got += order.push("accel", (k + 1) * BLOCK, k + 1, f"a{k}")
    # f0 goes with the first block; the blocks wait until flight was silent for > 5 units
    # (receive time 6), then go at once
    assert got == ["f0"] + [f"a{k}" for k in range(10)]
    assert order.counts.silences == {"accel": 0, "flight": 1}
    assert order.held == 0
    # the flight state that comes back late is released at once and counted as late
    assert order.push("flight", FLIGHT, 20, "f1") == ["f1"]
    assert order.counts.late == {"accel": 0, "flight": 1}


def test_silence_waits_exactly_the_timeout():
    order = DataTimeOrder(("accel", "flight"), timeout_ns=5)
    order.push("flight", 0, 0, "f0")
    released = [order.push("accel", (k + 1) * BLOCK, k + 1, f"a{k}") for k in range(6)]
    assert released[:5] == [["f0"], [], [], [], []]  # receive times 1..5: not yet silent
    assert released[5] == [f"a{k}" for k in range(6)]  # 6 - 0 > 5


def test_values_going_back_in_time_keep_their_stream_order():
    order = DataTimeOrder(("accel", "flight"), timeout_ns=10**9)
    arrivals = [("accel", 5 * BLOCK, "a0"), ("accel", 2 * BLOCK, "a1"), ("flight", 6 * BLOCK, "f0")]
    assert run(order, arrivals) == ["a0", "a1", "f0"]


def test_bad_parameters():
    with pytest.raises(ConfigError):
        DataTimeOrder(("accel", "accel"), 0)
    with pytest.raises(ConfigError):
        DataTimeOrder(("accel",), -1)
    with pytest.raises(ConfigError):
        DataTimeOrder(("accel",), 0).push("flight", 0, 0, "x")
