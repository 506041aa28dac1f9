"""The airspeed range of a prediction when none is given: from the model alone (no I/O).

A flutter engineer picks the range so that it covers the flight envelope and runs past the first
instability, with a step fine enough to read the damping trend. Without a range the same is done
in two steps:

1. **scan**: the transient loci at ``SCAN_POINTS`` speeds up to ``V = omega_1 b / SCAN_K`` (the
   speed at which the lowest flexible vibration frequency ``omega_1`` reaches the reduced
   frequency ``k = omega b / V = SCAN_K``; wing flutter typically sits at k 0.05-1, the BAH wing's
   at 0.09), extended ``EXTEND`` times while no flutter and no divergence is found, down to
   ``k = FAR_K`` (a speed 10 times the first scan's top);
2. **range**: from one step to ``PAST`` times the first instability found (or the scan's top if
   none), at least ``ENVELOPE_MARGIN`` times the flight envelope's top speed when the model has
   one, in ``POINTS`` to ``2 POINTS`` steps of a round size (1, 2, 2.5 or 5 x 10^n).

The scan's loci are discarded: the range is then predicted as asked (method, densities).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flutterwatch.predictor.errors import ModelError
from flutterwatch.predictor.model import Model
from flutterwatch.predictor.structure import vibration_frequencies

#: reduced frequency at which the first scan stops
SCAN_K = 0.05
#: the scan is extended by this factor while it finds no instability ...
EXTEND = 3.0
#: ... until its top reaches this reduced frequency
FAR_K = 0.005
#: speeds per scan
SCAN_POINTS = 40
#: the range ends this many times past the first instability
PAST = 1.25
#: and at least this many times past the flight envelope's top (true airspeed)
ENVELOPE_MARGIN = 1.2
#: speeds in the range at least (the step is rounded down: fewer than twice as many)
POINTS = 120


@dataclass(frozen=True, slots=True)
class SpeedRange:
    """The chosen speeds and why: ``instability`` is the first flutter or divergence speed the
    scan found (None: none up to ``scanned_to``)."""

    speeds: np.ndarray
    step: float
    instability: float | None
    instability_kind: str
    scanned_to: float
    scale: float = 1.0
    envelope_top: float | None = None  # set when the flight envelope set the top

    def describe(self, unit: str) -> str:
        top = self.speeds[-1]
        why = (
            f"{PAST:g} x the first {self.instability_kind} found by a scan, "
            f"{self.instability:.4g} {unit}"
            if self.instability is not None
            else f"no flutter or divergence found up to {self.scanned_to:.4g} {unit}"
        )
        if self.scale != 1.0:
            why += f", x {self.scale:.3g} for the lowest density"
        if self.envelope_top is not None:
            why += f"; at least {ENVELOPE_MARGIN:g} x the envelope's {self.envelope_top:.4g} {unit}"
        return (
            f"speeds {self.speeds[0]:g}:{top:g}:{self.step:g} {unit} "
            f"({self.speeds.size} speeds; {why})"
        )


def round_step(step: float) -> float:
    """The largest round number (1, 2, 2.5 or 5 x 10^n) not above ``step`` (so a range of
    ``end / step`` speeds gets between that many and twice as many)."""
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be finite and > 0, got {step!r}")
    e = 10.0 ** math.floor(math.log10(step))
    if 10.0 * e <= step * (1 + 1e-12):  # log10 rounded down a power of ten
        e *= 10.0
    return max(m * e for m in (1.0, 2.0, 2.5, 5.0) if m * e <= step * (1 + 1e-12))


def first_instability(loci) -> tuple[float | None, str]:
    """The lowest flutter or divergence speed of a ``Loci`` (None, "" if there is none)."""
    events = [(c.speed, "flutter") for c in loci.flutter]
    events += [(d.speed, "divergence") for d in loci.divergence]
    if not events:
        return None, ""
    return min(events)


def first_scan_top(model: Model) -> float:
    """The first scan's top speed ``omega_1 b / SCAN_K`` (model units): the lowest flexible
    vibration frequency at reduced frequency ``SCAN_K``. ModelError when the model has no
    flexible frequency or no reference semichord."""
    w = vibration_frequencies(model)
    w = w[w > 1e-6 * max(float(w.max(initial=0.0)), 1e-300)]
    b = model.reference.semichord
    if not w.size or not (b > 0):
        raise ModelError(
            "no speed range can be derived: the model has no flexible vibration frequency "
            "or no reference semichord"
        )
    return float(w[0] * b / SCAN_K)


def default_speeds(
    model: Model,
    scan: Callable[[np.ndarray], object],
    envelope_top: float | None = None,
    scale: float = 1.0,
) -> SpeedRange:
    """The speed range for ``model`` (module doc).

    Parameters
    ----------
    scan : speeds -> ``Loci`` (the transient loci at the prediction's density)
    envelope_top : the flight envelope's top true airspeed (model units), if any
    scale : factor on the final top (e.g. ``sqrt(rho_ref / rho_min)`` for a flutter boundary
        down to density ``rho_min``: the same equivalent airspeed is that much faster there)
    """
    top = first_scan_top(model)
    far = top * SCAN_K / FAR_K
    while True:
        speeds = np.linspace(top / SCAN_POINTS, top, SCAN_POINTS)
        speed, kind = first_instability(scan(speeds))
        if speed is not None or top >= far * (1 - 1e-9):
            break
        top = min(top * EXTEND, far)
    end = (PAST * speed if speed is not None else top) * scale
    if envelope_top is not None and ENVELOPE_MARGIN * envelope_top > end:
        end = ENVELOPE_MARGIN * envelope_top
    else:
        envelope_top = None
    step = round_step(end / POINTS)
    n = int(math.ceil(end / step - 1e-9))
    return SpeedRange(step * np.arange(1, n + 1), step, speed, kind, top, scale, envelope_top)
