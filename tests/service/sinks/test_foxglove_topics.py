"""The session MCAP's Foxglove topics, decoded with their own schemas, and its log-time convention.

A 12 s synthetic session (tests/service: 512 Hz, known samples) runs through the pipeline with the
MCAP log sink; the file is read back with the ``mcap`` reader and each channel's protobuf schema
(``FileDescriptorSet``), so what Foxglove would decode is what is checked. Samples are float32 on
the wire and widen to float64 exactly: compared exactly. Receive times in this feed are 1 ms apart
(a session replayed far faster than real time): the log times must follow the data times instead.
"""

from __future__ import annotations

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from flutterwatch.service import wire
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.events import AlarmEvent, DecisionEvent
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.recording.writer import SessionWriter
from flutterwatch.service.sinks.adapters import McapLogSink
from flutterwatch.service.sinks.foxglove_topics import encode_rows, field_name, flat_schema
from tests.service.sinks.test_rerun_sink import _loci
from tests.service.test_pipeline import CONFIG, Collect, labelled, received

KEYS = wire.Keys("flutterwatch", "test")
FOX = "flutterwatch/test/foxglove"


def _decoder(schema):
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def _read(path):
    by_topic: dict[str, list] = {}
    order = []
    with open(path, "rb") as f:
        r = make_reader(f)
        classes = {}
        for schema, channel, message in r.iter_messages(log_time_order=False):
            cls = classes.get(channel.topic)
            if cls is None and channel.topic.startswith(FOX):
                cls = classes[channel.topic] = _decoder(schema)
            by_topic.setdefault(channel.topic, []).append(
                (message, cls.FromString(message.data) if cls else None)
            )
            order.append(message.log_time)
    return by_topic, order


def test_encoded_rows_decode_with_the_generated_schema():
    fields = [field_name(c) for c in ("t_s", "s5_h3.acc", "3rd", *(f"x{k}" for k in range(20)))]
    assert fields[:3] == ["t_s", "s5_h3_acc", "c_3rd"]
    cls = _decoder(
        type("S", (), {"data": flat_schema("Row", fields), "name": "flutterwatch.foxglove.Row"})
    )
    v = np.random.default_rng(0).standard_normal((5, len(fields)))
    v[2, 4] = 0.0  # zeros are written too (fixed-length messages)
    for row, msg in zip(v, encode_rows(v)):
        m = cls.FromString(msg)
        assert [getattr(m, f) for f in fields] == row.tolist()  # exact: the same 8 bytes


def test_session_has_waveforms_log_and_loci_and_log_time_follows_data_time(tmp_path):
    msgs = received(labelled(12.0, [(1.0, "TP1"), (8.0, "")]))
    clock = VirtualClock()
    live = Collect()
    mcap = McapLogSink(
        SessionWriter(tmp_path / "s.mcap"), KEYS, clock.now_ns, loci=_loci(), log_time="data"
    )
    p = Pipeline(config_from_dict(CONFIG), sinks=[live, mcap], clock=clock, run_id="mon")
    run_pipeline(msgs, p)
    p.close()
    topics, order = _read(tmp_path / "s.mcap")

    # per-channel waveforms: every sample of every block, at its own time
    blocks = [r.value for r in msgs if r.stream == "accel"]
    names = [field_name(c) for c in blocks[0].channels]
    rows = topics[f"{FOX}/waveforms"]
    assert len(rows) == sum(b.samples.shape[0] for b in blocks)
    x = np.array([[getattr(m, n) for n in names] for _, m in rows])
    np.testing.assert_array_equal(x, np.concatenate([b.samples for b in blocks]).astype(float))
    t = np.concatenate([b.times_ns() for b in blocks])
    lt = np.array([msg.log_time for msg, _ in rows])
    n = blocks[0].samples.shape[0]
    later = np.arange(t.size) % n != 0
    np.testing.assert_array_equal(lt[later], t[later])  # log time = the sample's data time ...
    # ... but the first sample of a block shares its data time with the block (and a flight
    # state) written just before it: raised by 1 ns per message, so never decreasing; the first
    # one also follows the 21 loci rows, the first flight state and its block (log times 0..22)
    assert lt[0] == t[0] + 23 and np.all((lt - t)[n::n] <= 3) and np.all(lt >= t)
    # t_s is the same time in seconds (float64: within 1 ulp of 1.7e9 s, i.e. 2.4e-7 s)
    np.testing.assert_allclose([m.t_s for _, m in rows], t * 1e-9, rtol=0, atol=5e-7)

    # alarms and go / no-go as foxglove.Log
    logs = [m for _, m in topics[f"{FOX}/log"]]
    raised = [e for e in live.of(AlarmEvent) if e.action == "raised"]
    decisions = live.of(DecisionEvent)
    assert len(logs) == len(raised) + len(decisions) + sum(len(d.new_notes) for d in decisions)
    level = {"go": 2, "hold": 3, "no-go": 4}
    got = [(m.level, m.name) for m in logs if m.name == "decision"]
    assert got == [(level[d.decision.decision], "decision") for d in decisions]
    assert all(
        m.timestamp.seconds * 10**9 + m.timestamp.nanos
        == next(d.time_ns for d in decisions if d.test_point_id in m.message)
        for m in logs
        if m.name == "decision"
    )

    # the loci: one message per speed, EAS [m/s], f [Hz], damping [%]
    loci = _loci()
    lm = [m for _, m in topics[f"{FOX}/loci"]]
    np.testing.assert_allclose(
        [m.airspeed_eas_m_s for m in lm], loci.speeds * loci.speed_m_s, rtol=1e-15
    )
    np.testing.assert_allclose(
        [m.mode1_damping_pct for m in lm], 100 * np.asarray(loci.modes[0].damping_ratio), rtol=1e-15
    )
    np.testing.assert_allclose(
        [m.mode2_frequency_hz for m in lm],
        np.asarray(loci.modes[1].frequency_rad_s) / (2 * np.pi),
        rtol=1e-15,
    )

    # under this convention the receive times are kept in publish_time (replay's arrival clock)
    wire_accel = [msg for msg, _ in topics["flutterwatch/test/accel"]]
    assert [m.publish_time for m in wire_accel] == [
        r.log_time_ns for r in msgs if r.stream == "accel"
    ]

    # log times never decrease in file order (replay and recovery read in that order), and
    # span the data time (12 s), not the 1 ms-apart receive times (~3 s for ~3000 messages)
    assert all(b >= a for a, b in zip(order, order[1:]))
    assert (order[-1] - order[0]) * 1e-9 > 11.0


def test_the_default_receive_convention_keeps_receive_times(tmp_path):
    msgs = received(labelled(4.0, [(1.0, "TP1")]))
    clock = VirtualClock()
    mcap = McapLogSink(SessionWriter(tmp_path / "s.mcap"), KEYS, clock.now_ns, foxglove=False)
    p = Pipeline(config_from_dict(CONFIG), sinks=[mcap], clock=clock, run_id="mon")
    run_pipeline(msgs, p)
    p.close()
    topics, _ = _read(tmp_path / "s.mcap")
    assert not any(t.startswith(FOX) for t in topics)
    accel = topics["flutterwatch/test/accel"]
    want = [r.log_time_ns for r in msgs if r.stream == "accel"]
    assert [m.log_time for m, _ in accel] == want
