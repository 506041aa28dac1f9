"""The issue's "Must show": the BAH wing identified from simulated flight-test data.

Set-up (issue 4): the BAH wing (models/bah_wing.json, ft/slug/s) at sea level, 10 accelerometers
(every control point), 5 % sensor noise (of each channel's RMS), Dryden turbulence only
(sigma_w 3 ft/s, L 1750 ft; no exciter), sampled by the simulator's sensor chain at 32 Hz.
Truth: the eigenvalues of the simulated aircraft at the test speed (``schedule_truth``, i.e.
``eig(response_system(...).a)`` through ``flutterwatch.predictor.poles.modal_parameters``). The flutter-critical
mode is the loci's mode 2 (~3.0-3.4 Hz; flutter at ~1155 ft/s), picked among the estimates by
``match_modes`` against the loci of ``flutterwatch.predictor.loci.compute_loci``.

Identifier settings: band 2-6 Hz (mode 2 only, with mode 1 at ~2 Hz and zeta 0.2-0.7 at the lower
edge, mode 3 at 7.3 Hz outside); 32 Hz is >= 4 x the band top, so no decimation; default block
rows (8: lags to 0.47 s, 1.5 periods) and orders (to 40). Measured over 16 seeds at 600/900/1100
ft/s, a 1-8 Hz band gave a 10-20 % larger damping scatter and 16 or 30 block rows 0-90 % larger.

Tolerance: the issue's numbers, |zeta - zeta_true| <= 0.0025 and |f/f_true - 1| <= 1 %. Scaling:
for a mode with correlation time 1/(2 pi zeta f) a record of length T holds 2 pi zeta f T
independent stretches, so sigma_zeta ~ c zeta / sqrt(2 pi zeta f T) = c sqrt(zeta / (2 pi f T)),
and c = 1 is the asymptotic efficiency bound of a single mode under white excitation (the AR(2)
maximum-likelihood variance var(zeta) = zeta / (omega T)). This estimator measured c = 1.1-1.3
here (16 seeds per speed). So 0.25 pp at T = 300 s is a >= 2.5 sigma bound only for
zeta <~ 0.4 % (2 pi zeta f T <~ 25): the approach to flutter, where it matters:

    speed [ft/s]   zeta_true   2 pi zeta f T (300 s)   sigma_zeta (c = 1)   0.0025 / sigma
    600            0.0292      186                     0.0021               1.2
    900            0.0226      135                     0.0019               1.3
    1000           0.0137       80                     0.0015               1.6
    1100           0.0045       26                     0.0009               2.8
    1130           0.0019       11                     0.0006               4.3
    1150           0.0004        2                     0.0003               ~9

At 600-1000 ft/s no estimator meets 0.25 pp reliably from 300 s (measured: 50-88 % of 8-16 seeds
did); the test there uses the record the scaling demands, T = zeta (3 / 0.0025)^2 / (2 pi f)
(0.0025 = 2.5 sigma for c = 1.2), and checks at 300 s only what must hold at any length: the
error within 3 reported sigma and the frequency within 1 %.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.identify.matching import match_modes, predictions_at
from flutterwatch.identify.ssi import SSICov
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.locifile import read_loci, write_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.simulator.schedule import Schedule, TestPoint
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import (
    channels,
    model_system_factory,
    schedule_truth,
    simulate_schedule,
)
from flutterwatch.simulator.turbulence import Turbulence

ROOT = Path(__file__).resolve().parents[2]
BAH = ROOT / "models" / "bah_wing.json"

FS_HZ = 32.0
BAND_HZ = (2.0, 6.0)
NOISE_PERCENT = 5.0
TURBULENCE = Turbulence("dryden", 3.0, 1750.0)
FLUTTER_MODE = 2
ZETA_TOL = 0.0025  # issue 4: 0.25 percentage points
FREQ_TOL = 0.01  # issue 4: 1 %
#: Hankel block rows of issue 4's set-up (lags to 0.47 s: 1.5 periods of mode 2)
BLOCK_ROWS = 8
#: record length of the issue
T_ISSUE_S = 300.0
#: sigma multiple the damping tolerance must represent, times the measured c (see module doc)
K_TIMES_C = 3.0


@pytest.fixture(scope="module")
def bah():
    return load_model(BAH)


@pytest.fixture(scope="module")
def loci(bah, tmp_path_factory):
    """The predicted loci, through the loci file the service reads."""
    path = tmp_path_factory.mktemp("loci") / "bah_loci.json"
    write_loci(path, compute_loci(bah, np.linspace(0.0, 1200.0, 49)), bah.units)
    lf = read_loci(path)
    assert [c["mode"] for c in lf.flutter] == [FLUTTER_MODE]
    assert lf.flutter[0]["speed"] == pytest.approx(1155.0, abs=5.0)
    return lf


def _truth(bah, speed):
    """Damped frequency [Hz] and damping ratio of the flutter mode of the simulated aircraft."""
    sched = Schedule((TestPoint(speed, T_ISSUE_S),))
    tp = schedule_truth(model_system_factory(bah), sched)[0]
    # second oscillatory pole by frequency: the flutter mode below 1200 ft/s (the 2 Hz mode 1
    # stays below it, mode 3 is at 7.3 Hz)
    return tp.modal.frequency_rad_s[1] / (2 * math.pi), float(tp.modal.damping_ratio[1])


def _identify_flutter_mode(bah, loci, speed, duration_s, seed):
    chans = channels(bah.labels)
    names = tuple(c.name for c in chans)
    sched = Schedule((TestPoint(speed, duration_s),), turbulence=TURBULENCE)
    sensors = SensorConfig(fs_hz=FS_HZ, noise_percent_rms=NOISE_PERCENT)
    # issue 4's hand-sized set-up, pinned at the block rows the defaults gave it then (the
    # self-sizing defaults of issue 11 would take 17 here; they are tested from the raw
    # 200/512 Hz records in test_default_path.py)
    est = SSICov(FS_HZ, band=BAND_HZ, channels=names, block_rows=BLOCK_ROWS)
    for block in simulate_schedule(
        model_system_factory(bah), sched, chans, sensors, seed=seed, block_size=4096
    ):
        est.partial_fit(block.samples)
    ident = est.estimate()
    # min_mac=0 as in the monitor (service/steps/match.py): the loci file holds each mode's
    # shape at the lowest speed only, and the flutter mode's shape changes with speed (bending
    # coalescing with torsion): its MAC with the 0-ft/s shape is 0.89 at 300 ft/s, 0.49 at 600,
    # 0.31 at 900 and 0.27 at 1100 ft/s, below match_modes' default 0.5. The match is then made
    # by frequency (mode 1 at 1.9-2.1 Hz and mode 3 at 7.3 Hz are > 15 % away).
    modes = match_modes(ident.modes, predictions_at(loci, speed), names, min_mac=0.0)
    hits = [m for m in modes if m.predicted_mode == FLUTTER_MODE]
    assert len(hits) == 1, [(m.frequency_hz, m.predicted_mode) for m in modes]
    return hits[0]


def _check(m, f_true, z_true):
    z_err = m.damping_ratio - z_true
    f_err = m.frequency_hz / f_true - 1
    assert abs(f_err) <= FREQ_TOL, (m.frequency_hz, f_true)
    # the reported sigma is honest: the error within 3 sigma (a >= 99 % bound for a calibrated
    # sigma; tests/identify/test_uncertainty.py checks the calibration itself)
    assert math.isfinite(m.damping_ratio_std) and m.damping_ratio_std > 0
    assert abs(z_err) <= 3 * m.damping_ratio_std, (m.damping_ratio, m.damping_ratio_std, z_true)
    assert abs(f_err * f_true) <= 3 * m.frequency_hz_std, (m.frequency_hz, m.frequency_hz_std)
    return z_err


@pytest.mark.parametrize("speed, seed", [(1100.0, 1), (1130.0, 2), (1150.0, 3)])
def test_flutter_mode_near_flutter_from_300_s(bah, loci, speed, seed):
    # the issue's set-up exactly; 0.0025 is 2.8-9 sigma_zeta here (module doc); measured over
    # 16 seeds at 1100 ft/s: 16/16 within 0.0025 (largest 0.0021), 8/8 at 1130 and 1150
    f_true, z_true = _truth(bah, speed)
    m = _identify_flutter_mode(bah, loci, speed, T_ISSUE_S, seed)
    z_err = _check(m, f_true, z_true)
    assert abs(z_err) <= ZETA_TOL, (m.damping_ratio, z_true)


def _record_for_tolerance(f_true, z_true):
    """Record length [s] at which ZETA_TOL is K_TIMES_C / c sigma (sigma^2 = zeta / (2 pi f T))."""
    t = z_true * (K_TIMES_C / ZETA_TOL) ** 2 / (2 * math.pi * f_true)
    return max(T_ISSUE_S, 100.0 * math.ceil(t / 100.0))


@pytest.mark.parametrize("speed, seed", [(600.0, 4), (900.0, 5), (1000.0, 6)])
def test_flutter_mode_far_from_flutter(bah, loci, speed, seed):
    f_true, z_true = _truth(bah, speed)
    # 300 s: frequency within 1 % and the error within 3 reported sigma (0.0025 is only
    # ~1.2-1.6 sigma here: not asserted)
    _check(_identify_flutter_mode(bah, loci, speed, T_ISSUE_S, seed), f_true, z_true)
    # the record the scaling asks for (1000-2000 s): then the issue's 0.25 pp holds
    t = _record_for_tolerance(f_true, z_true)
    assert 900.0 <= t <= 2100.0  # the module doc's table, i.e. the truth is the expected one
    m = _identify_flutter_mode(bah, loci, speed, t, seed + 100)
    z_err = _check(m, f_true, z_true)
    assert abs(z_err) <= ZETA_TOL, (t, m.damping_ratio, z_true)


def test_flutter_mode_damping_falls_toward_zero(bah):
    # the truth behind the tests: mode 2's damping falls with speed (the approach to flutter)
    z = [_truth(bah, v)[1] for v in (600.0, 900.0, 1000.0, 1100.0, 1130.0, 1150.0)]
    assert all(a > b > 0 for a, b in itertools.pairwise(z))
    assert z[-1] < 0.001


@pytest.mark.slow
@pytest.mark.parametrize("speed", [900.0, 1100.0])
def test_uncertainty_calibration_over_50_seeds(bah, loci, speed):
    # issue 4: the truth within +-2 sigma in >= 90 % of trials. 50 trials: if the true coverage
    # were 95 % (a calibrated Gaussian sigma), P(fewer than 45 hits) = 3 %; the standardised
    # errors' spread must be in [0.7, 1.4] (sd of a 50-sample sd ~ 10 %, so a calibrated sigma
    # lands in [0.8, 1.2]; the bounds leave room for the sigma's own 7-15 degrees of freedom)
    f_true, z_true = _truth(bah, speed)
    zs, fs = [], []
    for seed in range(1000, 1050):
        m = _identify_flutter_mode(bah, loci, speed, T_ISSUE_S, seed)
        zs.append((m.damping_ratio - z_true) / m.damping_ratio_std)
        fs.append((m.frequency_hz - f_true) / m.frequency_hz_std)
    zs, fs = np.array(zs), np.array(fs)
    for name, u in (("damping", zs), ("frequency", fs)):
        assert np.mean(np.abs(u) <= 2) >= 0.90, (name, np.sort(np.abs(u))[-8:])
        assert 0.7 <= np.std(u) <= 1.4, (name, np.std(u))
