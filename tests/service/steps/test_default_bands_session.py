"""Issue 11: the monitor's pipeline with loci and no identification configuration.

Data: the demo's simulated BAH session (``flutterwatch.demo.demo_schedule``: seven 90 s test points at
600-1100 ft/s, Dryden turbulence plus a 1-15 Hz sweep at s5_h3, 512 Hz, 10 accelerometers, 5 %
noise), fed in-process to the pipeline the monitor and the replay run, with the BAH loci and no
``identify`` section: the sub-bands follow the loci at each test point's EAS. Checked: the trend
alarm on mode 2 is raised below the predicted flutter speed (1155 ft/s = 352 m/s EAS), as the
demo does with its hand-set band 2.5-16 Hz; mode 2 (the flutter mode) and mode 4 are identified
and matched at every test point, and modes 3 and 5 (predicted 7.3 and 13-14 Hz) wherever the loci
predict them damped below 7.5 % (600-870 ft/s). More damped (8-11 % from 960 ft/s on) they are
found at some test points only -- as with the demo's hand-set band (measured on this session with
the former code and 2.5-16 Hz: mode 5 missing at 4 of 7 test points, mode 3 at 1). Where exactly
detection stops depends on the machine's rounding: mode 3 at 1020 ft/s (8.9 %) was found on an
Intel Xeon and is not on an AMD EPYC (its poles wander over 7.25-7.64 Hz and 6.6-12 % with the
model order, stable at 5 of the 20 orders where a mode needs 6); the test asked for it until then.
On the former defaults (band from the loci, 1.4-62 Hz, lags 0.3 s) every test point gave "no
modes identified".
The plan (the demo's test-point speeds) is the only configuration: it tells the trend alarm the
next test point. (Following every predicted mode also watches mode 10, 47.6 Hz at zeta 0.5 %,
below the threshold's minimum by design, which the threshold notes (``as_predicted``);
``identify.modes`` restricts the sub-bands to chosen loci modes.)

The issue's own session (five points at 500-940 ft/s, all predicted damped below 8.3 %) with an
empty configuration: modes 2-5 at every test point and the trend alarm before flutter
(``test_the_issues_session_with_no_configuration_at_all``).
"""

from __future__ import annotations

import pytest

from flutterwatch.demo import DWELL_S, EXCITER, SPEEDS_FT_S, demo_schedule, eas_m_s
from flutterwatch.identify.bands import HALF_WIDTH
from flutterwatch.identify.matching import predictions_at
from flutterwatch.predictor.locifile import read_loci
from flutterwatch.service import wire
from flutterwatch.service.clock import VirtualClock
from flutterwatch.service.config import IdentifyConfig, config_from_dict
from flutterwatch.service.events import AlarmEvent, EstimateEvent
from flutterwatch.service.pipeline import Pipeline, run_pipeline
from flutterwatch.service.sources.sequence import SequenceTracker
from flutterwatch.service.steps.identify_step import sub_bands
from flutterwatch.service.stream import Received
from tests.service.simfeed import SLUG_FT3, simulated_messages, write_bah_loci

FLUTTER_FT_S = 1155.0  # the loci's first flutter (mode 2), tests/identify/test_bah_wing.py
RHO_SLUG_FT3 = 0.002378
#: modes 3 and 5 must be found where the loci predict them damped below this (module doc)
DETECTABLE_ZETA = 0.075


def _received(msgs):
    trackers: dict[str, SequenceTracker] = {}
    for i, (stream, v) in enumerate(msgs):
        check = trackers.setdefault(stream, SequenceTracker()).check(v.run_id, v.seq)
        yield Received(
            stream, f"flutterwatch/test/{stream}", v, 1_000_000 * (i + 1), wire.encode(v), check
        )


class _Collect:
    def __init__(self) -> None:
        self.events: list[object] = []

    def handle(self, event: object) -> None:
        self.events.append(event)

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def loci(tmp_path_factory):
    return read_loci(write_bah_loci(tmp_path_factory.mktemp("loci") / "loci.json"))


def _run(schedule, loci, config):
    sink = _Collect()
    p = Pipeline(config_from_dict(config), loci, sinks=[sink], clock=VirtualClock(), run_id="m")
    run_pipeline(list(_received(simulated_messages(schedule, seed=1))), p)
    return sink.events


@pytest.fixture(scope="module")
def session(loci):
    plan = [round(eas_m_s(v, loci.speed_m_s, RHO_SLUG_FT3 * SLUG_FT3), 3) for v in SPEEDS_FT_S]
    return _run(demo_schedule(), loci, {"plan": {"airspeeds_eas_m_s": plan}}), loci


#: the issue's session: five 90 s test points at 500-940 ft/s (0.43-0.81 of the flutter speed)
ISSUE_SPEEDS_FT_S = (500.0, 610.0, 720.0, 830.0, 940.0)
ALL_POINTS = [f"s{k}_h{h}" for k in range(1, 6) for h in (1, 3)]


