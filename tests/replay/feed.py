"""A synthetic flight test with known truth, for the replay tests.

Three test points at 80, 100 and 120 m/s EAS (sea level: TAS = EAS), 8 s each, with 3 s
accelerations before, between and after them (flight states labelled "" there). Two modes driven
by white noise, 4 channels at 512 Hz in 64-sample blocks, one flight state per block:

* mode 1: f = 15.0 - 0.02 (V - 80) Hz, zeta = 0.04 - 0.0005 (V - 80): 4 %, 3 %, 2 %, heading for
  zero damping at 160 m/s (the threshold and trend alarms have something to find);
* mode 2: 24 Hz, zeta = 3 %, independent of speed.

:func:`write_loci` writes these truths as a loci file (mode shapes = the channel shapes), with
an optional offset on mode 1's predicted damping ("the aircraft is not the model").
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from flutterwatch.service import wire

FS = 512.0
BLOCK = 64
SPEEDS = (80.0, 100.0, 120.0)
DWELL_S, TRANSITION_S = 8.0, 3.0
CHANNELS = ("ch0", "ch1", "ch2", "ch3")
SHAPES = np.array([[1.0, 0.8, 0.3, -0.2], [0.4, -0.6, 1.0, 0.9]])

# the monitor's settings for this feed (also recorded in the session MCAP)
CONFIG = {
    "identify": {"band": [8.0, 40.0], "block_duration_s": 1.0},
    "segment": {"window_length_s": 4.0, "window_hop_s": 2.0},
    "monitor": {"window_alarm_level": "caution", "status_interval_s": 2.0},
    "alarms": {"threshold": {"damping_ratio_min": 0.025}, "flutter_margin": {"enabled": False}},
    "plan": {"airspeeds_eas_m_s": [80.0, 100.0, 120.0, 130.0]},
}


def mode_truth(v_eas_m_s: float) -> list[tuple[float, float]]:
    """(frequency [Hz], damping ratio) of both modes at an EAS [m/s]."""
    return [(15.0 - 0.02 * (v_eas_m_s - 80.0), 0.04 - 0.0005 * (v_eas_m_s - 80.0)), (24.0, 0.03)]


def segments() -> list[tuple[float, float, float, str]]:
    """(duration [s], EAS at start, EAS at end [m/s], label) of the flight."""
    out = [(TRANSITION_S, SPEEDS[0] - 10.0, SPEEDS[0], "")]
    for k, v in enumerate(SPEEDS):
        out.append((DWELL_S, v, v, f"TP{k + 1}"))
        nxt = SPEEDS[k + 1] if k + 1 < len(SPEEDS) else v + 10.0
        out.append((TRANSITION_S, v, nxt, ""))
    return out


def messages(
    seed: int, run_id: str, t0_ns: int = 0
) -> Iterator[tuple[str, wire.AccelBlock | wire.FlightState]]:
    """("flight" | "accel", value) in data order (a flight state at each block's first sample)."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    k = 0
    for dur, v0, v1, label in segments():
        n = round(dur * FS) // BLOCK * BLOCK
        x = np.zeros((n, len(CHANNELS)))
        for (f, z), shape in zip(mode_truth(0.5 * (v0 + v1)), SHAPES):
            w = 2 * np.pi * f
            r, th = math.exp(-z * w / FS), w * math.sqrt(1 - z * z) / FS
            q = lfilter([1.0], [1.0, -2 * r * math.cos(th), r * r], rng.standard_normal(n))
            x += (q / q.std())[:, None] * shape[None, :]
        x += 0.05 * x.std() * rng.standard_normal(x.shape)
        for j in range(n // BLOCK):
            t = t0_ns + round(k * BLOCK * 1e9 / FS)
            v = v0 + (v1 - v0) * j / max(n // BLOCK - 1, 1)
            yield (
                "flight",
                wire.FlightState(
                    run_id, k, t, v, v, wire.SEA_LEVEL_DENSITY_KG_M3, v / 340.294, 0.0, label
                ),
            )
            yield (
                "accel",
                wire.AccelBlock(
                    run_id,
                    k,
                    t,
                    FS,
                    CHANNELS,
                    ("m/s^2",) * 4,
                    x[j * BLOCK : (j + 1) * BLOCK].astype(np.float32),
                ),
            )
            k += 1


def write_loci(path: Path, *, mode1_damping_offset: float = 0.0, model: str = "synthetic") -> Path:
    """The truth as a loci file (speeds in m/s, SI units, reference density sea level)."""
    speeds = np.arange(0.0, 201.0, 5.0)
    modes = []
    for j in range(2):
        fz = np.array([mode_truth(v)[j] for v in speeds])
        z = fz[:, 1] + (mode1_damping_offset if j == 0 else 0.0)
        modes.append(
            {
                "mode": j + 1,
                "frequency_rad_s": (2 * np.pi * fz[:, 0]).tolist(),
                "damping_ratio": z.tolist(),
                "shape": SHAPES[j].tolist(),
                "shape_imag": [0.0] * 4,
            }
        )
    data = {
        "format": "flutterwatch-loci",
        "version": 1,
        "model": model,
        "units": {"length": "m", "mass": "kg", "time": "s"},
        "speed_m_s": 1.0,
        "density": wire.SEA_LEVEL_DENSITY_KG_M3,
        "method": "synthetic",
        "speeds": speeds.tolist(),
        "control_points": list(CHANNELS),
        "modes": modes,
        "flutter": [{"mode": 1, "speed": 160.0, "frequency_rad_s": 2 * np.pi * 13.4}],
        "divergence": [],
    }
    path.write_text(json.dumps(data))
    return path
