"""`flutterwatch predict`'s printed summary: frequencies in Hz beside rad/s (issue 16)."""

from __future__ import annotations

import math

import numpy as np

from flutterwatch import models
from flutterwatch.commands.predict import summary_table
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.model import load_model


def test_the_summary_gives_hz_beside_rad_s():
    model = load_model(models.path())
    loci = compute_loci(model, np.arange(100.0, 1401.0, 10.0))
    lines = summary_table(loci, "ft/s").splitlines()
    vib = next(ln for ln in lines if "vibration frequencies [Hz (rad/s)]" in ln)
    first = vib.split(": ")[1].split(", ")[0]  # "2.037 (12.798)"
    hz, rad = float(first.split()[0]), float(first.split()[1].strip("()"))
    assert hz == round(rad / (2 * math.pi), 3)  # the same frequency, rounded alike
    (row,) = [ln.split() for ln in lines if ln.strip().startswith("flutter")]
    f_hz, w = float(row[3]), float(row[4])
    assert f_hz == round(w / (2 * math.pi), 3)
    assert w == round(loci.flutter[0].frequency_rad_s, 3)  # BAH: 18.964 rad/s = 3.018 Hz