def _issue_schedule(at):
    schedule = demo_schedule()
    excitation = dict(EXCITER, at=at)
    schedule["points"] = [
        {"airspeed": v, "dwell_s": DWELL_S, "name": f"TP{k + 1}", "excitation": excitation}
        for k, v in enumerate(ISSUE_SPEEDS_FT_S)
    ]
    return schedule


def _test_points(events):
    return [e for e in events if isinstance(e, EstimateEvent) and e.estimate.window == "test_point"]


def _trend_alarms(events, mode):
    return [
        e.alarm
        for e in events
        if isinstance(e, AlarmEvent)
        and e.action == "raised"
        and e.alarm.kind == "trend"
        and e.alarm.mode == mode
    ]


@pytest.mark.slow
def test_modes_2_to_5_at_every_test_point(session):
    events, loci = session
    tps = _test_points(events)
    ids = [f"TP{k + 1}" for k in range(len(SPEEDS_FT_S))]
    assert [e.estimate.test_point_id for e in tps] == ids
    for e, v in zip(tps, SPEEDS_FT_S, strict=True):
        assert e.result.n_samples >= 0.9 * DWELL_S * 512
        found = {m.estimate.predicted_mode for m in e.modes}
        damped = {p.mode: p.damping_ratio for p in predictions_at(loci, v)}
        need = {2, 4} | {m for m in (3, 5) if damped[m] < DETECTABLE_ZETA}
        assert need <= found, (
            e.estimate.test_point_id,
            sorted((round(m.estimate.frequency_hz, 2), m.estimate.predicted_mode) for m in e.modes),
        )


@pytest.mark.slow
def test_trend_alarm_before_flutter(session):
    events, loci = session
    flutter_eas = FLUTTER_FT_S * loci.speed_m_s
    trend = _trend_alarms(events, 2)
    assert trend, "no trend alarm on mode 2"
    assert trend[0].airspeed_eas_m_s < flutter_eas


@pytest.mark.slow
@pytest.mark.parametrize("at", [["s5_h3"], ALL_POINTS], ids=["sweep_tip", "sweep_all_points"])
def test_the_issues_session_with_no_configuration_at_all(loci, at):
    """Five points at 500-940 ft/s, the demo's turbulence and 1-15 Hz sweep (at the tip's
    trailing edge, as the demo, or at all ten control points in phase), and an empty
    configuration: no band, no modes, no plan (the trend looks 15 % beyond the last point).

    Mode 2's damping rises and then falls here (loci: 2.5, 3.0, 3.1, 2.7, 1.9 %), and the last
    point is 0.81 of the flutter speed. The trend alarm must come before flutter, at the latest
    after the last point (check speed 1.15 x 940 = 1081 ft/s, where the loci give 0.6 %); here
    the quadratic warns after TP4 (tip) or TP5 (all points). With all ten points in phase the
    sweep hardly moves mode 3 (7.3 Hz, 3.2 % at 500 ft/s): this feed finds it at TP1 (2.9 +-
    1.0 %), but a ``flutterwatch simulate`` recording of the same schedule (another noise
    realisation) did not -- its poles stable in frequency and damping, not in shape -- so at TP1
    of that variant only modes 2, 4 and 5 are required."""
    events = _run(_issue_schedule(at), loci, {})
    tps = _test_points(events)
    assert [e.estimate.test_point_id for e in tps] == [f"TP{k + 1}" for k in range(5)]
    for k, e in enumerate(tps):
        found = {m.estimate.predicted_mode for m in e.modes}
        need = {2, 3, 4, 5} if at == ["s5_h3"] or k > 0 else {2, 4, 5}
        assert need <= found, (e.estimate.test_point_id, sorted(found))
    trend = _trend_alarms(events, 2)
    assert trend, "no trend alarm on mode 2"
    assert trend[0].airspeed_eas_m_s < FLUTTER_FT_S * loci.speed_m_s


def test_sub_bands_follow_the_loci_at_the_eas(tmp_path):
    loci = read_loci(write_bah_loci(tmp_path / "loci.json"))
    for v_ft_s in (600.0, 1100.0):
        eas = v_ft_s * loci.speed_m_s
        f2 = {p.mode: p.frequency_hz for p in predictions_at(loci, v_ft_s)}[2]
        # only mode 2 followed: one sub-band [f2 / 2, 2 f2] around its prediction at this EAS
        (band,) = sub_bands(IdentifyConfig(modes=(2,)), loci, 512.0, eas)
        assert band.band == pytest.approx((f2 / HALF_WIDTH, f2 * HALF_WIDTH))
        # every predicted mode below 0.4 x 512 Hz: mode 2's group is the second sub-band
        bands = sub_bands(IdentifyConfig(), loci, 512.0, eas)
        assert any(b.predicted == (pytest.approx(f2),) for b in bands)
    # a configured band is the hand-set one (no loci), outside the loci's speeds the octave plan
    (hand,) = sub_bands(IdentifyConfig(band=(2.5, 9.0)), loci, 512.0, 300.0)
    assert hand.band == (2.5, 9.0)
    assert sub_bands(IdentifyConfig(), loci, 512.0, 1e4) == sub_bands(
        IdentifyConfig(), None, 512.0, None
    )
