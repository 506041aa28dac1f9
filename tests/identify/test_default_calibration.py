"""Issue 11 item 5: the standard deviations of the default path still cover the truth.

The BAH wing at 1000 ft/s (mode 2: 3.10 Hz, zeta 1.37 %), 50 records of 120 s at 200 Hz each
(seeds 100-149), under white point forces and under turbulence (``bah_records.py``), identified
with the defaults and no band (``flutterwatch identify DATA --rate 200``) and with
``--loci --speed``. Asserted (the issue's): the truth within +-2 sigma in >= 80 % of the records;
the spread of the damping estimates within [0.7, 1.4] x the mean reported sigma, for both
excitations.

Why 50 records, not 20: the spread ratio of 20 records scatters far more than one would hope.
Over 150 turbulence records (seeds 100-249) it is 1.09, but its successive groups of 20 gave
0.63, 0.96, 0.89, 0.91, 1.48, 0.95 and 0.99: seeds 100-119 alone had shown sigma "conservative
by 1.6x", a property of those 20 records, not of sigma (docs/identify.md "Uncertainty"). With 50
records the ratio's sampling scatter is near 10 %, so [0.7, 1.4] tests the calibration rather
than the draw. Measured (this code, seeds 100-149): docs/identify.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from flutterwatch.commands.identify import main as identify_main
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.locifile import write_loci
from tests.identify.bah_records import (
    bah_model,
    names,
    point_force_record,
    truth,
    turbulence_record,
)

SPEED = 1000.0
RATE = 200.0
DURATION_S = 120.0
SEEDS = range(100, 150)


@pytest.fixture(scope="module")
def loci_path(tmp_path_factory):
    bah = bah_model()
    path = tmp_path_factory.mktemp("loci") / "bah_loci.json"
    write_loci(path, compute_loci(bah, np.linspace(0.0, 1200.0, 49)), bah.units)
    return str(path)


@pytest.mark.slow
@pytest.mark.parametrize("with_loci", [False, True])
@pytest.mark.parametrize("kind", ["point_forces", "turbulence"])
def test_two_sigma_coverage_and_spread_over_20_records(loci_path, kind, with_loci):
    bah = bah_model()
    f_true, z_true = truth(bah, SPEED)
    record = point_force_record if kind == "point_forces" else turbulence_record
    err, sig, f_err, f_sig = [], [], [], []
    for seed in SEEDS:
        x = record(bah, SPEED, RATE, DURATION_S, seed)
        out = identify_main(
            x,
            names(bah),
            RATE,
            None,
            None,
            40,
            None,
            loci_path if with_loci else None,
            SPEED if with_loci else None,
        )
        m = min(out["modes"], key=lambda e: abs(e["frequency_hz"] - f_true))
        # mode 2 and not a neighbour (modes 1 and 3 lie 37 % below and 137 % above); its
        # accuracy is the frequency coverage below (1 % on every record is test_default_path's,
        # for 300 s records: one 120 s turbulence record of these 50, seed 121, has mode 2 at
        # -1.4 %, both halves of it low too)
        assert abs(m["frequency_hz"] / f_true - 1) < 0.05
        err.append(m["damping_ratio"] - z_true)
        sig.append(m["damping_ratio_std"])
        f_err.append(m["frequency_hz"] - f_true)
        f_sig.append(m["frequency_hz_std"])
    err, sig, f_err, f_sig = map(np.array, (err, sig, f_err, f_sig))
    # 50 records: a calibrated sigma covers 95 %; P(< 40 of 50 | 95 %) < 0.1 %
    assert np.mean(np.abs(err) <= 2 * sig) >= 0.80, (err, sig)
    assert np.mean(np.abs(f_err) <= 2 * f_sig) >= 0.80, (f_err, f_sig)
    ratio = np.std(err) / np.mean(sig)
    print(  # the figures docs/identify.md quotes (pytest -s)
        f"{kind} loci={with_loci}: cover zeta {np.mean(np.abs(err) <= 2 * sig):.2f} f "
        f"{np.mean(np.abs(f_err) <= 2 * f_sig):.2f}, spread/sigma {ratio:.2f}, mean dzeta "
        f"{err.mean():+.5f}, mean sigma {sig.mean():.5f}"
    )
    # sd of a 50-record sd ~10 %: a calibrated sigma gives 0.8-1.2; outside [0.7, 1.4] sigma is
    # too large (below) or too small (above)
    assert 0.7 <= ratio <= 1.4, ratio
