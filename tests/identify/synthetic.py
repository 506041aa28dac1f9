"""Synthetic output-only data with known modal truth, for the identification tests and benchmark.

Each mode is a second-order system ``q'' + 2 zeta w q' + w^2 q = u`` driven by its own seeded
Gaussian white (piecewise-constant) force and discretised *exactly* with a zero-order hold
(``scipy.signal.cont2discrete``), so the discrete poles are exactly ``exp(lambda dt)`` with
``lambda = -zeta w +/- i w sqrt(1 - zeta^2)``. The outputs are ``y = Phi q`` (or accelerations),
each modal coordinate scaled to unit standard deviation, plus Gaussian sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class Truth:
    frequency_hz: np.ndarray  # damped frequency [Hz]
    damping_ratio: np.ndarray
    shapes: np.ndarray  # (p, m)


def simulate_modal(
    natural_frequency_hz,
    damping_ratio,
    shapes,
    rate_hz: float,
    duration_s: float,
    seed: int,
    noise: float = 0.05,
    output: str = "displacement",
    burn_in_s: float | None = None,
):
    """Record of shape (n_samples, p) and its Truth.

    noise : sensor-noise standard deviation as a fraction of each channel's signal std
    """
    fn = np.atleast_1d(np.asarray(natural_frequency_hz, float))
    z = np.atleast_1d(np.asarray(damping_ratio, float))
    phi = np.asarray(shapes, float).reshape(-1, len(fn))
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    if burn_in_s is None:
        burn_in_s = float(np.max(10.0 / (2 * np.pi * fn * z)))  # ten time constants
    n_burn = round(burn_in_s * rate_hz)
    n = round(duration_s * rate_hz)
    q = np.empty((n, len(fn)))
    for m, (f, zeta) in enumerate(zip(fn, z)):
        w = 2 * np.pi * f
        num = [1.0, 0.0, 0.0] if output == "acceleration" else [1.0]
        numd, dend, _ = signal.cont2discrete((num, [1.0, 2 * zeta * w, w * w]), dt, method="zoh")
        u = rng.standard_normal(n + n_burn)
        qm = signal.lfilter(np.ravel(numd), dend, u)[n_burn:]
        q[:, m] = qm / qm.std()
    y = q @ phi.T
    y = y + noise * y.std(axis=0) * rng.standard_normal(y.shape)
    truth = Truth(fn * np.sqrt(1 - z**2), z, phi)
    return y, truth
