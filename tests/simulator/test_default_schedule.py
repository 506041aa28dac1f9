"""The schedule of ``flutterwatch simulate MODEL`` without ``--schedule`` (simulator/default_schedule.py).

Rules checked with given instability speeds (exact arithmetic of the rule), the unit conversion
against hand values, and the whole chain on the BAH wing: the predictor's scan finds its flutter
at 1154.8 ft/s (the hand-set prediction, tests/identify/test_bah_wing.py), so the top test point
is 0.95 x that rounded down to the 10 ft/s step, and the command flies it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flutterwatch import cli
from flutterwatch.service.recording.reader import read_session
from flutterwatch.simulator.default_schedule import (
    DWELL_S,
    FIRST_FRACTION,
    POINTS,
    SCALE_LENGTH_M,
    SIGMA_W_M_S,
    TOP_FRACTION,
    default_schedule,
)
from flutterwatch.simulator.schedule import schedule_from_dict
from tests.service.sources.conftest import BAH

FT_M = 0.3048


def speeds(raw):
    return [p["airspeed"] for p in raw["points"]]


def test_top_point_below_the_first_instability_in_round_steps():
    raw, text = default_schedule(1154.8, "flutter", 3000.0, FT_M, FT_M, unit="ft/s")
    # top 0.95 x 1154.8 = 1097.06, step round(10.97) = 10: 0.5 .. 1 x the top, floored to 10
    assert speeds(raw) == [540.0, 650.0, 760.0, 870.0, 980.0, 1090.0]
    assert all(p["dwell_s"] == DWELL_S for p in raw["points"])
    assert [p["name"] for p in raw["points"]] == [f"TP{k}" for k in range(1, POINTS + 1)]
    assert "0.95 x the predicted flutter speed 1155 ft/s" in text
    assert "6 test points 540 to 1090 ft/s" in text
    schedule_from_dict(raw)  # a valid schedule


def test_every_point_below_the_top_and_above_the_first_fraction():
    rng = np.random.default_rng(0)
    for v in 10.0 ** rng.uniform(0, 4, 50):
        raw, _ = default_schedule(float(v), "divergence", 1.0, 1.0, 1.0)
        s = np.array(speeds(raw))
        top = TOP_FRACTION * v
        assert np.all(s <= top * (1 + 1e-12)) and np.all(np.diff(s) > 0)
        # rounding down by a step of <= 1 % of the top
        assert s[-1] >= 0.99 * top and s[0] >= FIRST_FRACTION * top - 0.01 * top
        assert len(s) == POINTS


def test_the_envelope_top_caps_the_points_and_no_instability_takes_the_scan_top():
    raw, text = default_schedule(1154.8, "flutter", 3000.0, FT_M, FT_M, 800.0, unit="ft/s")
    assert speeds(raw)[-1] == 800.0 and speeds(raw)[0] == 400.0
    assert "flight envelope's top 800 ft/s" in text
    # an envelope above 0.95 x the flutter speed does not raise the top
    raw, _ = default_schedule(1154.8, "flutter", 3000.0, FT_M, FT_M, 2000.0)
    assert speeds(raw)[-1] == 1090.0
    raw, text = default_schedule(None, "", 500.0, FT_M, FT_M)
    assert speeds(raw)[-1] == 500.0 and "no flutter or divergence predicted" in text


def test_turbulence_in_the_models_units():
    raw, _ = default_schedule(100.0, "flutter", 300.0, FT_M, FT_M)  # ft, ft/s
    t = raw["turbulence"]
    assert t["kind"] == "dryden"
    assert t["sigma_w"] == pytest.approx(3.0)  # 0.9144 m/s = 3 ft/s
    assert t["scale_length"] == pytest.approx(1750.0)  # 533.4 m = 1750 ft
    raw, _ = default_schedule(100.0, "flutter", 300.0, 1.0, 1.0)  # SI
    assert raw["turbulence"]["sigma_w"] == SIGMA_W_M_S
    assert raw["turbulence"]["scale_length"] == SCALE_LENGTH_M


@pytest.mark.parametrize(
    "args",
    [
        (float("nan"), "flutter", 1.0, 1.0, 1.0),
        (-1.0, "flutter", 1.0, 1.0, 1.0),
        (None, "", 0.0, 1.0, 1.0),
        (None, "", 1.0, float("inf"), 1.0),
    ],
)
def test_bad_arguments_are_refused(args):
    with pytest.raises(ValueError):
        default_schedule(*args)


def test_simulate_with_the_model_only_flies_the_derived_schedule(tmp_path, capsys):
    out = tmp_path / "s.mcap"
    truth = tmp_path / "truth.json"
    rc = cli.main(
        ["simulate", str(BAH), "--mcap", str(out), "--truth", str(truth), "--as-fast-as-possible"]
    )
    assert rc == 0
    said = capsys.readouterr().out
    assert "schedule (no --schedule): 6 test points 540 to 1090 ft/s" in said
    assert "0.95 x the predicted flutter speed 1155 ft/s" in said
    flown = json.loads(truth.read_text())
    sched = flown["schedule"]
    assert [p["airspeed"] for p in sched["points"]] == [540.0, 650.0, 760.0, 870.0, 980.0, 1090.0]
    assert sched["turbulence"]["sigma_w"] == pytest.approx(3.0)
    # the session holds the six dwells: 6 x 60 s + 5 x 10 s ramps at 512 Hz
    reader = read_session(out, on_damage="raise")
    n = sum(v.samples.shape[0] for m, v in reader.values() if m.topic.endswith("/accel"))
    assert n == 512 * (6 * 60 + 5 * 10)
