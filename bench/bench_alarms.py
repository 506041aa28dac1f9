"""Segmenter and alarm figures: flight states per second, and one alarm evaluation per test point.

usage: python bench/bench_alarms.py [--states 200000] [--modes 6] [--points 8]
Prints figures; never run by pytest.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flutterwatch.service.config import AlarmConfig
from flutterwatch.service.steps.alarms import AlarmMonitor, Condition, PredictedLocus
from flutterwatch.service.steps.segment import Segmenter, dynamic_pressure_pa


@dataclass(frozen=True, slots=True)
class FS:
    run_id: str
    seq: int
    time_ns: int
    airspeed_true_m_s: float
    airspeed_eas_m_s: float
    density_kg_m3: float
    mach: float
    altitude_m: float
    test_point_id: str = ""


@dataclass(frozen=True, slots=True)
class Est:
    frequency_hz: float
    frequency_hz_std: float
    damping_ratio: float
    damping_ratio_std: float
    predicted_mode: int | None
    mac: float | None = 0.95
    quality: tuple[str, ...] = ()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, default=200_000)
    ap.add_argument("--modes", type=int, default=6)
    ap.add_argument("--points", type=int, default=8)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    rate = 50.0
    t = np.arange(a.states) / rate
    eas = 100.0 + 10.0 * (np.floor(t / 40.0) % 10) + 0.5 * rng.standard_normal(t.size)  # 40 s steps
    states = [
        FS("r", i, int(ti * 1e9), e * 1.1, e, 1.0, 0.3, 3000.0)
        for i, (ti, e) in enumerate(zip(t, eas))
    ]
    seg = Segmenter()
    t0 = time.perf_counter()
    n_ev = sum(len(seg.update(s)) for s in states)
    dt = time.perf_counter() - t0
    print(
        f"segmenter: {a.states / dt:,.0f} flight states/s at {rate:g} Hz data "
        f"({dt / a.states * 1e6:.1f} us each; {n_ev} events)"
    )

    v_loc = np.linspace(50.0, 300.0, 251)
    loci = {
        m: PredictedLocus.from_arrays(
            m,
            v_loc,
            np.full(v_loc.size, 2 * math.pi * (3 + 2 * m)),
            0.04 * (1 - (v_loc / 320.0) ** 2),
        )
        for m in range(1, a.modes + 1)
    }
    mon = AlarmMonitor(AlarmConfig(), loci)
    times = []
    for k in range(a.points + 20):
        v = 100.0 + 5.0 * k
        est = [
            Est(
                3 + 2 * m + 0.01 * k,
                0.01,
                0.04 * (1 - (v / 320.0) ** 2) + 0.001 * rng.standard_normal(),
                0.001,
                m,
            )
            for m in range(1, a.modes + 1)
        ]
        t0 = time.perf_counter()
        mon.add_test_point(Condition(v, dynamic_pressure_pa(v), k), est, v + 5.0)
        times.append(time.perf_counter() - t0)
    steady = np.array(times[a.points :]) * 1e3
    print(
        f"alarm evaluation: {a.modes} modes, history {a.points} test points: "
        f"median {np.median(steady):.2f} ms, max {steady.max():.2f} ms per test point"
    )


if __name__ == "__main__":
    main()
