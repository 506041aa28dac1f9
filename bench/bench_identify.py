"""Benchmark of the identifier: accuracy vs record length, throughput, per-update cost.

Run: ``.venv/bin/python bench/bench_identify.py [--quick]`` (prints figures, asserts nothing).

1. Bias and spread of the damping estimate vs record length T for a 3-channel single mode
   (5 Hz, zeta = 0.02), compared with the scaling zeta / sqrt(2 pi zeta f T): the printed c is
   std(zeta_hat) / (zeta / sqrt(2 pi zeta f T)); also the mean reported sigma and the 2-sigma
   coverage.
2. Throughput: 32 channels at 2 kHz, band 1-40 Hz, 0.1 s blocks, an estimate every 10 s.
3. Time per estimate at increasing session length (growing test point and sliding window).
4. The default path (issue 11) on the BAH wing: mode 2 at 600/1000/1100 ft/s from 300 s at
   200 Hz under white point forces (tests/identify/bah_records.py), identified as
   ``flutterwatch identify DATA --rate 200`` (no band) and with ``--loci --speed``: mean and
   spread of the frequency and damping errors, mean sigma, over seeds.
5. The sizing rule's lag span: the sub-band holding mode 2, identified with the longest lag
   spanning 0.75 (the former default), 1, 2 (the rule) and 3 periods of the band bottom.
6. Compute time of the default path on one such record (filtering + covariances, estimate;
   the jackknife's changes to first order (default) and re-realised per replicate (the former
   way); estimate without sigma), and the monitor pipeline's throughput (test points + sliding
   windows, loci, no identify configuration) on the demo's simulated BAH session at 512 Hz.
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

from flutterwatch.identify.ssi import SSICov, identify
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
            cov_f.append(
                abs(hits[0].frequency_hz - truth.frequency_hz[0]) <= 2 * hits[0].frequency_hz_std
            )
        e, s = np.array(est), np.array(sig)
        scal = zeta / math.sqrt(2 * math.pi * zeta * f * T)
        cover = np.mean(np.abs(e - zeta) <= 2 * s)
        print(
            f"  {T:6.0f}  {e.mean() - zeta:+.5f}    {e.std():.5f}    {scal:.5f}   {e.std() / scal:5.2f}"
            f"       {np.nanmean(s):.5f}     {cover:.2f}     {np.mean(cov_f):.2f}"
            f"   ({len(e)}/{n_seeds} found)"
        )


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
    print(
        f"\n2. throughput: 32 channels at {rate:g} Hz, {seconds:g} s, band 1-40 Hz, 0.1 s blocks, "
        "estimate every 10 s"
    )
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
        print(
            f"   references {name:>6}: partial_fit {t_fit:6.2f} s ({seconds / t_fit:6.0f}x real time),"
            f" {n_est} estimates {t_est / n_est:6.3f} s each; total {seconds / total:5.1f}x real "
            f"time; {len(ident.modes)} modes: "
            + ", ".join(f"{m.frequency_hz:.2f}" for m in ident.modes)
        )


def per_update(quick: bool) -> None:
    rate = 2000.0
    chunk = system32(rate, 20.0)
    minutes = 4 if quick else 10
    print(
        f"\n3. time per estimate vs session length (32 channels, 2 kHz, 8 references, "
        f"band 1-40 Hz), up to {minutes} min"
    )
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


def _bah_loci(path: str) -> str:
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.locifile import write_loci
    from tests.identify.bah_records import bah_model

    bah = bah_model()
    write_loci(path, compute_loci(bah, np.linspace(0.0, 1200.0, 49)), bah.units)
    return path


def default_path(quick: bool, loci_path: str) -> None:
    from flutterwatch.commands.identify import main as identify_main
    from tests.identify.bah_records import bah_model, names, point_force_record, truth

    bah = bah_model()
    seeds = range(1, 4 if quick else 9)
    print(
        f"\n4. default path, BAH mode 2, white point forces, 300 s at 200 Hz, {len(seeds)} seeds"
        " (errors: mean +- sd; sigma: mean reported)"
    )
    print("   speed  path    df [%]          dzeta [pp]       sigma [pp]  |dz|<=2s  found")
    for v in (600.0, 1000.0, 1100.0):
        f0, z0 = truth(bah, v)
        xs = [point_force_record(bah, v, 200.0, 300.0, s) for s in seeds]
        for path in ("plain", "loci"):
            df, dz, sz = [], [], []
            for x in xs:
                out = identify_main(
                    x,
                    names(bah),
                    200.0,
                    None,
                    None,
                    40,
                    None,
                    loci_path if path == "loci" else None,
                    v if path == "loci" else None,
                )
                near = [m for m in out["modes"] if abs(m["frequency_hz"] / f0 - 1) < 0.05]
                if not near:
                    continue
                m = min(near, key=lambda e: abs(e["frequency_hz"] - f0))
                df.append(100 * (m["frequency_hz"] / f0 - 1))
                dz.append(100 * (m["damping_ratio"] - z0))
                sz.append(100 * m["damping_ratio_std"])
            df, dz, sz = map(np.array, (df, dz, sz))
            print(
                f"   {v:5.0f}  {path:6s}  {df.mean():+.2f} +- {df.std():.2f}   "
                f"{dz.mean():+.3f} +- {dz.std():.3f}   {sz.mean():.3f}       "
                f"{np.mean(np.abs(dz) <= 2 * sz):.2f}     {len(dz)}/{len(xs)}"
            )


def lag_span(quick: bool) -> None:
    from flutterwatch.identify import sizing
    from flutterwatch.identify.bands import plan_bands
    from tests.identify.bah_records import bah_model, point_force_record, truth

    bah = bah_model()
    seeds = range(20, 24 if quick else 30)
    band = next(b for b in plan_bands(200.0) if b.in_core(3.2)).band
    print(
        f"\n5. lag span of the sizing rule: sub-band {band[0]:.2f}-{band[1]:.2f} Hz, mode 2, "
        f"white point forces, 300 s at 200 Hz, {len(seeds)} seeds"
    )
    print("   speed  periods of f_low  rows  longest lag [s]  dzeta mean +- sd [pp]  found")
    rule = sizing.LAG_PERIODS
    try:
        for v in (600.0, 1000.0):
            f0, z0 = truth(bah, v)
            xs = [point_force_record(bah, v, 200.0, 300.0, s) for s in seeds]
            for k in (0.75, 1.0, 2.0, 3.0):
                sizing.LAG_PERIODS = k
                dz, rows, span = [], 0, 0.0
                for x in xs:
                    est = SSICov(200.0, band=band)
                    ident = est.partial_fit(x).estimate()
                    rows, span = est.block_rows_, est.lag_span_s_
                    near = [m for m in ident.modes if abs(m.frequency_hz / f0 - 1) < 0.05]
                    if near:
                        m = min(near, key=lambda e: abs(e.frequency_hz - f0))
                        dz.append(100 * (m.damping_ratio - z0))
                dz = np.array(dz)
                print(
                    f"   {v:5.0f}  {k:4.2f}{' (rule)' if k == rule else '       '}      {rows:4d}"
                    f"  {span:6.2f}           {dz.mean():+.3f} +- {dz.std():.3f}"
                    f"        {len(dz)}/{len(xs)}"
                )
    finally:
        sizing.LAG_PERIODS = rule


def timings(quick: bool, loci_path: str) -> None:
    from flutterwatch.demo import demo_schedule
    from flutterwatch.identify.multiband import default_estimator
    from flutterwatch.predictor.locifile import read_loci
    from flutterwatch.service.clock import VirtualClock
    from flutterwatch.service.config import config_from_dict
    from flutterwatch.service.pipeline import Pipeline, run_pipeline
    from tests.identify.bah_records import bah_model, names, point_force_record
    from tests.service.simfeed import simulated_messages
    from tests.service.steps.test_default_bands_session import _Collect, _received

    bah = bah_model()
    x = point_force_record(bah, 1000.0, 200.0, 300.0, 1)
    print("\n6. compute time (process CPU s), BAH 1000 ft/s, 300 s at 200 Hz, 10 channels")
    from flutterwatch.identify import ssi

    rule = ssi.REPLICATES
    cases = (
        ("default path", {}, rule),
        ("re-realised replicates", {}, "replicate"),
        ("estimate without sigma", {"uncertainty": "none"}, rule),
    )
    best: dict[str, dict[str, float]] = {label: {} for label, _, _ in cases}
    default_estimator(200.0, channels=names(bah)).partial_fit(x).estimate()  # warm-up
    # the cases alternated, best of 5 each: a noisy machine's slow spells hit them alike
    for _ in range(1 if quick else 5):
        for label, kw, reps in cases:
            ssi.REPLICATES = reps  # the jackknife's changes: first order (default) or re-realised
            t0 = time.process_time()
            est = default_estimator(200.0, channels=names(bah), **kw)
            est.partial_fit(x)
            t1 = time.process_time()
            est.estimate()
            t2 = time.process_time()
            ssi.REPLICATES = rule
            b = best[label]
            b["fit"] = min(b.get("fit", 1e9), t1 - t0)
            b["est"] = min(b.get("est", 1e9), t2 - t1)
    for label, _, _ in cases:
        b = best[label]
        print(
            f"   {label:24s}: filtering + covariances {b['fit']:.3f} s, estimate "
            f"{b['est']:.3f} s, total {b['fit'] + b['est']:.3f} s ({len(est.bands)} sub-bands)"
        )
    loci = read_loci(loci_path)
    sched = demo_schedule()
    if quick:
        sched["points"] = sched["points"][:2]
    msgs = list(_received(simulated_messages(sched, seed=1)))
    data_s = sum(m.value.samples.shape[0] / m.value.fs_hz for m in msgs if m.stream == "accel")
    lag_s = config_from_dict({}).steps.segment.window_length_s  # as replay: one window length
    # CPU time of the inline pipeline, and the wall time with the windows in their worker (as
    # monitor and replay run them)
    for label, cfg, worker in (
        ("test points + sliding windows", {}, False),
        ("test points + sliding windows, window worker", {}, True),
        ("test points only", {"monitor": {"sliding": False}}, False),
    ):
        sink = _Collect()
        p = Pipeline(
            config_from_dict(cfg),
            loci,
            sinks=[sink],
            clock=VirtualClock(),
            run_id="bench",
            window_workers=None if worker else 0,
            window_lag_s=lag_s if worker else None,
        )
        t0, w0 = time.process_time(), time.perf_counter()
        run_pipeline(msgs, p)
        p.close()
        dt, wall = time.process_time() - t0, time.perf_counter() - w0
        print(
            f"   demo session, {data_s:.0f} s at 512 Hz, 10 channels, loci, {label}: "
            f"{dt:.1f} s CPU, {wall:.1f} s wall: {data_s / dt:.1f}x real time (CPU), "
            f"{data_s / wall:.1f}x (wall)"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--only", choices=["classic", "default", "timing"], help="run only sections 1-3, 4-6 or 6"
    )
    args = ap.parse_args()
    print(f"nproc={os.cpu_count()}  CPU: {cpu()}  numpy {np.__version__}")
    if args.only not in ("default", "timing"):
        accuracy(args.quick)
        throughput(args.quick)
        per_update(args.quick)
    if args.only != "classic":
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            loci_path = _bah_loci(os.path.join(tmp, "bah_loci.json"))
            if args.only != "timing":
                default_path(args.quick, loci_path)
                lag_span(args.quick)
            timings(args.quick, loci_path)


if __name__ == "__main__":
    main()
