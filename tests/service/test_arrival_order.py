"""The pipeline gives the same test points, estimates and alarms whatever the arrival order.

The same recorded stream (the two-mode synthetic response of ``sim_publisher``, with an EAS
profile of two steady test points found by steadiness, and one labelled variant) is fed with the
flight states and the accelerometer blocks interleaved in different ways: in order, each stream
up to 40 s of data ahead of the other (beyond the 30 s flight-lag allowance the pipeline used
to rely on), and in random bursts; the end-of-stream notice anywhere before the last values it
names. Every run must produce bit-identical events (beyond the received values themselves).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flutterwatch.service import wire
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.events import AlarmEvent, EstimateEvent, TestPointEvent
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.sources.sequence import SequenceTracker
from flutterwatch.service.steps.end_of_stream import StreamEnd, end_of_stream_payload
from flutterwatch.service.stream import Received
from tests.service.sim_publisher import synthetic_messages

RUN = "run-a"
SECONDS = 48.0
BLOCK_S = 64 / 512  # one flight state per block
CONFIG = {
    "identify": {"band": [10.0, 40.0], "block_duration_s": 1.0},
    "segment": {
        "window_length_s": 4.0,
        "window_hop_s": 2.0,
        "min_dwell_s": 5.0,
        "source": "steady",
    },
    "monitor": {"window_alarm_level": "off"},
}


def eas_profile(t_s: float) -> float:
    """100 m/s, a 4 s acceleration at 20 s, then 130 m/s [m/s EAS]."""
    return 100.0 + 30.0 * min(max((t_s - 20.0) / 4.0, 0.0), 1.0)


def messages(label: bool = False) -> list[tuple[str, wire.WireValue]]:
    out = []
    for stream, v in synthetic_messages(SECONDS, 3, RUN):
        if stream == "flight":
            eas = eas_profile(v.time_ns * 1e-9)
            tp = ("TP1" if eas < 101 else "TP2" if eas > 129 else "") if label else ""
            v = dataclasses.replace(
                v, airspeed_eas_m_s=eas, airspeed_true_m_s=eas, test_point_id=tp
            )
        out.append((stream, v))
    return out


def eos_value(msgs) -> wire.StatusMsg:
    ends = {s: StreamEnd(RUN, max(v.seq for st, v in msgs if st == s)) for s in ("accel", "flight")}
    return wire.StatusMsg(RUN, 0, 0, end_of_stream_payload(ends))


def received(msgs) -> list[Received]:
    """Received values, receive times 1 ms apart in arrival order."""
    trackers: dict[str, SequenceTracker] = {}
    out = []
    for i, (stream, v) in enumerate(msgs):
        check = trackers.setdefault(stream, SequenceTracker()).check(v.run_id, v.seq)
        out.append(
            Received(
                stream, f"flutterwatch/test/{stream}", v, 1_000_000 * (i + 1), wire.encode(v), check
            )
        )
    return out


def ahead(msgs, leader: str, lead_s: float):
    """``leader``'s values each arrive ``lead_s`` of data time before the other stream's."""

    def t(item):
        s, v = item
        d = v.t0_ns if s == "accel" else v.time_ns
        return d - (lead_s * 1e9 if s == leader else 0.0)

    return sorted(msgs, key=t)  # stable: each stream keeps its own order


def bursts(msgs, seed: int, max_burst: int = 300):
    rng = np.random.default_rng(seed)
    per = {s: [m for m in msgs if m[0] == s] for s in ("accel", "flight")}
    idx = dict.fromkeys(per, 0)
    out = []
    while any(idx[s] < len(per[s]) for s in per):
        live = [x for x in per if idx[x] < len(per[x])]
        s = live[int(rng.integers(len(live)))]
        k = int(rng.integers(1, max_burst))
        out += per[s][idx[s] : idx[s] + k]
        idx[s] += k
    return out


class Collect:
    def __init__(self) -> None:
        self.events: list[object] = []

    def handle(self, event: object) -> None:
        if not isinstance(event, Received):
            self.events.append(event)

    def close(self) -> None:
        pass


def outcome(arrivals) -> tuple[list[object], Pipeline]:
    sink = Collect()
    p = Pipeline(config_from_dict(CONFIG), sinks=[sink], clock=VirtualClock(), run_id="monitor")
    run_pipeline(received(arrivals), p)
    events = [e for e in sink.events if isinstance(e, (TestPointEvent, EstimateEvent, AlarmEvent))]
    return [
        (
            type(e).__name__,
            e.estimate
            if isinstance(e, EstimateEvent)
            else e.alarm
            if isinstance(e, AlarmEvent)
            else e.segment,
        )
        for e in events
    ], p


@pytest.fixture(scope="module", params=[False, True], ids=["steady", "labelled"])
def reference(request):
    msgs = messages(label=request.param)
    events, _p = outcome(msgs + [("status", eos_value(msgs))])
    return msgs, events


def test_the_reference_run_finds_both_test_points(reference):
    _, events = reference
    tps = [e for kind, e in events if kind == "EstimateEvent" and e.window == "test_point"]
    assert [e.test_point_id for e in tps] in (["auto1", "auto2"], ["TP1", "TP2"])
    for e in tps:
        f = sorted(m.frequency_hz for m in e.modes)
        assert len(f) == 2 and f[0] == pytest.approx(15.0, rel=0.02)  # as in test_pipeline.py
    ends = [e for kind, e in events if kind == "TestPointEvent" and hasattr(e, "end_ns")]
    assert len(ends) == 2
    assert [round(e.airspeed_eas_m_s) for e in ends] == [100, 130]


@pytest.mark.parametrize(
    "arrange",
    [
        pytest.param(lambda m: ahead(m, "accel", 40.0), id="accel-40s-ahead"),
        pytest.param(lambda m: ahead(m, "flight", 40.0), id="flight-40s-ahead"),
        pytest.param(lambda m: ahead(m, "accel", 5.0), id="accel-5s-ahead"),
        pytest.param(lambda m: bursts(m, 1), id="bursts-1"),
        pytest.param(lambda m: bursts(m, 2), id="bursts-2"),
    ],
)
def test_shuffled_arrival_gives_identical_events(reference, arrange):
    msgs, want = reference
    shuffled = arrange(msgs)
    assert shuffled != msgs and sorted(map(id, shuffled)) == sorted(map(id, msgs))
    # the end-of-stream notice arrives 100 values before the end: before the last values
    eos = eos_value(msgs)
    arrivals = shuffled[:-100] + [("status", eos)] + shuffled[-100:]
    got, p = outcome(arrivals)
    assert got == want  # the same test points, estimates and alarms, bit for bit, in order
    assert p.order.counts.silences == {"accel": 0, "flight": 0}
    assert p.end_of_stream and p.validator.blocks == sum(1 for s, _ in msgs if s == "accel")


def test_run_pipeline_does_not_stop_at_a_notice_before_the_last_values(reference):
    msgs, want = reference
    eos = eos_value(msgs)
    arrivals = msgs[:-10] + [("status", eos)] + msgs[-10:]
    got, p = outcome(arrivals)
    assert got == want
    assert p.validator.blocks == sum(1 for s, _ in msgs if s == "accel")
    assert p.health()["end_of_stream"]["notices"] == 1


def test_an_unsequenced_notice_before_the_last_values_ends_the_streams_when_quiet(reference):
    # an older source's notice (no sequence numbers) ends the streams where it arrives; 100
    # values come after it: they reopen the streams (counted as overtaken, not as a false
    # notice), every one is processed, the events are the in-order ones, and the run is to end
    # when the streams go quiet (the monitor's loop)
    msgs, want = reference
    eos = wire.StatusMsg(RUN, 0, 0, '{"end_of_stream": true}')
    got, p = outcome(msgs[:-100] + [("status", eos)] + msgs[-100:])
    assert got == want
    assert p.validator.blocks == sum(1 for s, _ in msgs if s == "accel")
    assert not p.end_of_stream and p.end_of_stream_when_quiet
    assert p.eos_counts["overtaken"] == 2 and p.eos_counts["contradicted"] == 0
    # at the end of the values it ends them at once
    got, p = outcome(msgs + [("status", eos)])
    assert got == want and p.end_of_stream and not p.end_of_stream_when_quiet


def test_a_notice_the_stream_contradicts_is_not_believed():
    msgs = messages()
    eos = wire.StatusMsg(
        RUN, 0, 0, end_of_stream_payload({"accel": StreamEnd(RUN, 3), "flight": StreamEnd(RUN, 3)})
    )
    half = len(msgs) // 2
    sink = Collect()
    p = Pipeline(config_from_dict(CONFIG), sinks=[sink], clock=VirtualClock())
    run_pipeline(received(msgs[:half] + [("status", eos)] + msgs[half:]), p)
    assert not p.end_of_stream
    assert p.eos_counts["inconsistent"] == 2
    assert p.validator.blocks == sum(1 for s, _ in msgs if s == "accel")


def test_a_notice_for_another_run_waits_and_ends_nothing():
    msgs = messages()
    eos = wire.StatusMsg("other", 0, 0, end_of_stream_payload({"accel": StreamEnd("other", 9)}))
    p = Pipeline(config_from_dict(CONFIG), clock=VirtualClock())
    run_pipeline(received([("status", eos)] + msgs), p)
    assert not p.end_of_stream and p.end_of_stream_pending["accel"]["last_seq"] == 9
    assert p.validator.blocks == sum(1 for s, _ in msgs if s == "accel")


def test_a_late_join_is_counted_and_its_first_test_point_flagged_partial():
    # a monitor that joins 30 blocks (3.75 s) into a labelled test point: the values it never
    # saw are counted from the first sequence numbers, and that test point is flagged
    msgs = messages(label=True)
    late = [m for m in msgs if m[1].seq >= 30]
    sink = Collect()
    p = Pipeline(
        config_from_dict({**CONFIG, "segment": {**CONFIG["segment"], "source": "id"}}),
        sinks=[sink],
        clock=VirtualClock(),
    )
    run_pipeline(received(late), p)
    assert p.health()["missed_before_join"] == {"flight": 30, "accel": 30}
    tps = [
        e.estimate
        for e in sink.events
        if isinstance(e, EstimateEvent) and e.estimate.window == "test_point"
    ]
    assert [e.test_point_id for e in tps] == ["TP1", "TP2"]
    assert "partial_start" in tps[0].quality and "partial_start" not in tps[1].quality
    # joined on time: nothing missed, nothing flagged
    sink = Collect()
    p = Pipeline(
        config_from_dict({**CONFIG, "segment": {**CONFIG["segment"], "source": "id"}}),
        sinks=[sink],
        clock=VirtualClock(),
    )
    run_pipeline(received(msgs), p)
    assert p.health()["missed_before_join"] == {"flight": 0, "accel": 0}
    assert not any(
        "partial_start" in e.estimate.quality for e in sink.events if isinstance(e, EstimateEvent)
    )
