"""Matching by shape: the monitor's default MAC threshold on the BAH wing's flutter approach.

Loci from ``compute_loci`` carry each mode's shape at the stored speeds (phase-aligned
interpolation in ``LociFile.at_speed``). The flutter mode 2 changes shape with speed (bending
coalescing with torsion: MAC with its still-air shape 0.49 at 600 ft/s, 0.29 at 1000, 0.27 at
1100), and modes 4 and 5 close in on each other (11.9 and 12.75 Hz at 1100 ft/s, 7 % apart,
within the 15 % frequency window of each other; their predicted shapes have MAC 0.63 there).

Data: the BAH wing simulated at 600, 1000 and 1100 ft/s, 10 accelerometers (every control point),
64 Hz, 5 % noise, Dryden turbulence, 120 s; identified with the demo's band 2.5-16 Hz. With the
default ``match.min_mac`` (0.5), every identified mode 2-5 is matched to its own prediction with
the shape at the test speed, with a MAC far above the threshold (>= 0.9 for mode 2: the shape of
a well-identified mode from 10 sensors is accurate to a few %), while the still-air shape would
leave mode 2 unmatched (MAC < 0.5) above 600 ft/s: the speed-dependent shapes are what make the
threshold meaningful.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flutterwatch.identify.matching import predictions_at
from flutterwatch.identify.shapes import mac
from flutterwatch.identify.ssi import SSICov
from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.locifile import read_loci, write_loci
from flutterwatch.predictor.model import load_model
from flutterwatch.service.config import MatchConfig
from flutterwatch.service.steps.match import Matcher
from flutterwatch.simulator.schedule import Schedule, TestPoint
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import channels, model_system_factory, simulate_schedule
from flutterwatch.simulator.turbulence import Turbulence

ROOT = Path(__file__).resolve().parents[3]
FS_HZ = 64.0
BAND_HZ = (2.5, 16.0)
FT_M = 0.3048

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def bah():
    return load_model(ROOT / "models" / "bah_wing.json")


@pytest.fixture(scope="module")
def loci(bah, tmp_path_factory):
    path = tmp_path_factory.mktemp("loci") / "loci.json"
    write_loci(path, compute_loci(bah, np.linspace(0.0, 1400.0, 57)), bah.units)
    return read_loci(path)


@pytest.fixture(scope="module")
def identified(bah):
    chans = channels(bah.labels)
    names = tuple(c.name for c in chans)
    out = {}
    for k, speed in enumerate((600.0, 1000.0, 1100.0)):
        sched = Schedule((TestPoint(speed, 120.0),), turbulence=Turbulence("dryden", 3.0, 1750.0))
        est = SSICov(FS_HZ, band=BAND_HZ, channels=names)
        for block in simulate_schedule(
            model_system_factory(bah),
            sched,
            chans,
            SensorConfig(fs_hz=FS_HZ, noise_percent_rms=5.0),
            seed=10 + k,
            block_size=4096,
        ):
            est.partial_fit(block.samples)
        out[speed] = (est.estimate().modes, names)
    return out


def test_the_default_threshold_is_meaningful():
    assert MatchConfig().min_mac == 0.5


@pytest.mark.parametrize("speed", [600.0, 1000.0, 1100.0])
def test_every_mode_is_matched_to_its_own_prediction_by_shape(loci, identified, speed):
    modes, names = identified[speed]
    matched, flags = Matcher(loci, MatchConfig()).match(modes, speed * FT_M, names)
    assert flags == ()
    preds = {p.mode: p for p in predictions_at(loci, speed)}
    by_mode = {
        m.estimate.predicted_mode: m.estimate
        for m in matched
        if m.estimate.predicted_mode is not None
    }
    # mode 2 always (the flutter mode); modes 3-5 where the identifier found them
    assert 2 in by_mode and by_mode[2].mac >= 0.9, by_mode.get(2)
    for mode, e in by_mode.items():
        assert e.mac is not None and e.mac >= 0.5
        # the match is the nearest prediction in frequency that also fits by shape: within 5 %
        assert abs(e.frequency_hz / preds[mode].frequency_hz - 1) < 0.05, (mode, e.frequency_hz)
        others = [mac(e.shape, preds[j].shape) for j in preds if j != mode]
        assert e.mac > max(others), (mode, e.mac, others)  # its own shape fits best
    # every identified mode is matched (the identifier finds modes 2 and 4 at every speed here;
    # 3 and 5, with 4-10 % damping, at some), none is left out by the threshold
    assert {2, 4} <= set(by_mode) and len(by_mode) == len(modes)


@pytest.mark.parametrize("speed", [1000.0, 1100.0])
def test_with_still_air_shapes_the_flutter_mode_would_go_unmatched(loci, identified, speed):
    modes, names = identified[speed]
    still = {m: s for m, _, _, s in loci.at_speed(0.0)}

    class StillAirLoci:  # the same loci, but every mode with its 0 ft/s shape
        def __getattr__(self, name):
            return getattr(loci, name)

        def at_speed(self, v):
            return [(m, w, z, still[m]) for m, w, z, _ in loci.at_speed(v)]

    matched, _ = Matcher(StillAirLoci(), MatchConfig()).match(modes, speed * FT_M, names)
    assert 2 not in {m.estimate.predicted_mode for m in matched}


def test_close_modes_4_and_5_are_told_apart_by_shape(loci):
    # an estimate at mode 4's predicted frequency with mode 5's shape is mode 5's (frequency
    # alone would say 4): the shapes decide between modes 7 % apart
    speed = 1100.0
    preds = {p.mode: p for p in predictions_at(loci, speed)}
    names = tuple(f"{c}.acc" for c in loci.control_points)
    from flutterwatch.identify.estimate import ModalEstimate

    def est(f_hz, shape):
        return ModalEstimate(
            frequency_hz=f_hz,
            frequency_hz_std=0.01,
            damping_ratio=0.04,
            damping_ratio_std=0.005,
            shape=np.asarray(shape, complex),
            channels=names,
        )

    swapped = [
        est(preds[4].frequency_hz, preds[5].shape),
        est(preds[5].frequency_hz, preds[4].shape),
    ]
    matched, _ = Matcher(loci, MatchConfig()).match(tuple(swapped), speed * FT_M, names)
    assert [m.estimate.predicted_mode for m in matched] == [5, 4]
    # and with the threshold at 0 (frequency decides when the shapes only weigh), they stay
    # on frequency: mode 4 then 5 - the wrong way round
    zero = Matcher(loci, dataclasses.replace(MatchConfig(), min_mac=0.0))
    matched0, _ = zero.match(tuple(swapped), speed * FT_M, names)
    assert [m.estimate.predicted_mode for m in matched0] == [4, 5]
