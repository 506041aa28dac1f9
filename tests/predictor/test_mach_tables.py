"""Per-Mach C(k) tables: the Wagner fit is selected by the Mach number of the flutter point."""

import copy
import dataclasses
import json
import math

import numpy as np
import pytest

from flutterwatch.predictor import atmosphere
from flutterwatch.predictor.aero.wagner import fit_wagner, theodorsen
from flutterwatch.predictor.boundary import flutter_boundary, matched_loci
from flutterwatch.predictor.errors import ModelError
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.model import Wagner, parse_model

from .conftest import BAH
from .test_pk import typical_section


def test_model_file_by_mach_tables():
    raw = json.loads(BAH.read_text())
    k = np.geomspace(0.01, 2.0, 30)
    c = theodorsen(
        k / math.sqrt(1 - 0.7**2)
    )  # a stand-in table for the test, not a compressible C(k)
    raw["wagner"] = {
        "by_mach": [
            {
                "mach": 0.7,
                "fit": {
                    "terms": 2,
                    "k": k.tolist(),
                    "C_real": c.real.tolist(),
                    "C_imag": c.imag.tolist(),
                },
            },
            {"mach": 0.0, "alpha": [0.165, 0.335], "beta": [0.041, 0.32]},
        ]
    }
    m = parse_model(raw)
    assert [x[0] for x in m.wagner_by_mach] == [0.0, 0.7]  # sorted by Mach
    assert m.wagner.alpha == (0.165, 0.335)  # the lowest Mach is the default fit
    assert m.with_wagner_for_mach(0.5)[1] == 0.7 and m.with_wagner_for_mach(0.2)[1] == 0.0
    bad = copy.deepcopy(raw)
    bad["wagner"]["by_mach"][0]["mach"] = 1.2
    with pytest.raises(ModelError, match=r"wagner.by_mach\[0\].mach: must be in \[0, 1\)"):
        parse_model(bad)


def test_fit_follows_the_flutter_mach():
    sec = typical_section()  # SI; sea-level flutter near 102 m/s, Mach 0.30
    w0 = Wagner((0.165, 0.335), (0.041, 0.32), "Jones")
    k = np.geomspace(0.01, 2.0, 30)
    f8 = fit_wagner(2, k=k, c=theodorsen(k / math.sqrt(1 - 0.8**2)))
    w8 = Wagner(f8.alpha, f8.beta, "table at Mach 0.8")
    model = dataclasses.replace(sec, wagner=w0, wagner_by_mach=((0.0, w0), (0.8, w8)))
    speeds = np.linspace(5.0, 600.0, 300)
    for rho, want in ((1.225, 0.0), (0.25 * 1.225, 0.8)):
        lo, mach, m_f = matched_loci(model, speeds, rho)
        assert mach == want
        # the loci are exactly those computed with the selected fit
        direct = compute_loci(
            dataclasses.replace(sec, wagner=w0 if want == 0.0 else w8), speeds, density=rho
        )
        assert lo.flutter[0].speed == pytest.approx(direct.flutter[0].speed, rel=1e-12)
        # and the fit is the one of the nearest table to the flutter Mach V_F / a(h)
        a = atmosphere.speed_of_sound_m_s(atmosphere.altitude_from_density(rho))
        assert m_f == pytest.approx(lo.flutter[0].speed / a, rel=1e-12)
        assert abs(m_f - want) < abs(m_f - (0.8 - want))
    b = flutter_boundary(model, speeds, np.array([1.225, 0.25 * 1.225]))
    assert [p.mach for p in b.points] == [0.0, 0.8]
