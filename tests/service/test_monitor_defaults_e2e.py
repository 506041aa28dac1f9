"""End to end over zenoh with no configuration: `flutterwatch monitor --loci` and nothing else.

Issue 11's must-show for the monitor: a new user who starts ``flutterwatch monitor`` with the
loci, as docs/source.md shows, and flies ``flutterwatch simulate`` of the BAH wing (the issue's
session: five 90 s test points at 500-940 ft/s, 0.43-0.81 of the predicted flutter speed 1155
ft/s; Dryden turbulence sigma_w 3 ft/s plus the demo's 1-15 Hz sweep at the tip; 512 Hz, all
ten accelerometers, 5 % noise, 25x real time) gets modes 2-5 identified and matched at every test
point and the trend alarm on mode 2 before flutter. No band, no modes, no plan: the sub-bands
follow the loci at each test point's EAS, every predicted mode is followed, and the trend looks
15 % beyond the last point. (Under the first defaults this session gave "no modes identified"
at every test point.) The same session in-process, and with the sweep at all ten control points:
tests/service/steps/test_default_bands_session.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flutterwatch.demo import EXCITER
from tests.service.conftest import free_port, start_monitor, start_simulate
from tests.service.simfeed import FT_M

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "bah_wing.json"
SPEEDS_FT_S = (500.0, 610.0, 720.0, 830.0, 940.0)
FLUTTER_FT_S = 1155.0  # the loci's first flutter (mode 2), tests/identify/test_bah_wing.py


def test_monitor_with_only_the_loci_finds_modes_2_to_5_and_alarms(procs, tmp_path, bah_loci):
    schedule = {
        "acceleration_s": 10.0,
        "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
        "points": [
            {"airspeed": v, "dwell_s": 90.0, "name": f"TP{k + 1}", "excitation": EXCITER}
            for k, v in enumerate(SPEEDS_FT_S)
        ],
    }
    port = free_port()
    report = tmp_path / "report.json"
    mon = start_monitor(procs, tmp_path, port, bah_loci, "--report", str(report))
    src = start_simulate(procs, tmp_path, port, MODEL, schedule)
    assert src.wait(240) == 0, src.stderr()[-2000:]
    assert mon.wait(180) == 0, mon.stderr()[-3000:]
    r = json.loads(report.read_text())
    assert r["ingest"]["source"]["queue_drops"] == {}
    assert [t["id"] for t in r["test_points"]] == [f"TP{k + 1}" for k in range(5)]
    for t in r["test_points"]:
        found = {m["predicted_mode"] for m in t["modes"] if m["method"] == "ssi-cov"}
        assert {2, 3, 4, 5} <= found, (t["id"], sorted(m for m in found if m is not None))
        # and where the loci put them: within 2 % of the predicted frequency
        for m in t["modes"]:
            if m["predicted_mode"] in (2, 3, 4, 5) and m["method"] == "ssi-cov":
                assert m["frequency_hz"] == pytest.approx(m["predicted_frequency_hz"], rel=0.02)
    trend = [a for a in r["alarms"] if a["kind"] == "trend" and a["mode"] == 2]
    assert trend, [a["message"] for a in r["alarms"]]
    assert trend[0]["airspeed_eas_m_s"] < FLUTTER_FT_S * FT_M
