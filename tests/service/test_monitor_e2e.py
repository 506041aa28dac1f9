"""End to end, separate processes over zenoh: the simulated BAH wing flown toward flutter.

The publisher simulates the BAH wing (10 accelerometers, 512 Hz, Dryden turbulence sigma_w =
3 ft/s as the only excitation, 5 % sensor noise, 90 s per test point) at 25x real time (the
monitor processes the two streams in their data-time order, whatever the delivery jitter between
keys, so the speed-up does not change the test points); the monitor
(`flutterwatch monitor`) matches to the loci predicted from the same model and writes its report.
The predicted (and, with the truth unchanged, the simulated) first flutter is mode 2 at
1154.8 ft/s = 352.0 m/s EAS (sea-level density: TAS = EAS).

Configuration (``CONFIG``): no identification band: the default sub-bands follow the loci at each
test point's EAS, for the watched modes 2-5 (``identify.modes``, as the demo: mode 1, with zeta
> 0.2 above 300 ft/s, is not identifiable, and the lightly damped mode 10 at 47.6 Hz would raise
threshold alarms the flight does not watch). Mode 2 must be found at every test point (before
issue 11's second part it was missed at 700 ft/s, where its sub-band's damping "stability"
between model orders was decided by noise, and this test needed the hand band 2.5-16 Hz); the
Zimmerman-Weissenburger margin is on: the flutter partner of mode 2 is that unidentifiable mode
1, and the monitor must say so (not applicable) rather than compute it on another pair; the
planned test points are given so that the trend alarm extrapolates to 1.15 x the next one.
"""

from __future__ import annotations

import json

import pytest

from tests.service.conftest import free_port, start_monitor, start_publisher
from tests.service.simfeed import FT_M, truth_flutter_speed_ft_s

pytestmark = pytest.mark.slow


def config(speeds_ft_s: list[float]) -> dict:
    return {
        "identify": {"modes": [2, 3, 4, 5]},
        "segment": {"window_length_s": 30.0, "window_hop_s": 30.0},
        "plan": {"airspeeds_eas_m_s": [v * FT_M for v in speeds_ft_s]},
    }


def fly(procs, tmp_path, loci, speeds: list[float], *extra: str, seed: int = 1) -> dict:
    port = free_port()
    report = tmp_path / "report.json"
    mon = start_monitor(procs, tmp_path, port, loci, "--report", str(report), config=config(speeds))
    pub = start_publisher(
        procs,
        tmp_path,
        port,
        "--bah",
        ",".join(map(str, speeds)),
        "--dwell",
        "90",
        "--speedup",
        "25",
        "--seed",
        str(seed),
        "--eos",
        *extra,
    )
    pub.wait_line("done", timeout=300)
    sent = int(next(x for x in reversed(pub.lines) if x.startswith("sent ")).split()[1])
    assert mon.wait(120) == 0, mon.stderr()[-3000:]
    r = json.loads(report.read_text())
    # nothing lost on the way, everything processed in data-time order (no stream timed out)
    src = r["ingest"]["source"]
    assert src["queue_drops"] == {} and src["sequence"]["accel"]["gaps"] == 0
    assert r["ingest"]["accel_blocks"] == sent
    assert r["ingest"]["order"]["silences"] == {"accel": 0, "flight": 0}
    assert [t["id"] for t in r["test_points"]] == [f"TP{k + 1}" for k in range(len(speeds))]
    return r


def test_trend_alarm_fires_at_least_one_test_point_before_flutter(procs, tmp_path, bah_loci):
    speeds = [600, 700, 800, 900, 950, 1000, 1050, 1100]
    v_flutter = truth_flutter_speed_ft_s()
    assert v_flutter == pytest.approx(1154.8, abs=1.0)  # the simulated aircraft's own flutter
    r = fly(procs, tmp_path, bah_loci, speeds)
    # every test point identified mode 2 within 3 % of its predicted frequency (at 3.0-3.4 Hz
    # with 90 s of turbulence response, sigma_f / f is ~0.5 %)
    for tp in r["test_points"]:
        (m2,) = [m for m in tp["modes"] if m["predicted_mode"] == 2]
        assert m2["frequency_hz"] == pytest.approx(m2["predicted_frequency_hz"], rel=0.03)
    trend = [a for a in r["alarms"] if a["kind"] == "trend" and a["mode"] == 2]
    assert trend, r["alarms"]
    first = min(a["airspeed_eas_m_s"] for a in trend)
    # fired at a test point with at least one more planned point below the flutter speed
    below_flutter = [v * FT_M for v in speeds if v < v_flutter]
    assert first <= below_flutter[-2] + 1.0, (first, below_flutter)
    # the flutter margin: mode 2's predicted partner, mode 1, is too damped to identify: said
    # once, no margin computed on another pair
    assert len(r["notes"]) == 1 and r["notes"][0].startswith(
        "not applicable: partner mode 1 of mode 2"
    ), r["notes"]
    assert not any(a["kind"] == "flutter_margin" for a in r["alarms"])
    # go / no-go: go after every point below 0.65 of the flutter speed (from 3 test points on,
    # a trend caution - a hold - can come from the scatter of a short linear fit: measured once at
    # 0.69); no-go after the first trend warning
    v_f = v_flutter * FT_M
    verdict = {d["test_point_id"]: d["decision"] for d in r["decisions"]}
    for tp in r["test_points"]:
        if tp["airspeed_eas_m_s"] < 0.65 * v_f:
            assert verdict[tp["id"]] == "go", r["decisions"]
    warn = [a for a in trend if a["level"] == "warning"]
    if warn:
        assert verdict[warn[0]["test_point_id"]] == "no-go"


def test_no_alarm_well_below_flutter(procs, tmp_path, bah_loci):
    r = fly(procs, tmp_path, bah_loci, [650, 700, 750])  # 0.56-0.65 of the flutter speed
    assert r["alarms"] == []
    for tp in r["test_points"]:
        assert any(m["predicted_mode"] == 2 for m in tp["modes"])


def test_deviation_alarm_when_the_aircraft_is_not_the_model(procs, tmp_path, bah_loci):
    # the simulated aircraft has 2 % more viscous damping on every in-vacuo mode than the model
    r = fly(procs, tmp_path, bah_loci, [650, 700, 750], "--added-damping", "0.02")
    dev = [a for a in r["alarms"] if a["kind"] == "deviation"]
    assert dev, r["alarms"]
    assert all("more" in a["message"] for a in dev)  # more damped than predicted, as simulated
