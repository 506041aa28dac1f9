"""BAH-wing records from the project's simulator, for the default-path identification tests.

Two excitations of the BAH wing (models/bah_wing.json, ft/slug/s, sea level), 10 accelerometers
(every control point), additive sensor noise of 5 % of each channel's RMS:

* ``point_force_record``: independent Gaussian white forces at every control point, held over
  each sample (zero-order hold), no turbulence; the aircraft discretised exactly at the output
  rate (``flutterwatch.simulator.simulate.discretise`` / ``propagate``), so the record is exact in distribution
  and contains no anti-aliasing filter at all;
* ``turbulence_record``: Dryden turbulence only (3 ft/s, 1750 ft), through the simulator's whole
  sensor chain (``simulate_schedule``: 4x oversampling, 6th-order anti-alias filter at 0.4 fs).

Truth: the eigenvalues of the simulated aircraft (``schedule_truth``); the flutter mode is the
second oscillatory pole by frequency below 1200 ft/s (mode 1 ~2 Hz, mode 3 ~7.3 Hz).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flutterwatch.predictor.model import Model, load_model
from flutterwatch.simulator.schedule import Schedule, TestPoint
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import (
    channels,
    discretise,
    model_system_factory,
    propagate,
    schedule_truth,
    simulate_schedule,
)
from flutterwatch.simulator.turbulence import Turbulence

ROOT = Path(__file__).resolve().parents[2]
BAH = ROOT / "models" / "bah_wing.json"
NOISE_PERCENT = 5.0
TURBULENCE = Turbulence("dryden", 3.0, 1750.0)


def bah_model() -> Model:
    return load_model(BAH)


def names(model: Model) -> tuple[str, ...]:
    return tuple(c.name for c in channels(model.labels))


def truth(model: Model, speed: float, mode_index: int = 1) -> tuple[float, float]:
    """Damped frequency [Hz] and damping ratio of the ``mode_index``-th oscillatory pole."""
    tp = schedule_truth(model_system_factory(model), Schedule((TestPoint(speed, 10.0),)))[0]
    return (
        float(tp.modal.frequency_rad_s[mode_index]) / (2 * math.pi),
        float(tp.modal.damping_ratio[mode_index]),
    )


def point_force_record(
    model: Model, speed: float, fs_hz: float, duration_s: float, seed: int
) -> np.ndarray:
    """Accelerations (n, 10) under white point forces at every control point, 5 % noise."""
    system = model_system_factory(model)(speed, None)
    disc = discretise(system, 1.0 / fs_hz, channels(model.labels))
    rng = np.random.default_rng([seed, 11])
    n = round(duration_s * fs_hz)
    forces = rng.standard_normal((n + 2000, len(system.labels)))
    y, _ = propagate(disc, np.zeros(disc.n_states), forces, None, n + 2000)
    y = y[2000:]  # drop the start-up transient (the slowest mode decays in well under 10 s)
    rms = np.sqrt(np.mean(y**2, axis=0))
    return y + rng.standard_normal(y.shape) * (NOISE_PERCENT / 100 * rms)


def turbulence_record(
    model: Model, speed: float, fs_hz: float, duration_s: float, seed: int
) -> np.ndarray:
    """Accelerations (n, 10) under Dryden turbulence, the simulator's sensor chain, 5 % noise."""
    sched = Schedule((TestPoint(speed, duration_s),), turbulence=TURBULENCE)
    sensors = SensorConfig(fs_hz=fs_hz, noise_percent_rms=NOISE_PERCENT)
    blocks = simulate_schedule(
        model_system_factory(model),
        sched,
        channels(model.labels),
        sensors,
        seed=seed,
        block_size=8192,
    )
    return np.concatenate([b.samples for b in blocks]).astype(float)
