"""Valid-looking forged messages amid a real session cut nothing off (issue 13, stream integrity).

A real stream (the two-mode synthetic record of ``sim_publisher``, 40 s, labelled test points)
goes through the source's stream checks (:class:`StreamChecks`, as the zenoh and MCAP sources
apply them, with receive times 1/8 s apart as at 512 Hz in 64-sample blocks) into the pipeline.
Forged values are mixed in: a new run id on both streams, the real run id with the sequence
number 1e9 ahead, the next sequence number with an absurd time, a stream of a forged run
interleaved with the real one, and end-of-stream notices that name the real run with a last
sequence number it has already passed or a run that does not exist. Every real block must be
processed and the test points and estimates must be those of the clean session.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flutterwatch.service import wire
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.events import EstimateEvent
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.steps.end_of_stream import StreamEnd, end_of_stream_payload
from flutterwatch.service.stream import Received, StreamChecks
from tests.service.test_arrival_order import CONFIG, Collect, messages

RX = 125_000_000 // 2  # receive time of a real value: two (flight, accel) per 1/8 s block


def through_checks(arrivals, forged_rx: int = 1_000) -> list[Received]:
    """The values the source delivers; a real value is received RX after the previous value,
    a forged one ``forged_rx`` after it (1 us: a burst at line rate; RX: a burst that holds the
    real stream back while it lasts, 0.7 s here)."""
    checks = StreamChecks(("accel", "flight", "status"))
    out = []
    rx = 0
    for stream, v, forged in arrivals:
        rx += forged_rx if forged else RX
        out += checks.admit(stream, f"flutterwatch/test/{stream}", v, rx, wire.encode(v))
    out += checks.flush()
    return [r for r in out if r.check.delivered]


def estimates(arrivals, forged_rx: int = 1_000):
    sink = Collect()
    p = Pipeline(config_from_dict(CONFIG), sinks=[sink], clock=VirtualClock(), run_id="monitor")
    run_pipeline(through_checks(arrivals, forged_rx), p)
    return [e.estimate for e in sink.events if isinstance(e, EstimateEvent)], p


def forged_values(real, rng):
    """What an attacker who reads the stream can send, given the real values so far."""
    accel = [v for s, v in real if s == "accel"]
    flight = [v for s, v in real if s == "flight"]
    a, f = accel[-1], flight[-1]
    out = [
        ("accel", dataclasses.replace(a, run_id="forged-run", seq=0)),
        (
            "flight",
            dataclasses.replace(
                f, run_id="forged-run", seq=0, airspeed_eas_m_s=10.0, airspeed_true_m_s=10.0
            ),
        ),
        ("accel", dataclasses.replace(a, seq=a.seq + 10**9)),
        ("flight", dataclasses.replace(f, seq=f.seq + 10**9, test_point_id="FORGED")),
        # the next sequence number with a time a century ahead (the wire itself refuses times
        # past 2**62 ns, e.g. the 9e18 ns of issue 13: tests/service/wire/test_wire.py)
        ("accel", dataclasses.replace(a, seq=a.seq + 1, t0_ns=4 * 10**18)),
        ("flight", dataclasses.replace(f, seq=f.seq + 1, time_ns=4 * 10**18)),
        (
            "status",
            wire.StatusMsg(
                a.run_id,
                0,
                0,
                end_of_stream_payload(
                    {
                        "accel": StreamEnd(a.run_id, a.seq - 5),
                        "flight": StreamEnd(f.run_id, f.seq - 5),
                    }
                ),
            ),
        ),
        (
            "status",
            wire.StatusMsg(
                "nobody", 0, 0, end_of_stream_payload({"accel": StreamEnd("nobody", 3)})
            ),
        ),
    ]
    # and a forged stream of consecutive values interleaved with the real one
    k = int(rng.integers(0, 1000))
    out += [
        (
            "accel",
            dataclasses.replace(a, run_id="forged-stream", seq=k + j, t0_ns=a.t0_ns + j * 1000),
        )
        for j in range(3)
    ]
    return out


@pytest.mark.parametrize("forged_rx", [1_000, RX], ids=["line-rate", "slow-bursts"])
def test_forged_messages_amid_a_real_session_lose_no_real_block(forged_rx):
    real = messages(label=True)
    clean, p_clean = estimates([(s, v, False) for s, v in real])
    rng = np.random.default_rng(7)
    mixed: list = []
    for i, item in enumerate(real):
        mixed.append((*item, False))
        if i > 20 and i % 37 == 0:  # a burst of forgeries every ~2.3 s of data
            mixed += [(*f, True) for f in forged_values(real[: i + 1], rng)]
    attacked, p = estimates(mixed, forged_rx)
    n_real = sum(1 for s, _ in real if s == "accel")
    assert p.validator.blocks == p_clean.validator.blocks == n_real  # every real block, no other
    assert attacked == clean  # the same test points and estimates, bit for bit
    assert [e.test_point_id for e in clean if e.window == "test_point"] == ["auto1", "auto2"]
    assert not p.end_of_stream and p.eos_counts["inconsistent"] > 0
    assert p.segmenter.counts.restarts == 0
