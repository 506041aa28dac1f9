"""Replay throughput: a 30-minute, 16-channel, 1 kHz session through ``flutterwatch replay``.

The session is generated synthetically straight to MCAP with :class:`flutterwatch.service.recording.writer.
SessionWriter` (as the monitor would have recorded it: the configuration as metadata, the loci as an
attachment): three modes (4, 7 and 11 Hz, damping falling with airspeed) driven by white noise,
mixed into 16 channels with 5 % sensor noise; 100-sample blocks (0.1 s) and a flight state per
block; eight 120 s test points from 100 to 170 m/s EAS with slow (~0.1 m/s^2) accelerations
between them, which the segmenter's steadiness test also finds as ``autoN`` test points.

Figures (samples/s = accelerometer samples x channels per second of wall clock; x real time =
data time / wall time) for:

* ``full``: the default pipeline (test points + sliding windows of 20 s every 5 s; no
  identification band: the sub-bands follow the loci attached to the session);
* ``test points``: sliding windows off;
* ``ingest``: read, decode, validate and segment only (identification off: no test points are
  formed, sliding windows off), the cost of the replay machinery itself.

usage: python bench/bench_replay.py [--minutes 30] [--channels 16] [--rate 1000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flutterwatch.service import wire
from flutterwatch.service.config import config_from_dict, config_to_dict
from flutterwatch.service.recording.writer import SessionWriter

MODES = ((4.0, 0.05, -0.0002), (7.0, 0.04, -0.0001), (11.0, 0.03, 0.0))  # f [Hz], zeta@100, d/dV
SPEEDS = tuple(100.0 + 10.0 * k for k in range(8))
DWELL_S = 120.0


def truth(v: float) -> list[tuple[float, float]]:
    return [(f * (1 - 0.0005 * (v - 100)), z + dz * (v - 100)) for f, z, dz in MODES]


def plan(total_s: float) -> list[tuple[float, float, float, str]]:
    """(duration, EAS start, EAS end, label) segments filling ``total_s``."""
    dwell = min(DWELL_S, total_s / (2 * len(SPEEDS)))
    trans = (total_s - dwell * len(SPEEDS)) / (len(SPEEDS) + 1)
    out = [(trans, SPEEDS[0] - 10, SPEEDS[0], "")]
    for k, v in enumerate(SPEEDS):
        nxt = SPEEDS[k + 1] if k + 1 < len(SPEEDS) else v + 10
        out += [(dwell, v, v, f"TP{k + 1}"), (trans, v, nxt, "")]
    return out


def loci_json(n_ch: int, shapes: np.ndarray) -> bytes:
    speeds = np.arange(0.0, 301.0, 5.0)
    modes = []
    for j in range(len(MODES)):
        fz = np.array([truth(v)[j] for v in speeds])
        modes.append(
            {
                "mode": j + 1,
                "frequency_rad_s": (2 * np.pi * fz[:, 0]).tolist(),
                "damping_ratio": fz[:, 1].tolist(),
                "shape": shapes[j].tolist(),
                "shape_imag": [0.0] * n_ch,
            }
        )
    return json.dumps(
        {
            "format": "flutterwatch-loci",
            "version": 1,
            "model": "bench",
            "units": {"length": "m", "mass": "kg", "time": "s"},
            "speed_m_s": 1.0,
            "density": 1.225,
            "method": "synthetic",
            "speeds": speeds.tolist(),
            "control_points": [f"a{i}" for i in range(n_ch)],
            "modes": modes,
            "flutter": [],
            "divergence": [],
        }
    ).encode()


def generate(
    path: Path, minutes: float, n_ch: int, fs: float, block: int, seed: int = 1
) -> tuple[int, float]:
    """Write the session; return (samples x channels, data seconds)."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    shapes = rng.standard_normal((len(MODES), n_ch))
    names = tuple(f"a{i}" for i in range(n_ch))
    keys = wire.Keys("flutterwatch", "bench")
    cfg = config_from_dict({"plan": {"airspeeds_eas_m_s": [*SPEEDS, SPEEDS[-1] + 10]}})
    meta = {
        "flutterwatch.config": {
            "run_id": "bench",
            "prefix": keys.prefix,
            "aircraft": keys.aircraft,
            "loci_file": "bench-loci.json",
            "pipeline_json": json.dumps(config_to_dict(cfg)),
        }
    }
    run = wire.new_run_id()
    t0 = 1_700_000_000 * 10**9
    k = 0
    n_samples = 0
    with SessionWriter(
        path,
        metadata=meta,
        attachments={"loci.json": ("application/json", loci_json(n_ch, shapes))},
    ) as s:
        for dur, v0, v1, label in plan(minutes * 60.0):
            n = int(dur * fs) // block * block
            x = np.zeros((n, n_ch))
            for (f, z), shape in zip(truth(0.5 * (v0 + v1)), shapes):
                w = 2 * math.pi * f
                r, th = math.exp(-z * w / fs), w * math.sqrt(1 - z * z) / fs
                q = lfilter([1.0], [1.0, -2 * r * math.cos(th), r * r], rng.standard_normal(n))
                x += np.outer(q / q.std(), shape)
            x += 0.05 * x.std() * rng.standard_normal(x.shape)
            x32 = x.astype(np.float32)
            for j in range(n // block):
                t = t0 + round(k * block * 1e9 / fs)
                v = v0 + (v1 - v0) * j / max(n // block - 1, 1)
                log = t + 2_000_000  # received 2 ms after the sample time
                s.write(
                    keys.flight,
                    wire.FlightState(run, k, t, v, v, 1.225, v / 340.3, 0.0, label),
                    log,
                )
                s.write(
                    keys.accel,
                    wire.AccelBlock(
                        run, k, t, fs, names, ("m/s^2",) * n_ch, x32[j * block : (j + 1) * block]
                    ),
                    log + 1,
                )
                k += 1
            n_samples += n * n_ch
    return n_samples, k * block / fs


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "?"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--channels", type=int, default=16)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--block", type=int, default=100)
    ap.add_argument("--keep", help="directory to keep the session file in")
    ap.add_argument("--only", choices=("full", "test points", "ingest"), action="append")
    a = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from flutterwatch.replay.run import ReplayConfig
    from flutterwatch.replay.run import main as replay

    print(f"machine: {os.cpu_count()} CPUs ({cpu_model()}), Python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(a.keep or tmp) / "bench_session.mcap"
        t = time.perf_counter()
        n, data_s = generate(path, a.minutes, a.channels, a.rate, a.block)
        gen = time.perf_counter() - t
        print(
            f"session: {a.minutes:g} min, {a.channels} channels at {a.rate:g} Hz, "
            f"{a.block}-sample blocks: {n / 1e6:.1f} M samples, {data_s:.0f} s of data, "
            f"{path.stat().st_size / 1e6:.0f} MB MCAP (zstd), generated in {gen:.1f} s"
        )
        # the defaults: no identification band (the sub-bands follow the session's loci)
        base = {"plan": {"airspeeds_eas_m_s": [*SPEEDS, SPEEDS[-1] + 10]}}
        variants = {
            "full": base,
            "test points": {**base, "monitor": {"sliding": False}},
            "ingest": {
                **base,
                "monitor": {"sliding": False},
                "segment": {"source": "steady", "min_dwell_s": 1e6},
            },
        }
        for name, cfg in variants.items():
            if a.only and name not in a.only:
                continue
            t = time.perf_counter()
            res = replay(ReplayConfig(str(path), quiet=True, pipeline=config_from_dict(cfg)))
            wall = time.perf_counter() - t
            assert res.samples == n, (res.samples, n)
            print(
                f"replay [{name:>11}]: {wall:7.1f} s wall, {n / wall / 1e6:6.2f} M samples/s, "
                f"{data_s / wall:6.1f} x real time; {res.counts['test_points']} test points, "
                f"{res.counts['estimates']} estimates, {res.counts['alarms_raised']} alarms"
            )


if __name__ == "__main__":
    main()
