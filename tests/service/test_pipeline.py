"""The pipeline in-process: exact sample bookkeeping, determinism, replay equality, health counters.

Data: the two-mode synthetic response of ``sim_publisher.synthetic_messages`` (15 Hz at 2 %,
24 Hz at 3 % damping, 4 channels, 512 Hz, 64-sample blocks, one labelled flight state per block).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from flutterwatch.service import wire
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import config_from_dict
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.events import AlarmEvent, EstimateEvent, StatusEvent, TestPointEvent
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.sinks.report import UNITS, ReportSink
from flutterwatch.service.sources.sequence import SequenceTracker
from flutterwatch.service.stream import Received
from tests.service.sim_publisher import synthetic_messages

RUN = "run-a"
CONFIG = {
    "identify": {"band": [10.0, 40.0], "block_duration_s": 1.0},
    "segment": {"window_length_s": 4.0, "window_hop_s": 2.0},
    "monitor": {"window_alarm_level": "off"},
}


def labelled(
    seconds: float, labels: list[tuple[float, str]], seed: int = 3, run_id: str = RUN
) -> list[tuple[str, wire.WireValue]]:
    """Synthetic messages with the flight state's test_point_id set by time: [(t_start_s, id)]."""
    out = []
    for stream, v in synthetic_messages(seconds, seed, run_id):
        if stream == "flight":
            t = v.time_ns * 1e-9
            label = ""
            for t0, name in labels:
                if t >= t0:
                    label = name
            v = dataclasses.replace(v, test_point_id=label)
        out.append((stream, v))
    return out


def received(msgs: list[tuple[str, wire.WireValue]]) -> list[Received]:
    trackers: dict[str, SequenceTracker] = {}
    out = []
    for i, (stream, v) in enumerate(msgs):
        check = trackers.setdefault(stream, SequenceTracker()).check(v.run_id, v.seq)
        out.append(
            Received(
                stream,
                f"flutterwatch/test/{stream}",
                v,
                1_000_000 * (i + 1),  # type: ignore[arg-type]
                wire.encode(v),
                check,
            )
        )
    return out


class Collect:
    def __init__(self) -> None:
        self.events: list[object] = []

    def handle(self, event: object) -> None:
        self.events.append(event)

    def close(self) -> None:
        pass

    def of(self, cls: type) -> list:
        return [e for e in self.events if isinstance(e, cls)]


def run(
    msgs: list[Received], config: dict | None = None, loci: object = None
) -> tuple[Pipeline, Collect]:
    sink = Collect()
    p = Pipeline(
        config_from_dict(config or CONFIG),
        loci,
        sinks=[sink],
        clock=VirtualClock(),
        run_id="monitor",
    )
    run_pipeline(msgs, p)
    return p, sink


# ---------------------------------------------------------------------------------------------
def test_test_point_holds_exactly_its_samples_and_identifies_the_modes():
    msgs = received(labelled(16.0, [(1.0, "TP1"), (9.0, ""), (10.0, "TP2")]))
    p, sink = run(msgs)
    ends = [e.segment for e in sink.of(TestPointEvent) if e.kind == "end"]
    tps = [e for e in sink.of(EstimateEvent) if e.estimate.window == "test_point"]
    assert [e.estimate.test_point_id for e in tps] == ["TP1", "TP2"]
    accel = [r.value for r in msgs if r.stream == "accel"]
    times = np.concatenate([b.times_ns() for b in accel])
    for ev, end in zip(tps, ends):
        # exactly the samples with start_ns <= t <= end_ns (flight states at block starts)
        inside = int(np.count_nonzero((times >= end.start_ns) & (times <= end.end_ns)))
        assert ev.result.n_samples == inside
        assert (ev.estimate.window_start_ns, ev.estimate.window_end_ns) == (
            end.start_ns,
            end.end_ns,
        )
        f = sorted(m.frequency_hz for m in ev.estimate.modes)
        # 8 s and 6 s of a 2 %/3 % damped response: the SSI frequency error is a few 0.1 %
        # (sigma_f/f ~ zeta/sqrt(2 pi zeta f T) <= 0.3 %); 2 % leaves a wide margin. Both modes
        # in the 8 s TP1; in the 6 s TP2 the 24 Hz mode (2 pi zeta f T = 27) is at the limit
        # of what the self-sized identification keeps, the 15 Hz one must be there
        assert f and f[0] == pytest.approx(15.0, rel=0.02)
        assert all(min(abs(x / 15.0 - 1), abs(x / 24.0 - 1)) < 0.02 for x in f)
        if ev.estimate.test_point_id == "TP1":
            assert len(f) == 2 and f[1] == pytest.approx(24.0, rel=0.02)
        assert ev.estimate.airspeed_eas_m_s == pytest.approx(100.0, rel=1e-9)
    # sliding windows: 4 s every 2 s, starting on hop multiples of absolute data time from the
    # first sample (the first block starts at 0 s: so does the first window), to 16 s
    wins = [e.estimate for e in sink.of(EstimateEvent) if e.estimate.window == "sliding"]
    assert [(w.window_start_ns, w.window_end_ns) for w in wins] == [
        (k * 2_000_000_000, k * 2_000_000_000 + 4_000_000_000) for k in range(0, 7)
    ]
    assert all(w.time_ns == w.window_end_ns for w in wins)  # data times, not the clock
    assert p.counts["identification_failures"] == 0


