"""The test-point schedule of a simulated flight when none is given: from the model alone (no I/O).

A flutter test builds up in airspeed toward the edge of what is cleared, a few test points of
about a minute each in turbulence, and stops short of the predicted instability. Without a
schedule file ``flutterwatch simulate MODEL`` flies the same:

- **top test point**: ``TOP_FRACTION`` of the first flutter or divergence speed that the
  predictor's scan finds (``predictor.speeds``, at the model's reference density); the top of
  the model's flight envelope (its highest EAS as true airspeed at that density) when that is
  lower; without either, the scan's first top (the speed at which the lowest flexible mode's
  reduced frequency is ``speeds.SCAN_K``);
- **test points**: ``POINTS`` evenly spaced from ``FIRST_FRACTION`` of the top to the top, each
  rounded down to a round step (1, 2, 2.5 or 5 x 10^n, about 1 % of the top);
- ``DWELL_S`` at each, ``ACCELERATION_S`` ramps between them;
- **excitation**: Dryden vertical turbulence only (output-only identification, as in flight),
  ``SIGMA_W_M_S`` (light turbulence, MIL-F-8785C) and scale length ``SCALE_LENGTH_M`` (above
  2000 ft), converted to the model's units; no exciter.

The result is a schedule dict in the format of ``schedule.schedule_from_dict`` (docs/simulate.md
"Schedule"), in the model's units, so it can be written out, edited and flown again.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flutterwatch.predictor.speeds import SCAN_K, round_step

#: test points
POINTS = 6
#: the first test point at this fraction of the top one
FIRST_FRACTION = 0.5
#: the top test point at this fraction of the first instability
TOP_FRACTION = 0.95
#: dwell per test point [s]
DWELL_S = 60.0
#: ramp between test points [s]
ACCELERATION_S = 10.0
#: turbulence intensity [m/s]: 3 ft/s, light turbulence (MIL-F-8785C)
SIGMA_W_M_S = 0.9144
#: Dryden scale length [m]: 1750 ft, above 2000 ft (MIL-F-8785C)
SCALE_LENGTH_M = 533.4


def default_schedule(
    instability: float | None,
    kind: str,
    first_scan_top: float,
    speed_m_s: float,
    length_m: float,
    envelope_top: float | None = None,
    unit: str = "",
) -> tuple[dict[str, Any], str]:
    """The schedule dict and one line saying how it was chosen.

    Parameters
    ----------
    instability, kind : the first flutter or divergence speed found (model units) and which,
        or None, ""
    first_scan_top : the scan's first top speed (model units): the top test point without
        instability or envelope
    speed_m_s, length_m : SI values of one model speed and length unit
    envelope_top : the flight envelope's top true airspeed (model units), if any
    unit : the model's speed unit, for the text
    """
    u = f" {unit}" if unit else ""
    for name, v in (
        ("first_scan_top", first_scan_top),
        ("speed_m_s", speed_m_s),
        ("length_m", length_m),
    ):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    if instability is not None and not (math.isfinite(instability) and instability > 0):
        raise ValueError(f"instability must be None or finite and > 0, got {instability!r}")
    if instability is not None:
        top, why = (
            TOP_FRACTION * instability,
            (f"{TOP_FRACTION:g} x the predicted {kind} speed {instability:.4g}{u}"),
        )
    else:
        top, why = (
            first_scan_top,
            (
                f"no flutter or divergence predicted: the speed of reduced frequency {SCAN_K:g} "
                f"for the lowest mode, {first_scan_top:.4g}{u}"
            ),
        )
    if envelope_top is not None and 0 < envelope_top < top:
        top, why = envelope_top, f"the flight envelope's top {envelope_top:.4g}{u} ({why} is above)"
    step = round_step(top / 100)
    speeds = np.floor(top * np.linspace(FIRST_FRACTION, 1.0, POINTS) / step + 1e-9) * step
    speeds = np.unique(speeds[speeds > 0])
    schedule = {
        "acceleration_s": ACCELERATION_S,
        "turbulence": {
            "kind": "dryden",
            "sigma_w": SIGMA_W_M_S / speed_m_s,
            "scale_length": SCALE_LENGTH_M / length_m,
        },
        "points": [
            {"airspeed": float(v), "dwell_s": DWELL_S, "name": f"TP{k + 1}"}
            for k, v in enumerate(speeds)
        ],
    }
    text = (
        f"{len(speeds)} test points {speeds[0]:g} to {speeds[-1]:g}{u}, {DWELL_S:g} s each, "
        f"Dryden turbulence (sigma_w {SIGMA_W_M_S:g} m/s), no exciter; top: {why}"
    )
    return schedule, text
