"""The flutter-margin pair from the loci, and 'not applicable' where its assumptions fail."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.locifile import read_loci, write_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.service.config import FlutterMarginConfig, QualityConfig
from flutterwatch.service.steps.alarms import ModePoint, check_flutter_margins, flutter_partner
from flutterwatch.service.steps.match import Matcher
from flutterwatch.service.steps.segment import dynamic_pressure_pa

MODELS = Path(__file__).resolve().parents[3] / "models"


def alarm_loci(name, speeds, tmp_path):
    model = load_model(MODELS / name)
    path = tmp_path / "loci.json"
    write_loci(path, compute_loci(model, speeds), model.units)
    lf = read_loci(path)
    return Matcher(lf).alarm_loci(), lf


def exact_history(al, modes, eas_values):
    """Test points whose estimates are the predictions themselves (sigma 0.001 Hz / 0.0005)."""
    hist = []
    for i, v in enumerate(eas_values):
        tp = []
        for mode in modes:
            w, z = al[mode].at(v)
            tp.append(
                ModePoint(mode, v, dynamic_pressure_pa(v), i, w / (2 * np.pi), 0.001, z, 0.0005)
            )
        hist.append(tuple(tp))
    return hist


def test_typical_section_pair_and_margin_extrapolate_to_the_predicted_flutter(tmp_path):
    al, lf = alarm_loci("typical_section.json", np.linspace(2.0, 200.0, 199), tmp_path)
    partner, v_f = flutter_partner(al, 2)
    # plunge (mode 1) and pitch (mode 2) coalesce; the crossing of the locus is the loci file's
    # flutter speed (SI model at sea level: EAS = TAS) to the interpolation between grid points
    assert partner == 1 and flutter_partner(al, 1) is None
    assert v_f == pytest.approx(lf.flutter[0]["speed"], rel=1e-3)
    hist = exact_history(al, (1, 2), [x * v_f for x in (0.4, 0.5, 0.6, 0.7)])
    (a,) = check_flutter_margins(hist, 0.75 * v_f, FlutterMarginConfig(), QualityConfig(), al)
    assert a.mode == (2, 1) and a.evidence["applicable"] is True
    assert a.evidence["pair_choice"] == "predicted_coalescence"
    margins = a.evidence["margins"]
    assert all(x > y > 0 for x, y in itertools.pairwise(margins))  # falling with q
    # F is exactly quadratic in q only with quasi-steady aerodynamics; with the Wagner lags of
    # the transient method it is nearly so: the extrapolation from 0.4-0.7 of the flutter speed
    # lands within 2 % (measured 1.1 % low), inside its 2 sigma (measured sigma 4.1 m/s)
    v_zw = a.evidence["flutter_eas_m_s"]
    assert v_zw == pytest.approx(v_f, rel=0.02)
    assert abs(v_zw - v_f) <= 2 * a.evidence["flutter_eas_std_m_s"]
    assert a.alarm is None  # the check speed 1.15 x 0.75 = 0.86 of flutter is clear


def test_bah_flutter_partner_is_mode_1_and_the_margin_not_applicable(tmp_path):
    al, _ = alarm_loci("bah_wing.json", np.linspace(0.0, 1400.0, 141), tmp_path)
    partner, v_f = flutter_partner(al, 2)
    assert partner == 1 and v_f == pytest.approx(352.0, abs=0.5)  # 1154.8 ft/s
    # mode 1 is predicted at zeta 0.21 at 600 ft/s (182.9 m/s), 0.42 at 870 ft/s: not identifiable
    hist = exact_history(al, (2, 3, 4, 5), [182.9, 228.6, 265.2])
    out = check_flutter_margins(hist, 292.6, FlutterMarginConfig(), QualityConfig(), al)
    assert len(out) == 1  # no other pair is chosen in its place (modes 4-5 were, before)
    a = out[0]
    assert a.alarm is None and a.mode == (2, 1) and a.evidence["applicable"] is False
    z1 = al[1].at(265.2)[1]  # at the latest test point: 0.42
    assert z1 > 0.3 and a.evidence["reason"].startswith(
        f"not applicable: partner mode 1 of mode 2 is predicted at damping {100 * z1:.0f} %"
    )


def test_a_partner_outside_the_band_is_not_applicable(tmp_path):
    al, _ = alarm_loci("typical_section.json", np.linspace(2.0, 200.0, 199), tmp_path)
    _, v_f = flutter_partner(al, 2)
    hist = exact_history(al, (2,), [0.5 * v_f])
    f1 = al[1].at(0.5 * v_f)[0] / (2 * np.pi)
    (a,) = check_flutter_margins(
        hist, None, FlutterMarginConfig(), QualityConfig(), al, band_hz=(f1 + 0.5, 20.0)
    )
    assert (
        a.evidence["applicable"] is False
        and "outside the identification band" in a.evidence["reason"]
    )
    # inside the band and not yet measured together: nothing to assess yet
    assert (
        check_flutter_margins(
            hist, None, FlutterMarginConfig(), QualityConfig(), al, band_hz=(1.0, 20.0)
        )
        == []
    )
