"""Benchmark of the identifier: accuracy vs record length, throughput, per-update cost.

Run: ``.venv/bin/python bench/bench_identify.py [--quick]`` (prints figures, asserts nothing).

1. Bias and spread of the damping estimate vs record length T for a 3-channel single mode
   (5 Hz, zeta = 0.02), compared with the scaling zeta / sqrt(2 pi zeta f T): the printed c is
   std(zeta_hat) / (zeta / sqrt(2 pi zeta f T)); also the mean reported sigma and the 2-sigma
   coverage.
2. Throughput: 32 channels at 2 kHz, band 1-40 Hz, 0.1 s blocks, an estimate every 10 s.
3. Time per estimate at increasing session length (growing test point and sliding window).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from service.identify.ssi import SSICov, identify
from tests.identify.synthetic import simulate_modal


def cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def accuracy(quick: bool) -> None:
    f, zeta, rate = 5.0, 0.02, 50.0
    shapes = [[1.0], [0.6], [-0.8]]
    n_seeds = 10 if quick else 30
    print(f"\n1. damping vs record length: f={f} Hz, zeta={zeta}, 3 channels, {n_seeds} seeds")
    print("   T [s]  bias(zeta)   std(zeta)  scaling   c=std/scal  mean sigma  cover(2s) f cover")
    for T in (60.0, 120.0, 300.0, 600.0):
        est, sig, cov_f = [], [], []
        for seed in range(n_seeds):
            y, truth = simulate_modal([f], [zeta], shapes, rate, T, seed=seed)
            modes = identify(y, rate, band=(0.5, 12.0)).modes
            hits = [m for m in modes if abs(m.frequency_hz - f) < 0.5]
            if len(hits) != 1:
                continue
            est.append(hits[0].damping_ratio)
            sig.append(hits[0].damping_ratio_std)
            cov_f.append(abs(hits[0].frequency_hz - truth.frequency_hz[0])
                         <= 2 * hits[0].frequency_hz_std)
        e, s = np.array(est), np.array(sig)
        scal = zeta / math.sqrt(2 * math.pi * zeta * f * T)
        cover = np.mean(np.abs(e - zeta) <= 2 * s)
        print(f"  {T:6.0f}  {e.mean() - zeta:+.5f}    {e.std():.5f}    {scal:.5f}   {e.std() / scal:5.2f}"
              f"       {np.nanmean(s):.5f}     {cover:.2f}     {np.mean(cov_f):.2f}"
              f"   ({len(e)}/{n_seeds} found)")


def system32(rate: float, seconds: float):
    x = np.linspace(0.05, 1.0, 32)[:, None]
    fn = [2.5, 6.0, 9.5, 14.0, 21.0, 33.0]
    shapes = np.hstack([np.sin((k + 0.5) * np.pi * x) for k in range(len(fn))])
    y, _ = simulate_modal(fn, [0.02] * len(fn), shapes, rate, seconds, seed=1, burn_in_s=5.0)
    return y


def throughput(quick: bool) -> None:
    rate, seconds = 2000.0, 30.0 if quick else 60.0
    y = system32(rate, seconds)
    blk = int(0.1 * rate)
    print(f"\n2. throughput: 32 channels at {rate:g} Hz, {seconds:g} s, band 1-40 Hz, 0.1 s blocks, "
          "estimate every 10 s")
    for refs in (None, tuple(range(0, 32, 4))):
        est = SSICov(rate, band=(1.0, 40.0), references=refs)
        t_fit = t_est = 0.0
        n_est = 0
        for i in range(0, len(y), blk):
            t0 = time.perf_counter()
            est.partial_fit(y[i : i + blk])
            t_fit += time.perf_counter() - t0
            if (i + blk) % int(10 * rate) == 0 and i + blk >= 20 * rate:
                t0 = time.perf_counter()
                ident = est.estimate()
                t_est += time.perf_counter() - t0
                n_est += 1
        name = "all 32" if refs is None else f"{len(refs)}"
        total = t_fit + t_est
        print(f"   references {name:>6}: partial_fit {t_fit:6.2f} s ({seconds / t_fit:6.0f}x real time),"
              f" {n_est} estimates {t_est / n_est:6.3f} s each; total {seconds / total:5.1f}x real "
              f"time; {len(ident.modes)} modes: "
              + ", ".join(f"{m.frequency_hz:.2f}" for m in ident.modes))


def per_update(quick: bool) -> None:
    rate = 2000.0
    chunk = system32(rate, 20.0)
    minutes = 4 if quick else 10
    print(f"\n3. time per estimate vs session length (32 channels, 2 kHz, 8 references, "
          f"band 1-40 Hz), up to {minutes} min")
    for label, kw in (("growing", {}), ("sliding 60 s", {"window_s": 60.0})):
        est = SSICov(rate, band=(1.0, 40.0), references=tuple(range(0, 32, 4)), **kw)
        row = []
        for k in range(minutes * 3):  # 20 s chunks
            t0 = time.perf_counter()
            est.partial_fit(chunk)
            t_fit = time.perf_counter() - t0
            if (k + 1) % 3 == 0:
                t0 = time.perf_counter()
                ident = est.estimate()
                row.append((20 * (k + 1), time.perf_counter() - t0, t_fit, ident.n_groups))
        print(f"   {label}:")
        print("     session [s]: " + " ".join(f"{s:6d}" for s, *_ in row))
        print("     estimate [s]:" + " ".join(f"{t:6.3f}" for _, t, *_ in row))
        print("     fit 20 s [s]:" + " ".join(f"{t:6.3f}" for *_, t, _ in row))
        print("     sub-blocks:  " + " ".join(f"{g:6d}" for *_, g in row))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    print(f"nproc={os.cpu_count()}  CPU: {cpu()}  numpy {np.__version__}")
    accuracy(args.quick)
    throughput(args.quick)
    per_update(args.quick)


if __name__ == "__main__":
    main()
