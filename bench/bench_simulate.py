"""Simulated flight test throughput: output frames (and channel samples) per second.

usage: python bench/bench_simulate.py [--seconds 300] [--rate 512] [--repeat 3]

Two systems, 10 acceleration channels at --rate Hz, default sensor chain (oversample 4,
6th-order Butterworth anti-alias, 2 % noise), Dryden turbulence, a 4-point schedule with a sweep,
a dwell, a stick-rap and burst random, 5 s accelerations between points:

- the BAH wing (/work/shared/data/bah_wing.json): 30 aeroelastic states + 2 gust states;
- a synthetic 40-mode aeroelastic model (modal structure on 20 rigid strips, 40 control points):
  80 structural + 40 lag + 2 gust states.

Prints figures (best of --repeat runs: the machine is shared); never run by pytest.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flutterwatch.predictor.model import load_model, parse_model
from flutterwatch.simulator.schedule import schedule_from_dict
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import channels, model_system_factory, simulate_schedule

BAH = Path(__file__).resolve().parents[1] / "models" / "bah_wing.json"


def synthetic_40_mode_model():
    """A modal model: 40 modes 1.5..60 Hz, zeta 1 %, random orthogonal shapes at 40 points."""
    rng = np.random.default_rng(40)
    n_strips = 20
    n = 2 * n_strips
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    strips = [
        {"semichord": 4.0 - 0.1 * j, "width": 2.0, "y": 2.0 * j + 1.0} for j in range(n_strips)
    ]
    raw = {
        "name": "synthetic 40-mode wing",
        "units": {"length": "ft", "mass": "slug", "force": "lbf", "time": "s"},
        "structure": {
            "kind": "modal",
            "frequencies_rad_s": list(2 * np.pi * np.geomspace(1.5, 60.0, n)),
            "generalized_mass": [20.0] * n,
            "damping_ratio": [0.01] * n,
            "shapes": q.tolist(),
        },
        "strips": strips,
        "reference": {
            "area": 2.0 * sum(s["semichord"] * s["width"] for s in strips),
            "semichord": 3.0,
            "density": 0.002378,
        },
    }
    return parse_model(raw)


def schedule(labels, v0):
    tip = labels[-1]
    return schedule_from_dict(
        {
            "acceleration_s": 5.0,
            "turbulence": {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0},
            "points": [
                {
                    "airspeed": v0,
                    "dwell_s": 60.0,
                    "excitation": {
                        "kind": "sweep",
                        "at": [tip],
                        "f0_hz": 1,
                        "f1_hz": 30,
                        "duration_s": 40,
                        "amplitude": 200.0,
                        "spacing": "log",
                    },
                },
                {
                    "airspeed": 1.2 * v0,
                    "dwell_s": 60.0,
                    "excitation": {
                        "kind": "dwell",
                        "at": [tip],
                        "frequency_hz": 3.3,
                        "dwell_s": 20,
                        "amplitude": 200.0,
                    },
                },
                {
                    "airspeed": 1.4 * v0,
                    "dwell_s": 60.0,
                    "excitation": {
                        "kind": "stick_rap",
                        "at": [tip],
                        "amplitude": 500.0,
                        "width_s": 0.02,
                    },
                },
                {
                    "airspeed": 1.6 * v0,
                    "dwell_s": 60.0,
                    "excitation": {
                        "kind": "burst_random",
                        "at": [tip],
                        "rms": 100.0,
                        "f_low_hz": 1,
                        "f_high_hz": 40,
                        "period_s": 4.0,
                        "seed": 1,
                    },
                },
            ],
        }
    )


def run(name, model, v0, seconds, rate, repeat):
    factory = model_system_factory(model)
    sch = schedule(model.labels, v0)
    labels = model.labels
    picks = [labels[i] for i in np.linspace(0, len(labels) - 1, 10).round().astype(int)]
    chans = channels(picks)
    sensors = SensorConfig(fs_hz=rate, noise_percent_rms=2.0)
    n_states = factory(v0, None).a.shape[0] + 2
    best = np.inf
    frames = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        frames = 0
        for block in simulate_schedule(factory, sch, chans, sensors, seed=1, block_size=512):
            frames += block.n_samples
            if frames >= seconds * rate:
                break
        best = min(best, time.perf_counter() - t0)
    flight_s = frames / rate
    print(
        f"{name}: {n_states} states, {len(chans)} channels at {rate:g} Hz "
        f"(internal {sensors.internal_fs_hz:g} Hz), {flight_s:.0f} s of flight in {best:.2f} s: "
        f"{frames / best:,.0f} frames/s, {frames * len(chans) / best:,.0f} channel samples/s, "
        f"{flight_s / best:.0f}x real time"
    )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=300.0, help="flight seconds per run")
    p.add_argument("--rate", type=float, default=512.0, help="output sample rate [Hz]")
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(argv)
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    cpu = next(
        (ln.split(":", 1)[1].strip() for ln in text.splitlines() if ln.startswith("model name")),
        platform.processor(),
    )
    print(
        f"nproc {os.cpu_count()}, CPU {cpu}, load average {os.getloadavg()[0]:.2f}, "
        f"numpy {np.__version__}"
    )
    run("BAH wing", load_model(BAH), 400.0, a.seconds, a.rate, a.repeat)
    run("synthetic 40-mode", synthetic_40_mode_model(), 200.0, a.seconds, a.rate, a.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
