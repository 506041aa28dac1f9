"""Schedule parsing and validation: round trip, segments, and errors naming path and constraint."""

from __future__ import annotations

import copy
import json

import pytest

from flutterwatch.predictor.errors import ConfigError
from flutterwatch.simulator.excitation import BurstRandom, SineDwell, SineSweep, StickRap
from flutterwatch.simulator.schedule import TruthDeviation, schedule_from_dict, schedule_to_dict
from flutterwatch.simulator.turbulence import Turbulence

GOOD = {
    "acceleration_s": 6.0,
    "transition_steps": 3,
    "turbulence": {"kind": "von_karman", "sigma_w": 3.0, "scale_length": 2500.0},
    "truth": {"stiffness_scale": 0.95, "added_damping_ratio": 0.01},
    "points": [
        {
            "airspeed": 400.0,
            "dwell_s": 60.0,
            "name": "A",
            "excitation": {
                "kind": "sweep",
                "at": ["s5_h3"],
                "f0_hz": 1.0,
                "f1_hz": 15.0,
                "duration_s": 30.0,
                "amplitude": 200.0,
                "spacing": "log",
            },
        },
        {
            "airspeed": 500.0,
            "dwell_s": 40.0,
            "excitation": [
                {
                    "kind": "dwell",
                    "at": ["s5_h1", "s5_h3"],
                    "gains": [1, -1],
                    "frequency_hz": 3.6,
                    "dwell_s": 10.0,
                    "amplitude": 100.0,
                },
                {
                    "kind": "stick_rap",
                    "at": "s4_h3",
                    "amplitude": 50.0,
                    "width_s": 0.02,
                    "start_s": 20.0,
                },
            ],
        },
        {
            "airspeed": 550.0,
            "dwell_s": 30.0,
            "excitation": {
                "kind": "burst_random",
                "at": ["s5_h3"],
                "rms": 30.0,
                "f_low_hz": 1.0,
                "f_high_hz": 20.0,
                "period_s": 4.0,
                "on_fraction": 0.5,
                "seed": 7,
            },
        },
        {"airspeed": 600.0, "dwell_s": 20.0, "excitation": {"kind": "none"}},
    ],
}


def test_parse_good_schedule():
    s = schedule_from_dict(GOOD)
    assert s.turbulence == Turbulence("von_karman", 3.0, 2500.0)
    assert s.truth == TruthDeviation(stiffness_scale=0.95, added_damping_ratio=0.01)
    assert [type(e.signal) for p in s.points for e in p.exciters] == [
        SineSweep,
        SineDwell,
        StickRap,
        BurstRandom,
    ]
    assert s.points[1].exciters[0].weights() == (1.0, -1.0)
    assert s.points[1].exciters[1].at == ("s4_h3",)
    assert s.points[3].exciters == ()
    assert s.point_names() == ("A", "TP2", "TP3", "TP4")
    assert s.duration_s == pytest.approx(150.0 + 3 * 6.0)


def test_round_trip_through_json():
    s = schedule_from_dict(GOOD)
    again = schedule_from_dict(json.loads(json.dumps(schedule_to_dict(s))))
    assert again == s


def test_segments():
    s = schedule_from_dict(GOOD)
    seg = s.segments()
    assert len(seg) == 4 + 3 * 3
    trans = [g for g in seg if not g.steady]
    assert [g.airspeed for g in trans[:3]] == pytest.approx([400 + 100 / 6, 450.0, 500 - 100 / 6])
    assert all(g.duration_s == pytest.approx(2.0) and not g.exciters for g in trans)
    assert [g.point for g in seg if g.steady] == [0, 1, 2, 3]
    assert sum(g.duration_s for g in seg) == pytest.approx(s.duration_s)


def _with(path, value):
    d = copy.deepcopy(GOOD)
    node = d
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize(
    "spec, match",
    [
        ([], "schedule must be an object"),
        ({"points": []}, r"schedule.points must be a non-empty list"),
        ({"points": [], "speed": 3}, r"unknown key\(s\) \['speed'\]"),
        (_with(["points", 0, "airspeed"], -5.0), r"points\[0\].airspeed must be > 0, got -5.0"),
        (_with(["points", 1, "dwell_s"], "long"), r"points\[1\].dwell_s must be a finite number"),
        (
            _with(["points", 0, "dwell_s"], KeyError),
            r"points\[0\]: missing required key\(s\) \['dwell_s'\]",
        ),
        (_with(["points", 0, "density"], 0.0), r"points\[0\].density must be > 0"),
        (
            _with(["points", 0, "excitation", "kind"], "chirp"),
            r"points\[0\].excitation.kind must be one of",
        ),
        (
            _with(["points", 0, "excitation", "f1_hz"], KeyError),
            r"missing required key\(s\) \['f1_hz'\]",
        ),
        (
            _with(["points", 0, "excitation", "f0"], 1.0),
            r"points\[0\].excitation: unknown key\(s\) \['f0'\]",
        ),
        (
            _with(["points", 0, "excitation", "spacing"], "cubic"),
            r"points\[0\].excitation: sweep spacing",
        ),
        (_with(["points", 0, "excitation", "at"], []), r"excitation.at must be a non-empty list"),
        (
            _with(["points", 1, "excitation", 0, "gains"], [1]),
            r"excitation\[0\]: exciter gains must match",
        ),
        (_with(["points", 1, "excitation", 1, "width_s"], 0), r"excitation\[1\]: width_s must be"),
        (_with(["points", 2, "excitation", "seed"], 1.5), r"excitation.seed must be an integer"),
        (_with(["points", 2, "excitation", "on_fraction"], 2), r"on_fraction must be in \(0, 1\]"),
        (_with(["acceleration_s"], -1), r"schedule.acceleration_s must be >= 0"),
        (_with(["transition_steps"], 0), r"transition_steps must be an integer >= 1"),
        (_with(["turbulence", "kind"], "kaimal"), r"schedule.turbulence: turbulence kind"),
        (_with(["turbulence", "scale_length"], 0), r"turbulence.scale_length must be > 0"),
        (_with(["truth", "mass_scale"], 0), r"truth.mass_scale must be a finite number > 0"),
        (_with(["truth", "stiffnes_scale"], 1.0), r"schedule.truth: unknown key"),
        (_with(["truth", "added_damping_ratio"], 1.0), r"added_damping_ratio must be < 1"),
        (_with(["points", 1, "name"], "A"), r"duplicate test-point names \['A'\]"),
        (_with(["points", 1, "density"], 0.002), r"give density on every test point or on none"),
    ],
)
def test_schedule_errors(spec, match):
    with pytest.raises(ConfigError, match=match):
        schedule_from_dict(spec)
