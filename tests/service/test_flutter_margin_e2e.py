"""End to end over zenoh: the Zimmerman-Weissenburger margin on a model whose pair is identifiable.

The typical section of ``models/typical_section.json`` (plunge and pitch coalescing toward
flutter at 112.7 m/s EAS, both lightly damped on the way: predicted zeta 1-7 %) flown by
``flutterwatch simulate`` (two accelerometers at 128 Hz, 5 % noise, Dryden turbulence
sigma_w 1 m/s, 60 s per test point at 0.45-0.80 of the flutter speed, 25x real time) into
``flutterwatch monitor`` with the loci predicted from the same model, both processes on
loopback. The monitor takes the pair from the loci (mode 2's predicted partner is mode 1) and
must show the margin falling with dynamic pressure and alarm before the flutter speed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.service.conftest import free_port, start_monitor, start_simulate

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "typical_section.json"
FRACTIONS = (0.45, 0.55, 0.65, 0.72, 0.80)  # of the predicted flutter speed
SEED = 1  # the assertions hold for seeds 1, 2 and 3 (checked when written)


def test_flutter_margin_alarms_before_flutter_on_an_identifiable_pair(procs, tmp_path):
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.locifile import read_loci, write_loci
    from flutterwatch.predictor.model import load_model

    model = load_model(MODEL)
    from flutterwatch.service.model_source import model_extra

    write_loci(
        tmp_path / "loci.json",
        compute_loci(model, np.arange(2.0, 201.0, 1.0)),
        model.units,
        model_extra(MODEL),
    )  # the model embedded, as predict writes it
    v_f = read_loci(tmp_path / "loci.json").flutter[0]["speed"]  # SI at sea level: EAS
    assert v_f == pytest.approx(112.74, abs=0.05)
    speeds = [round(x * v_f, 1) for x in FRACTIONS]
    sched = {
        "acceleration_s": 5.0,
        "turbulence": {"kind": "dryden", "sigma_w": 1.0, "scale_length": 500.0},
        "points": [
            {"airspeed": v, "dwell_s": 60.0, "name": f"TP{k + 1}"} for k, v in enumerate(speeds)
        ],
    }
    # the threshold alarm is set below this section's own pitch damping (1.3 % predicted at the
    # first point: the default 1.5 % would hold every point and say nothing about the margin)
    # no identification settings: the monitor follows the loci (sub-bands around both modes)
    config = {
        "alarms": {"threshold": {"damping_ratio_min": 0.005}},
        "segment": {"window_length_s": 30.0, "window_hop_s": 30.0},
        "plan": {"airspeeds_eas_m_s": [*speeds, round(0.88 * v_f, 1)]},
    }
    port = free_port()
    report = tmp_path / "report.json"
    mon = start_monitor(
        procs, tmp_path, port, tmp_path / "loci.json", "--report", str(report), config=config
    )
    src = start_simulate(
        procs,
        tmp_path,
        port,
        MODEL,
        sched,
        "--rate",
        "128",
        "--sensors",
        "all",
        "--seed",
        str(SEED),
    )
    assert src.wait(240) == 0, src.stderr()[-2000:]
    assert mon.wait(120) == 0, mon.stderr()[-3000:]
    r = json.loads(report.read_text())
    assert [t["id"] for t in r["test_points"]] == [f"TP{k + 1}" for k in range(len(speeds))]
    assert r["notes"] == []  # the pair is identifiable: nothing "not applicable"
    # the model embedded in the loci updated after every test point (issue 17), the simulated
    # section being the model: the updated flutter speed stays near the loci's. Measured (seed
    # 1): 114.6 +- 1.2 m/s after TP1 to 113.9 +- 0.6 after TP5, i.e. 1.0 % and 2.0 sigma above
    # the truth: this section's identified dampings run high (the fit finds 0.31 +- 0.17 % of
    # added damping for a truth of 0), so the check is 1.5 % of the flutter speed, not sigma
    upd = [f for f in r["flutter_estimates"] if f["method"] == "model_update" and f["mode"] == 2]
    assert [f["test_point"] for f in upd] == [f"TP{k + 1}" for k in range(len(speeds))]
    assert abs(upd[-1]["flutter_speed_eas_m_s"] / v_f - 1) < 0.015, upd[-1]
    # the margin F of the pair (2, 1) at each test point where both were identified (F +- sigma
    # at dynamic pressure q): falling with q as the coalescence approaches - the weighted
    # least-squares slope of F on q is negative by more than 3 of its sigmas
    pts = {}
    for d in r["decisions"]:
        for m in d["modes"]:
            if m["mode"] == 2 and m.get("flutter_margin") is not None:
                pts[m["flutter_margin_dynamic_pressure_pa"]] = (
                    m["flutter_margin"],
                    m["flutter_margin_std"],
                )
    q = np.array(sorted(pts))
    f, s = (np.array([pts[x][i] for x in q]) for i in (0, 1))
    assert len(q) >= 3 and np.all(f > 0), pts
    w = 1 / s**2
    qm = np.sum(w * q) / np.sum(w)
    slope = np.sum(w * (q - qm) * f) / np.sum(w * (q - qm) ** 2)
    slope_std = 1 / np.sqrt(np.sum(w * (q - qm) ** 2))
    assert slope < -3 * slope_std, (slope, slope_std, pts)
    # the alarm comes before the flutter speed, with planned points still below it
    fm = [a for a in r["alarms"] if a["kind"] == "flutter_margin"]
    assert fm, r["alarms"]
    assert fm[0]["airspeed_eas_m_s"] <= speeds[-2] + 0.1
    assert any(a["level"] == "warning" for a in fm)
    # the margin's own flutter-speed estimate after the last point: the truth within 3 sigma
    # (and within 20 %: F is only nearly quadratic in q with the Wagner lags; 6 % measured)
    est = [f for f in r["flutter_estimates"] if f["method"] == "flutter_margin"]
    last = est[-1]
    assert last["test_point"] == "TP5" and last["mode"] == 2
    assert abs(last["flutter_speed_eas_m_s"] - v_f) <= 3 * last["flutter_speed_std_eas_m_s"]
    assert abs(last["flutter_speed_eas_m_s"] / v_f - 1) < 0.2
    # and the go / no-go follows: no no-go before the margin alarms (at the first point a hold
    # is possible: the pitch mode's 1.3 % damping is not always confidently positive from 60 s),
    # no-go once it warns
    verdict = {d["test_point_id"]: d["decision"] for d in r["decisions"]}
    assert verdict["TP1"] in ("go", "hold")
    assert verdict[next(a["test_point_id"] for a in fm if a["level"] == "warning")] == "no-go"
