"""The exciter-aware step (issue 19): decays found from the input, the methods' cross-check,
the estimate the alarms use, the simulator's force channels, and the pipeline end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.service.steps.excitation_step import (
    DISAGREE_SIGMAS,
    MIN_DECAY_S,
    cross_check,
    decay_starts,
    preferred,
)
from flutterwatch.service.steps.match import MatchedMode
from flutterwatch.simulator.excitation import stick_rap
from flutterwatch.simulator.schedule import schedule_from_dict
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import channels, model_system_factory, simulate_schedule
from tests.identify.bah_records import bah_model, truth

FS = 512.0


def est(z, sz, method, mode=2, f=3.1, sf=0.001):
    return MatchedMode(
        ModalEstimate(f, sf, z, sz, np.ones(3), ("a", "b", "c"), mode, 0.9, (), method)
    )


def test_decays_start_after_each_rap_and_after_a_sweep():
    t = np.arange(round(40 * FS)) / FS
    u = sum(stick_rap(t, 10.0, 0.05, s) for s in (1.0, 11.0, 21.0))
    u[round(30 * FS) : round(32 * FS)] = np.sin(2 * np.pi * 3 * t[: round(2 * FS)])  # a burst
    got = decay_starts(u[:, None], FS)
    # each rap's last non-zero sample is at start + width (to one sample); a decay runs to the
    # next activity or 20 s; the burst at 30-32 s is followed by 8 s, >= MIN_DECAY_S
    assert [i0 for i0, _ in got] == pytest.approx(
        [round(s * FS) + 1 for s in (1.05, 11.05, 21.05, 32.0)], abs=2
    )
    assert [i1 for _, i1 in got] == pytest.approx(
        [round(11 * FS), round(21 * FS), round(30 * FS), len(t)], abs=2
    )
    assert all(i1 - i0 >= MIN_DECAY_S * FS for i0, i1 in got)
    assert decay_starts(np.zeros((100, 1)), FS) == []


def test_methods_disagreeing_beyond_their_sigma_are_flagged_both():
    a, b = est(0.020, 0.001, "ssi-cov"), est(0.030, 0.001, "io-lscf")
    # 0.010 apart, combined sigma 0.0014: 7 sigma > DISAGREE_SIGMAS
    out = cross_check((a, b))
    assert all("methods_disagree" in m.estimate.quality for m in out)
    c = est(0.0215, 0.001, "io-lscf")  # 1.1 sigma apart: consistent
    assert not any("methods_disagree" in m.estimate.quality for m in cross_check((a, c)))
    # same method, or different predicted modes: never compared
    assert not any(
        "methods_disagree" in m.estimate.quality
        for m in cross_check((a, est(0.03, 0.001, "ssi-cov")))
    )
    assert not any(
        "methods_disagree" in m.estimate.quality
        for m in cross_check((a, est(0.03, 0.001, "io-lscf", mode=3)))
    )
    assert DISAGREE_SIGMAS == 3.0


def test_alarms_use_the_estimate_with_the_smallest_damping_sigma():
    a, b, c = est(0.02, 0.004, "ssi-cov"), est(0.021, 0.0005, "io-lscf"), est(0.02, math.nan, "era")
    u = MatchedMode(ModalEstimate(9.0, 0.1, 0.05, 0.01, np.ones(3), ("a", "b", "c")))
    chosen = preferred((a, b, c, u))
    assert [m.estimate.method for m in chosen] == ["io-lscf", "ssi-cov"]
    assert chosen[1].estimate.predicted_mode is None  # unmatched output-only ones kept
    # methods that disagree: the input-output estimate, although its sigma is the larger (the
    # output-only path's white-excitation assumption is what an exciter breaks)
    a, b = est(0.0023, 0.00027, "ssi-cov"), est(0.0295, 0.0003, "io-lscf")
    chosen = preferred(cross_check((a, b)))
    assert [m.estimate.method for m in chosen] == ["io-lscf"]
    assert "methods_disagree" in chosen[0].estimate.quality
    # ... and without a disagreement, the smaller sigma as before
    a, b = est(0.029, 0.00027, "ssi-cov"), est(0.0295, 0.0003, "io-lscf")
    assert [m.estimate.method for m in preferred(cross_check((a, b)))] == ["ssi-cov"]


def test_simulated_force_channel_carries_the_exciters_impulse():
    """A 1000 lbf, 0.05 s half-sine rap: impulse 2 A w / pi = 31.83 lbf s. The anti-alias filter
    has unit gain at 0 Hz, so the sum of the decimated force samples / fs is the impulse (to
    0.1 %: the filter's tail is well inside the 2 s record)."""
    model = bah_model()
    spec = {
        "points": [
            {
                "airspeed": 600.0,
                "dwell_s": 2.0,
                "excitation": {
                    "kind": "stick_rap",
                    "at": ["s5_h3"],
                    "amplitude": 1000.0,
                    "width_s": 0.05,
                    "start_s": 0.5,
                },
            }
        ]
    }
    blocks = list(
        simulate_schedule(
            model_system_factory(model),
            schedule_from_dict(spec),
            channels(model.labels),
            SensorConfig(fs_hz=FS),
            seed=0,
        )
    )
    assert blocks[0].input_channels == ("s5_h3.force",)
    u = np.concatenate([b.inputs for b in blocks])[:, 0].astype(float)
    assert u.sum() / FS == pytest.approx(2 * 1000.0 * 0.05 / math.pi, rel=1e-3)
    none = schedule_from_dict({"points": [{"airspeed": 600.0, "dwell_s": 1.0}]})
    b0 = next(simulate_schedule(model_system_factory(model), none, channels(model.labels)))
    assert b0.input_channels == () and b0.inputs is None


@pytest.mark.slow
def test_pipeline_identifies_with_the_input_and_the_decays_and_names_the_method(tmp_path):
    """A sweep test point and a four-rap test point at 1000 ft/s, calm, through the in-process
    simulator source and the pipeline with the BAH loci: every test point carries estimates of
    the three methods, the input-output and ERA estimates of mode 2 are within 3 sigma of the
    truth, and the report entry names the methods."""
    from flutterwatch.predictor.locifile import read_loci
    from flutterwatch.service.clock import VirtualClock
    from flutterwatch.service.config import config_from_dict
    from flutterwatch.service.events import EstimateEvent
    from flutterwatch.service.pipeline import Pipeline, run_pipeline
    from flutterwatch.service.sinks.report import report_test_point
    from flutterwatch.service.sources.simulator import FlightPlan, SimulatorSource
    from tests.service.simfeed import write_bah_loci

    loci = read_loci(write_bah_loci(tmp_path / "loci.json"))
    model = bah_model()
    f2, z2 = truth(model, 1000.0, 1)
    sweep = {
        "kind": "sweep",
        "at": ["s5_h3"],
        "f0_hz": 1.0,
        "f1_hz": 15.0,
        "duration_s": 30.0,
        "amplitude": 1000.0,
        "spacing": "log",
    }
    raps = [
        {
            "kind": "stick_rap",
            "at": ["s5_h3"],
            "amplitude": 2000.0,
            "width_s": 0.05,
            "start_s": 2.0 + 15.0 * k,
        }
        for k in range(4)
    ]
    spec = {
        "acceleration_s": 10.0,
        "points": [
            {"airspeed": 1000.0, "dwell_s": 90.0, "name": "TP1", "excitation": sweep},
            {"airspeed": 1000.0, "dwell_s": 62.0, "name": "TP2", "excitation": raps},
        ],
    }
    plan = FlightPlan(
        model,
        schedule_from_dict(spec),
        channels(model.labels),
        SensorConfig(fs_hz=FS, noise_percent_rms=5.0),
        seed=1,
        block_size=256,
    )

    class Collect:
        def __init__(self) -> None:
            self.events: list = []

        def handle(self, e) -> None:
            self.events.append(e)

        def close(self) -> None:
            pass

    sink = Collect()
    p = Pipeline(
        config_from_dict({"identify": {"modes": [2, 3, 4, 5]}}),
        loci,
        sinks=[sink],
        clock=VirtualClock(),
        run_id="m",
    )
    run_pipeline(SimulatorSource(plan, t0_ns=10**18), p)
    tps = [
        e for e in sink.events if isinstance(e, EstimateEvent) and e.estimate.window == "test_point"
    ]
    assert [e.estimate.test_point_id for e in tps] == ["TP1", "TP2"]
    for e, want in zip(tps, (("io-lscf", "ssi-cov"), ("era", "io-lscf", "ssi-cov"))):
        entry = report_test_point(e)
        assert set(want) <= set(entry["methods"])
        assert {m["method"] for m in entry["modes"]} == set(entry["methods"])
        assert {m.method for m in e.estimate.modes} >= set(want)  # on the wire too
    for e, method in ((tps[0], "io-lscf"), (tps[1], "io-lscf"), (tps[1], "era")):
        m2 = [
            m.estimate
            for m in e.modes
            if m.estimate.method == method and m.estimate.predicted_mode == 2
        ]
        assert len(m2) == 1, (method, e.estimate.test_point_id)
        x = m2[0]
        assert abs(x.damping_ratio - z2) < 3 * x.damping_ratio_std, (method, x)
        assert abs(x.frequency_hz - f2) < 3 * x.frequency_hz_std + 1e-4 * f2, (method, x)
    assert "decays:4" in tps[1].estimate.quality


def test_inputs_at_a_control_point_the_loci_do_not_know_are_refused():
    from types import SimpleNamespace

    from flutterwatch.service import wire
    from flutterwatch.service.steps.excitation_step import Excitation

    b = wire.AccelBlock(
        "r",
        0,
        0,
        512.0,
        ("a.acc",),
        ("m/s^2",),
        np.zeros((8, 1), np.float32),
        ("x.force",),
        ("N",),
        ("x",),
        ("force",),
        np.ones((8, 1), np.float32),
    )
    ex = Excitation(10.0, SimpleNamespace(labels=("a", "b")))
    ex.append(b)
    assert ex.buffer.channels == ()  # not kept
    assert ex.finish(object()) == ((), ("input_point_unknown:x",))
    ok = Excitation(10.0, SimpleNamespace(labels=("a", "x")))
    ok.append(b)
    assert ok.buffer.channels == ("x.force",) and ok.unknown == set()
