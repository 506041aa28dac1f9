"""The default speed range (predictor/speeds.py): round steps, the scan, past the instability."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.predictor.speeds import (
    ENVELOPE_MARGIN,
    EXTEND,
    FAR_K,
    PAST,
    POINTS,
    SCAN_K,
    default_speeds,
    round_step,
)
from flutterwatch.predictor.structure import vibration_frequencies
from tests.commands.conftest import MODEL


@pytest.mark.parametrize(
    "step, want",
    [
        (0.7, 0.5),
        (1.0, 1.0),
        (1.99, 1.0),
        (2.4, 2.0),
        (2.5, 2.5),
        (4.99, 2.5),
        (5.0, 5.0),
        (9.99, 5.0),
        (10.0, 10.0),
        (12.03, 10.0),
        (0.013, 0.01),
        (1e-3, 1e-3),
        (3.7e5, 2.5e5),
    ],
)
def test_round_step_is_the_largest_round_number_not_above(step, want):
    assert round_step(step) == pytest.approx(want, rel=1e-12)


def test_bah_range_runs_past_the_first_flutter_with_the_hand_set_result():
    """The BAH wing: the scan finds mode 2's flutter; the range ends 1.25 x past it on a round
    step, and the loci over it give the flutter and divergence speeds of the demo's hand-set
    range 100:1400:10 (the refinement makes them grid-independent to its tolerance), and the
    divergence the hand-set range misses (it ends below it) at the paper's 1419.9 ft/s."""
    model = load_model(MODEL)
    calls = []

    def scan(v):
        calls.append(v)
        return compute_loci(model, v)

    rng = default_speeds(model, scan)
    assert len(calls) == 1  # found in the first scan: its top is at k = 0.05 of omega_1
    w1, b = vibration_frequencies(model)[0], model.reference.semichord
    assert calls[0][-1] == pytest.approx(w1 * b / SCAN_K)
    hand = compute_loci(model, np.arange(100.0, 1400.0 + 1e-9, 10.0))
    assert rng.instability_kind == "flutter"
    assert rng.instability == pytest.approx(hand.flutter[0].speed, abs=0.5)
    assert rng.step == 10.0  # 1.25 x 1154.8 / 120 = 12.0 -> 10
    assert rng.speeds[0] == 10.0 and rng.speeds[-1] == 1450.0
    got = compute_loci(model, rng.speeds)
    assert got.flutter[0].speed == pytest.approx(hand.flutter[0].speed, abs=0.05)
    assert not hand.divergence
    published = model_file_results()["divergence_speed_ft_s"]
    assert got.divergence[0].speed == pytest.approx(published, abs=0.1)  # 4 digits printed
    assert "1.25 x the first flutter" in rng.describe("ft/s")


def model_file_results():
    import json

    return json.loads(MODEL.read_text())["published_results"]


def fake_scan(instability: float | None, kind: str = "flutter"):
    """A scan whose loci hold one event at ``instability`` once the speeds reach it."""
    seen = []

    def scan(v):
        seen.append(float(v[-1]))
        hit = instability is not None and v[-1] >= instability
        ev = [SimpleNamespace(speed=instability)] if hit else []
        return SimpleNamespace(
            flutter=ev if kind == "flutter" else [], divergence=ev if kind != "flutter" else []
        )

    return scan, seen


def test_scan_extends_until_it_finds_the_instability_then_runs_past_it():
    model = load_model(MODEL)
    w1, b = vibration_frequencies(model)[0], model.reference.semichord
    first = w1 * b / SCAN_K
    scan, seen = fake_scan(5.0 * first, "divergence")  # beyond the first two scans
    rng = default_speeds(model, scan)
    np.testing.assert_allclose(seen, [first, first * EXTEND, first * EXTEND**2])
    assert rng.instability == 5.0 * first and rng.instability_kind == "divergence"
    end = PAST * 5.0 * first
    assert rng.speeds[-1] >= end - 1e-9 and rng.speeds[-1] < end + rng.step
    assert POINTS <= rng.speeds.size < 2 * POINTS + 1
    np.testing.assert_allclose(np.diff(rng.speeds), rng.step)


def test_no_instability_scans_to_the_far_limit_and_says_so():
    model = load_model(MODEL)
    w1, b = vibration_frequencies(model)[0], model.reference.semichord
    scan, seen = fake_scan(None)
    rng = default_speeds(model, scan)
    assert seen[-1] == pytest.approx(w1 * b / FAR_K)  # ten times the first scan's top
    assert rng.instability is None and rng.scanned_to == pytest.approx(w1 * b / FAR_K)
    assert rng.speeds[-1] >= rng.scanned_to - 1e-9
    assert "no flutter or divergence found up to" in rng.describe("ft/s")


def test_envelope_and_density_scale_widen_the_range():
    model = load_model(MODEL)
    scan, _ = fake_scan(1000.0)
    base = default_speeds(model, scan)
    assert base.speeds[-1] == pytest.approx(PAST * 1000.0, abs=base.step)
    wide = default_speeds(model, scan, envelope_top=1500.0)
    assert wide.speeds[-1] >= ENVELOPE_MARGIN * 1500.0 - 1e-9
    assert "at least 1.2 x the envelope's 1500 ft/s" in wide.describe("ft/s")
    assert "envelope" not in default_speeds(model, scan, envelope_top=100.0).describe("ft/s")
    boundary = default_speeds(model, scan, scale=2.0)  # e.g. density down to a quarter
    assert boundary.speeds[-1] >= 2.0 * PAST * 1000.0 - 1e-9
    assert "x 2 for the lowest density" in boundary.describe("ft/s")
