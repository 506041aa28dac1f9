"""The multi-band estimate's hand-over of a mode its own sub-band rejects (``MultiBandSSI``).

Sub-bands stand in for ``SSICov`` with given nominal modes and a given rejection, so the rule is
checked exactly: a mode in sub-band A's core that A then rejects as too uncertain must be taken
from the neighbouring sub-band B that found it too. The case is the BAH wing's mode 5 at high
speed (12.8 Hz, zeta 11 %) with the lighter mode 4 (11.9 Hz, zeta 3.7 %) inside its half-power
band: the hand-over test used the rejected mode's own damping as its tolerance, took mode 4 for
it and asked no other sub-band (measured on a simulated 90 s test point at 1060 ft/s: mode 5
lost as ``rejected_uncertain`` although the next sub-band had it at 12.9 Hz).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from flutterwatch.identify.bands import SubBand
from flutterwatch.identify.estimate import ModalEstimate
from flutterwatch.identify.multiband import MultiBandSSI
from flutterwatch.identify.result import Identification
from flutterwatch.identify.stabilisation import StabilisationDiagram

SHAPES = {  # orthogonal shapes: no two of these modes are duplicates by MAC
    "mode4": np.array([1.0, 0.0, 0.0, 0.0], dtype=complex),
    "mode5": np.array([0.0, 1.0, 0.0, 0.0], dtype=complex),
    "mode6": np.array([0.0, 0.0, 1.0, 0.0], dtype=complex),
}


class FakeBand:
    """An ``SSICov`` stand-in: ``nominal()`` gives ``modes``; ``finish`` keeps the wanted ones
    except those in ``reject`` (too uncertain in this sub-band)."""

    def __init__(self, modes, reject=()):
        self.modes, self.reject = modes, set(reject)
        self.rate_out_hz_, self.block_rows_, self.lag_span_s_ = 100.0, 10, 1.0
        self.finished_with: list[tuple[float, ...]] = []

    def nominal(self):
        return SimpleNamespace(
            modes=tuple(SimpleNamespace(frequency_hz=f, damping_ratio=z) for f, z, _ in self.modes)
        )

    def finish(self, nom, wanted=None):
        kept = [
            ModalEstimate(f, 0.005 * f, z, 0.1 * z, SHAPES[name], ("a", "b", "c", "d"))
            for f, z, name in self.modes
            if (wanted is None or wanted(f)) and f not in self.reject
        ]
        self.finished_with.append(tuple(m.frequency_hz for m in kept))
        rejected = len([f for f, _, _ in self.modes if f in self.reject])
        return Identification(
            modes=tuple(kept),
            diagram=StabilisationDiagram((), (0.0, 50.0)),
            rate_hz=self.rate_out_hz_,
            n_samples=1000,
            duration_s=10.0,
            n_groups=10,
            quality=(f"rejected_uncertain:{rejected}",) if rejected else (),
        )


def estimate(bands, fakes):
    est = MultiBandSSI.__new__(MultiBandSSI)
    est.bands, est.estimators_ = tuple(bands), tuple(fakes)
    return est._estimate()


def test_a_mode_its_sub_band_rejects_is_taken_from_the_next_one():
    a = SubBand(5.9, 25.9, 9.33, 16.5)
    b = SubBand(10.5, 47.9, 16.5, 27.4)
    fa = FakeBand([(11.90, 0.037, "mode4"), (12.81, 0.118, "mode5")], reject=[12.81])
    fb = FakeBand([(11.89, 0.036, "mode4"), (12.90, 0.111, "mode5"), (21.08, 0.032, "mode6")])
    ident = estimate([a, b], [fa, fb])
    got = [(round(m.frequency_hz, 2), round(m.damping_ratio, 3)) for m in ident.modes]
    # mode 4 from its own sub-band A, mode 5 from B (A rejected it), mode 6 from B's core
    assert got == [(11.9, 0.037), (12.9, 0.111), (21.08, 0.032)]
    # B first skipped mode 5 (A owned it), then finished again with it
    assert fb.finished_with == [(21.08,), (12.90, 21.08)]


def test_a_mode_its_sub_band_keeps_is_not_taken_twice():
    a = SubBand(5.9, 25.9, 9.33, 16.5)
    b = SubBand(10.5, 47.9, 16.5, 27.4)
    fa = FakeBand([(11.90, 0.037, "mode4"), (12.81, 0.118, "mode5")])
    fb = FakeBand([(11.89, 0.036, "mode4"), (12.90, 0.111, "mode5"), (21.08, 0.032, "mode6")])
    ident = estimate([a, b], [fa, fb])
    assert [round(m.frequency_hz, 2) for m in ident.modes] == [11.9, 12.81, 21.08]
    assert fb.finished_with == [(21.08,)]  # no second finish: nothing was lost
