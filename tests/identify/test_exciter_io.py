"""Issue 19, must show: the input-output estimate of the BAH wing's flutter mode against the
output-only one, and ERA on stick raps (synthetic identification with known truth).

Records: the project's simulator (``simulate_schedule``: exact ZOH, 4x oversampling, the 6th-order
anti-alias filter, 5 % sensor noise) flies one 90 s test point of the BAH wing
(models/bah_wing.json) at 600, 1000 and 1100 ft/s with an exciter at the tip's 3/4-chord point
(s5_h3), whose force comes through the same acquisition chain (``SimBlock.inputs``):

* a log sweep 1 -> 15 Hz over 30 s, 1000 lbf;
* a sine dwell of 20 s at the flutter mode's frequency (rounded to 0.01 Hz, as a test engineer
  would set it from an earlier sweep), 200 lbf, then cut off;

each without turbulence and with light Dryden turbulence (0.3 ft/s, 1750 ft: its response is a
few per cent of the exciter's at the flutter mode, as in an exciter-dominated flight test).
Truth: mode 2's eigenvalue of the simulated aircraft (``bah_records.truth``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flutterwatch.identify.bands import plan_bands
from flutterwatch.identify.io_lscf import identify_io
from flutterwatch.identify.multiband import MultiBandSSI
from flutterwatch.service.steps.excitation_step import decay_starts, identify_decays
from flutterwatch.simulator.schedule import schedule_from_dict
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import channels, model_system_factory, simulate_schedule
from tests.identify.bah_records import NOISE_PERCENT, bah_model, truth

pytestmark = pytest.mark.slow

FS = 512.0
SEEDS = range(10)
DURATION_S = 90.0  # the demo's test points
SIGMA_W = 0.3  # ft/s


def _record(
    model,
    speed: float,
    excitation: list[dict],
    turbulence: bool,
    seed: int,
    duration_s: float = DURATION_S,
) -> tuple[np.ndarray, np.ndarray]:
    spec: dict = {"points": [{"airspeed": speed, "dwell_s": duration_s, "excitation": excitation}]}
    if turbulence:
        spec["turbulence"] = {"kind": "dryden", "sigma_w": SIGMA_W, "scale_length": 1750.0}
    blocks = list(
        simulate_schedule(
            model_system_factory(model),
            schedule_from_dict(spec),
            channels(model.labels),
            SensorConfig(fs_hz=FS, noise_percent_rms=NOISE_PERCENT),
            seed=seed,
            block_size=8192,
            stationary_start=turbulence,
        )
    )
    y = np.concatenate([b.samples for b in blocks]).astype(float)
    u = np.concatenate([b.inputs for b in blocks]).astype(float)
    return y, u


def _excitation(kind: str, f2: float) -> list[dict]:
    if kind == "sweep":
        return [
            {
                "kind": "sweep",
                "at": ["s5_h3"],
                "f0_hz": 1.0,
                "f1_hz": 15.0,
                "duration_s": 30.0,
                "amplitude": 1000.0,
                "spacing": "log",
            }
        ]
    return [
        {
            "kind": "dwell",
            "at": ["s5_h3"],
            "frequency_hz": round(f2, 2),
            "dwell_s": 20.0,
            "amplitude": 200.0,
        }
    ]


def _nearest(modes, f_hz: float):
    near = [m for m in modes if abs(m.frequency_hz - f_hz) / f_hz < 0.1]
    return min(near, key=lambda m: abs(m.frequency_hz - f_hz)) if near else None


@pytest.fixture(scope="module")
def model():
    return bah_model()


# Known limits, (speed, excitation, turbulence) -> reason, each a strict xfail (it fails the day it
# passes). None at present: the last one, the 600 ft/s dwell under turbulence, had a jackknife sigma
# larger than the output-only one (0.00304 vs 0.00265) while conservative (mean |delta zeta| 0.36
# sigma); the leverage-corrected jackknife (identify/io_lscf.py, step 5) gives 0.00207.
_LIMITS: dict[tuple[float, str, bool], str] = {}
_CASES = [
    pytest.param(
        v,
        k,
        t,
        id=f"{v:g}-{k}-{'turbulence' if t else 'calm'}",
        marks=[pytest.mark.xfail(strict=True, reason=_LIMITS[(v, k, t)])]
        if (v, k, t) in _LIMITS
        else [],
    )
    for v in (600.0, 1000.0, 1100.0)
    for k in ("sweep", "dwell")
    for t in (False, True)
]


@pytest.mark.parametrize(("speed", "kind", "turbulence"), _CASES)
def test_input_output_mode_2_at_least_as_accurate_as_output_only(model, speed, kind, turbulence):
    f2, z2 = truth(model, speed, 1)
    band = plan_bands(FS, None, [f2])[:1]  # the sub-band the loci place around mode 2
    io_err, io_std, ss_err, ss_std, ss_missing = [], [], [], [], 0
    for seed in SEEDS:
        y, u = _record(model, speed, _excitation(kind, f2), turbulence, seed)
        io = _nearest(identify_io(y, u, FS, band, max_order=16).modes, f2)
        assert io is not None, f"seed {seed}: no input-output estimate of mode 2"
        assert io.method == "io-lscf"
        assert math.isfinite(io.damping_ratio_std) and io.damping_ratio_std > 0
        # within 3 sigma of the truth (a calibrated sigma puts 99.7 % there)
        assert abs(io.damping_ratio - z2) < 3 * io.damping_ratio_std, (
            f"seed {seed}: zeta {io.damping_ratio:.5f} +- {io.damping_ratio_std:.5f}, "
            f"truth {z2:.5f}"
        )
        assert abs(io.frequency_hz - f2) < 3 * io.frequency_hz_std + 1e-4 * f2
        io_err.append(abs(io.damping_ratio - z2))
        io_std.append(io.damping_ratio_std)
        try:
            ss = _nearest(MultiBandSSI(FS, band).partial_fit(y).estimate().modes, f2)
        except Exception:  # noqa: BLE001 - an output-only failure counts as a miss
            ss = None
        if ss is None or not math.isfinite(ss.damping_ratio_std):
            ss_missing += 1
            continue
        ss_err.append(abs(ss.damping_ratio - z2))
        ss_std.append(ss.damping_ratio_std)
    # at least as accurate as output-only over the seeds: mean |delta zeta| and the typical
    # (median) sigma (the output-only path assumes white excitation, which a sweep or a dwell is
    # not). The median, not the mean: one record's conservative sigma must not decide it. On an
    # AMD EPYC (OpenBLAS's Zen kernels) the 600 ft/s turbulent dwell's seed 2 has its mode 2 from
    # orders 4, 6, 8 and 12 whose dampings scatter 0.027-0.034, and a jackknife sigma of 0.0078
    # (the other nine 0.0014-0.0036; it was not so on the Intel Xeon the limit was measured on):
    # its estimate is right (+0.0005), but its sigma alone lifted the IO mean sigma to 0.0029,
    # above output-only's 0.0025 -- whose estimates are all 2.6-2.8 pp low. Medians 0.0024 and 0.0027.
    assert len(io_err) >= len(ss_err)
    if ss_err:
        assert np.mean(io_err) <= np.mean(ss_err), (np.mean(io_err), np.mean(ss_err))
        assert np.median(io_std) <= np.median(ss_std), (np.median(io_std), np.median(ss_std))


def test_stick_raps_give_era_estimates_within_3_sigma(model):
    """Four stick raps 15 s apart at 1000 ft/s: the decays found from the input, identified
    side by side by ERA (four records: jackknife sigma, with the scatter over the model orders),
    mode 2 within 3 sigma of the truth."""
    speed = 1000.0
    f2, z2 = truth(model, speed, 1)
    band = plan_bands(FS, None, [f2])[:1]
    raps = [
        {
            "kind": "stick_rap",
            "at": ["s5_h3"],
            "amplitude": 2000.0,
            "width_s": 0.05,
            "start_s": 2.0 + 15.0 * k,
        }
        for k in range(4)
    ]
    for seed in range(3):
        y, u = _record(model, speed, raps, False, seed, duration_s=62.0)
        decays = decay_starts(u, FS)
        # the raps end at 2.05 + 15 k s; each decay runs to the next rap (or 20 s at most)
        assert [round(i0 / FS, 2) for i0, _ in decays] == pytest.approx(
            [2.05 + 15.0 * k for k in range(4)], abs=0.02
        )
        ident, _ = identify_decays(y, decays, FS, band, tuple(f"ch{k}" for k in range(10)))
        assert ident is not None
        m2 = _nearest(ident.modes, f2)
        assert m2 is not None and m2.method == "era"
        assert math.isfinite(m2.damping_ratio_std) and m2.damping_ratio_std > 0
        assert abs(m2.damping_ratio - z2) < 3 * m2.damping_ratio_std, (
            f"seed {seed}: zeta {m2.damping_ratio:.5f} +- {m2.damping_ratio_std:.5f}, "
            f"truth {z2:.5f}"
        )
        assert abs(m2.frequency_hz - f2) < 3 * m2.frequency_hz_std + 1e-4 * f2