def test_estimates_do_not_depend_on_the_interleaving_of_the_streams():
    msgs = labelled(12.0, [(1.0, "TP1"), (8.0, "")])
    # the flight states arrive 6 blocks (0.75 s, less than max_gap_s) late
    accel = [m for m in msgs if m[0] == "accel"]
    flight = [m for m in msgs if m[0] == "flight"]
    late = accel[:6] + [x for pair in zip(accel[6:], flight) for x in pair] + flight[-6:]
    _, a = run(received(msgs))
    _, b = run(received(late))
    ea = [e.estimate for e in a.of(EstimateEvent)]
    eb = [e.estimate for e in b.of(EstimateEvent)]
    key = lambda e: (e.window, e.window_start_ns)
    assert sorted(ea, key=key) == sorted(eb, key=key)  # bit-identical values
    assert len(ea) == 6  # windows ending at 4, 6, 8, 10, 12 s and TP1


def test_replaying_the_mcap_log_reproduces_every_estimate(tmp_path):
    from flutterwatch.service.recording.writer import SessionWriter
    from flutterwatch.service.sinks.adapters import McapLogSink
    from flutterwatch.service.sources.mcap_source import McapSource

    msgs = received(labelled(12.0, [(1.0, "TP1"), (8.0, "")]))
    keys = wire.Keys("flutterwatch", "test")
    clock = VirtualClock()
    live_sink = Collect()
    mcap = McapLogSink(SessionWriter(tmp_path / "s.mcap"), keys, clock.now_ns)
    live = Pipeline(
        config_from_dict(CONFIG), sinks=[live_sink, mcap], clock=clock, run_id="monitor"
    )
    run_pipeline(msgs, live)
    live.close()
    replay_sink = Collect()
    replay = Pipeline(
        config_from_dict(CONFIG), sinks=[replay_sink], clock=VirtualClock(), run_id="monitor"
    )
    run_pipeline(McapSource(tmp_path / "s.mcap", streams=("accel", "flight")), replay)
    live_est = [e.estimate for e in live_sink.of(EstimateEvent)]
    assert [e.estimate for e in replay_sink.of(EstimateEvent)] == live_est
    # and the log holds the live estimates as sent
    from flutterwatch.service.recording.reader import SessionReader

    logged = [v for _, v in SessionReader(tmp_path / "s.mcap").values([keys.estimate])]
    assert logged == live_est


def test_health_counts_gaps_channel_changes_dropouts_and_restarts():
    base = labelled(10.0, [(1.0, "TP1")])
    accel = [v for s, v in base if s == "accel"]
    flight = [v for s, v in base if s == "flight"]
    msgs: list[tuple[str, wire.WireValue]] = []
    for k, (f, b) in enumerate(zip(flight, accel)):
        if k in (10, 11, 12):  # three blocks lost (1.25-1.625 s): one discontinuity
            msgs.append(("flight", f))
            continue
        if 16 <= k < 48:  # channel ch2 dead from 2 to 6 s: the whole window [2, 6) s
            s = np.array(b.samples)
            s[:, 2] = 0.25
            b = dataclasses.replace(b, samples=s)
        if k >= 56:  # another channel set from 7 s on (5 channels)
            s = np.hstack([b.samples, b.samples[:, :1]])
            b = dataclasses.replace(
                b, channels=(*b.channels, "ch4"), units=(*b.units, "m/s^2"), samples=s
            )
        msgs += [("flight", f), ("accel", b)]
    restarted = labelled(2.0, [(0.0, "TP9")], run_id="run-b")  # publisher restarted at 11 s
    msgs += [(s, _shift(v, 11_000_000_000)) for s, v in restarted]
    p, sink = run(received(msgs))
    h = p.health()
    assert h["time_discontinuities"] == 1 and h["samples_missing"] == 3 * 64
    assert h["dropouts"] == {"ch2": 32}
    assert h["channel_set_changes"] == 1
    assert h["publisher_restarts"] == {"accel": 1, "flight": 1}
    assert h["accel_blocks"] == len(accel) - 3 + len(restarted) // 2
    tps = [e.estimate for e in sink.of(EstimateEvent) if e.estimate.window == "test_point"]
    assert [e.test_point_id for e in tps] == ["TP1", "TP9"]
    assert {"data_gap", "channels_changed", "end:run_restarted"} <= set(tps[0].quality)
    wins = [e for e in sink.of(EstimateEvent) if e.estimate.window == "sliding"]
    (dead,) = [w for w in wins if w.estimate.window_start_ns == 2_000_000_000]
    assert "dropout:ch2" in dead.estimate.quality
    assert dead.result.channels == ("ch0", "ch1", "ch3") and not dead.result.error
    final = [e for e in sink.of(StatusEvent) if e.final]
    assert len(final) == 1 and final[0].status["ingest"]["channel_set_changes"] == 1


