"""The go / no-go for the next test point (flutterwatch.service.steps.alarms.decision)."""

from __future__ import annotations

import numpy as np

from flutterwatch.service.config import AlarmConfig
from flutterwatch.service.steps.alarms import AlarmMonitor, Condition, PredictedLocus
from flutterwatch.service.steps.alarms.decision import decide_next_point, decision_to_dict
from flutterwatch.service.steps.segment import dynamic_pressure_pa
from tests.service.steps.test_alarms import estimate


def truth(v):
    """A mode losing damping toward flutter at 200 m/s (the trend test's sequence)."""
    return 0.04 * (1 - (v / 200.0) ** 2)


V = np.linspace(50.0, 250.0, 201)
LOCI = {1: PredictedLocus.from_arrays(1, V, np.full(V.size, 31.0), truth(V))}


def fly(speeds, zeta_of_v, sigma=1e-5, identified=lambda v: True):
    mon = AlarmMonitor(AlarmConfig(), loci=LOCI)
    out = []
    for i, v in enumerate(speeds):
        nxt = v + 10.0
        est = [estimate(5.0, zeta_of_v(v), sigma, 1)] if identified(v) else []
        up = mon.add_test_point(Condition(v, dynamic_pressure_pa(v), i), est, next_eas_m_s=nxt)
        d = decide_next_point(
            mon.history[-1], up.assessments, mon.latch.active, {1}, AlarmConfig(), v, nxt
        )
        out.append((v, d))
    return out


def test_go_far_from_flutter_no_go_once_the_trend_warns():
    got = fly(np.arange(100.0, 180.0, 10.0), truth)
    verdict = {v: d.decision for v, d in got}
    # below 0.7 of the flutter speed (140 m/s) every point is clear
    assert all(verdict[v] == "go" for v in (100.0, 110.0, 120.0, 130.0))
    # the trend warning (damping reaches 0 before 1.15 x the next point) fires at 170 m/s
    # (test_alarms); the threshold warning (zeta < 1.5 %) at 160 m/s already says no-go
    assert verdict[160.0] == "no-go" and verdict[170.0] == "no-go"
    d170 = dict(got)[170.0]
    (m,) = d170.modes
    assert any("warning trend" in r for r in m.reasons)
    # the evidence: the trend's damping at the check speed 1.15 x 180 = 207 m/s and its bound
    assert abs(d170.check_eas_m_s - 207.0) < 1e-9
    assert m.evidence["damping_at_check"] < 0 and m.evidence["damping_at_check_lower"] < 0
    # the data-only flutter estimate of the trend: the quadratic's zero at 200 m/s (exact data)
    by = {f.method: f for f in d170.flutter_estimates}
    fe = by["damping_trend"]
    assert fe.mode == 1 and abs(fe.flutter_speed_eas_m_s - 200.0) < 1e-6
    # and the discrete-time margin of the single mode, 1 - |z|^2 ~ 2 zeta w dt, linear in q
    # here (zeta is linear in V^2): its zero at 200 m/s too, to the curvature of 1 - exp(-x)
    assert abs(by["discrete_margin"].flutter_speed_eas_m_s - 200.0) < 0.5
    assert decision_to_dict(d170)["flutter_estimates"][0]["mode"] == 1


def test_hold_on_caution_and_when_the_watched_mode_is_not_identified():
    got = fly([100.0, 110.0, 120.0], truth, identified=lambda v: v != 110.0)
    assert [d.decision for _, d in got] == ["go", "hold", "go"]
    assert "not identified" in got[1][1].modes[0].reasons[0]
    # a damping estimate too uncertain to clear the next point: hold
    got = fly([100.0], truth, sigma=0.02)
    assert got[0][1].decision == "hold" and "sigma" in got[0][1].modes[0].reasons[0]


def test_no_watched_mode_is_hold():
    mon = AlarmMonitor()
    up = mon.add_test_point(Condition(100.0, dynamic_pressure_pa(100.0), 0), [])
    d = decide_next_point((), up.assessments, (), set(), AlarmConfig(), 100.0, None)
    assert d.decision == "hold" and d.modes == () and abs(d.check_eas_m_s - 115.0) < 1e-9


def test_a_note_is_said_once_whatever_its_figures(tmp_path):
    # the BAH wing's flutter margin is not applicable at every test point, with the partner's
    # damping of that point in the text: the pipeline says it once
    from flutterwatch.service.clock import VirtualClock
    from flutterwatch.service.events import DecisionEvent
    from flutterwatch.service.pipeline import Pipeline
    from tests.service.steps.test_zw_partner import alarm_loci

    al, lf = alarm_loci("bah_wing.json", np.linspace(0.0, 1400.0, 141), tmp_path)
    p = Pipeline(loci=lf, clock=VirtualClock())
    seen = []
    p.sinks.append(
        type(
            "S",
            (),
            {
                "handle": lambda self, e: seen.append(e) if isinstance(e, DecisionEvent) else None,
                "close": lambda self: None,
            },
        )()
    )
    from flutterwatch.identify.estimate import ModalEstimate
    from flutterwatch.service.steps.segment import TestPointEnd

    for k, v in enumerate((182.9, 228.6, 265.2)):
        w, z = al[2].at(v)
        est = ModalEstimate(
            frequency_hz=w / (2 * np.pi),
            frequency_hz_std=0.01,
            damping_ratio=z,
            damping_ratio_std=0.002,
            shape=np.ones(2),
            channels=("a", "b"),
            predicted_mode=2,
            mac=1.0,
        )
        w4, z4 = al[4].at(v)
        est4 = ModalEstimate(
            frequency_hz=w4 / (2 * np.pi),
            frequency_hz_std=0.01,
            damping_ratio=z4,
            damping_ratio_std=0.002,
            shape=np.ones(2),
            channels=("a", "b"),
            predicted_mode=4,
            mac=1.0,
        )
        ev = TestPointEnd(
            "r",
            k,
            f"TP{k + 1}",
            k * 10**9,
            k * 10**9 + 9 * 10**8,
            10,
            v,
            0.0,
            v,
            1.225,
            0.5,
            0.0,
            dynamic_pressure_pa(v),
            "id_changed",
        )
        up = p.tp_alarms.add_test_point(ev, [est, est4])
        p._decide(ev, f"TP{k + 1}", (), up)
    assert len(p.notes) == 1 and p.notes[0].startswith("not applicable: partner mode 1 of mode 2")
    assert [len(e.new_notes) for e in seen] == [1, 0, 0]