def _shift(v: wire.WireValue, dt: int) -> wire.WireValue:
    if isinstance(v, wire.AccelBlock):
        return dataclasses.replace(v, t0_ns=v.t0_ns + dt)
    return dataclasses.replace(v, time_ns=v.time_ns + dt)  # type: ignore[call-arg]


def test_alarm_messages_carry_data_time_mode_and_evidence():
    # a threshold of 0.025 lies above the 15 Hz mode's 2 % damping: every test point alarms
    cfg = {
        **CONFIG,
        "alarms": {
            "threshold": {"damping_ratio_min": 0.025},
            "trend": {"enabled": False},
            "deviation": {"enabled": False},
            "flutter_margin": {"enabled": False},
        },
    }
    msgs = received(labelled(10.0, [(1.0, "TP1"), (9.5, "")]))
    _p, sink = run(msgs, cfg)
    alarms = [e for e in sink.of(AlarmEvent) if e.action == "raised"]
    assert alarms, "the 15 Hz mode (zeta = 0.02 < 0.025) must raise the threshold alarm"
    a = alarms[0].alarm
    end = next(e.segment for e in sink.of(TestPointEvent) if e.kind == "end")
    assert (a.kind, a.mode, a.time_ns) == ("threshold", None, end.end_ns)  # no loci: unmatched
    assert a.evidence()["test_point_id"] == "TP1" and a.evidence()["window"] == "test_point"
    # (both unmatched modes share the latch key (threshold, None): the 24 Hz mode's clear
    # assessment clears it again at once, so it is not asserted active here)


def test_report_format(tmp_path):
    msgs = received(labelled(10.0, [(1.0, "TP1"), (9.5, "")]))
    sink = Collect()
    rep = ReportSink(tmp_path / "r.json", run_id="monitor")
    p = Pipeline(
        config_from_dict(CONFIG), sinks=[sink, rep], clock=VirtualClock(), run_id="monitor"
    )
    run_pipeline(msgs, p)
    p.close()
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["units"] == UNITS and r["format"] == "flutterwatch-report"
    (tp,) = r["test_points"]
    assert set(tp) >= {"id", "airspeed_eas_m_s", "start_ns", "end_ns", "modes"}
    assert tp["id"] == "TP1" and tp["airspeed_eas_m_s"] == pytest.approx(100.0)
    est = next(e.estimate for e in sink.of(EstimateEvent) if e.estimate.window == "test_point")
    for m, w in zip(tp["modes"], est.modes):
        assert set(m) >= {
            "frequency_hz",
            "frequency_hz_std",
            "damping_ratio",
            "damping_ratio_std",
            "predicted_mode",
            "predicted_frequency_hz",
            "predicted_damping_ratio",
        }
        assert m["frequency_hz"] == w.frequency_hz and m["predicted_mode"] is None
        assert math.isfinite(m["damping_ratio_std"])
    assert r["alarms"] == [] and r["ingest"]["accel_blocks"] == 80


def test_configuration_errors_name_the_key(tmp_path):
    for bad, key in (
        ({"identify": {"bandd": [1, 2]}}, "identify.bandd"),
        ({"identify": {"band": [5, 1]}}, "identify.band"),
        ({"monitor": {"window_alarm_level": "loud"}}, "window_alarm_level"),
        ({"plan": {"airspeeds_eas_m_s": [100, "x"]}}, "plan.airspeeds_eas_m_s"),
        ({"alarms": {"trend": {"margin_fraction": 2}}}, "margin_fraction"),
    ):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            config_from_dict(bad)
    f = tmp_path / "c.toml"
    f.write_text("[identify]\nband = [2.5, 16.0]\n[plan]\nairspeeds_eas_m_s = [200.0, 100.0]\n")
    from flutterwatch.service.config import load_config

    cfg = load_config(f)
    assert cfg.identify.band == (2.5, 16.0) and cfg.plan.airspeeds_eas_m_s == (100.0, 200.0)


def test_rerun_adapter_drives_the_sink_contract():
    from flutterwatch.service.sinks.adapters import RerunLogSink

    calls: list[str] = []

    class Fake:
        def __getattr__(self, name: str):
            return lambda *a, **k: calls.append(name)

    msgs = received(labelled(8.0, [(1.0, "TP1"), (7.5, "")]))
    sink = RerunLogSink(Fake(), loci=None)
    p = Pipeline(config_from_dict(CONFIG), sinks=[sink], clock=VirtualClock(), want_spectrum=True)
    run_pipeline(msgs, p)
    p.close()
    for name in (
        "log_accel",
        "log_flight",
        "log_estimate",
        "log_spectrum",
        "log_stabilisation",
        "log_status",
        "close",
    ):
        assert name in calls, name
    assert calls.count("log_accel") == 64
