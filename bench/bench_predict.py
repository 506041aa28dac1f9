"""Predictor benchmark: BAH loci at 3000 speeds; transient vs p-k on the same model and grid
(Goland wing, 0.5 ft/s); time per density of a flutter boundary; a synthetic large modal model;
growth with strips and modes. Prints figures (CPU time of this process and wall time, best of a
few runs; the machine is shared, so compare the ratios measured in one run); asserts nothing.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_predict.py [--quick]
"""

from __future__ import annotations

import math
import platform
import time
from pathlib import Path

import numpy as np

from flutterwatch.predictor.loci import compute_loci
from flutterwatch.predictor.model import Model, Reference, Strip, Structure, Wagner, load_model
from flutterwatch.predictor.pk import pk_loci
from flutterwatch.predictor.units import Units

BAH = Path(__file__).resolve().parents[1] / "models" / "bah_wing.json"
GOLAND = Path(__file__).resolve().parents[1] / "models" / "goland_wing.json"


def synthetic(n_strips: int, n_modes: int, seed: int = 0) -> Model:
    """A tapered cantilever-like modal model: bending/torsion-like shapes at 2 points per strip."""
    rng = np.random.default_rng(seed)
    y = (np.arange(n_strips) + 0.5) / n_strips
    cols = []
    for j in range(n_modes):
        kind, order = j % 2, j // 2 + 1
        bend = np.sin((order - 0.5) * math.pi * y) * (1 + 0.05 * rng.standard_normal(n_strips))
        twist = 0.3 * np.sin(order * math.pi * y / 2) * (1 if kind else 0.2)
        h1, h3 = bend - twist, bend + twist
        cols.append(np.column_stack([h1, h3]).ravel())
    shapes = np.array(cols).T
    w = 10.0 * (1 + np.arange(n_modes)) ** 1.3
    strips = tuple(Strip(semichord=2.0 - y[i], width=20.0 / n_strips) for i in range(n_strips))
    return Model(
        f"synthetic {n_strips} strips x {n_modes} modes",
        Units("m", "kg", "N", "s"),
        Structure(
            "modal",
            frequencies_rad_s=w,
            generalized_mass=np.full(n_modes, 50.0),
            damping_ratio=np.full(n_modes, 0.01),
            shapes=shapes,
        ),
        strips,
        Reference(area=30.0, semichord=1.5, density=1.225),
        Wagner((0.165, 0.335), (0.041, 0.32)),
    )


def timed(f, repeat=3):
    """(best CPU time, best wall time, result) over ``repeat`` runs."""
    best_cpu = best_wall = math.inf
    out = None
    for _ in range(repeat):
        c, t = time.process_time(), time.perf_counter()
        out = f()
        best_cpu = min(best_cpu, time.process_time() - c)
        best_wall = min(best_wall, time.perf_counter() - t)
    return best_cpu, best_wall, out


def main(quick: bool = False) -> None:
    cpu = next(
        (ln.split(":")[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")),
        "?",
    )
    print(
        f"machine: {platform.machine()}, {cpu}, {__import__('os').cpu_count()} cores, numpy {np.__version__}"
    )
    bah = load_model(BAH)
    v = np.linspace(50, 2500, 3000)
    compute_loci(bah, v[:100])  # warm-up (imports, BLAS)
    c_bah, w_bah, lo = timed(lambda: compute_loci(bah, v), repeat=5)
    print(
        f"BAH transient, 3000 speeds, 10 modes: {c_bah:.3f} s CPU ({w_bah:.3f} s wall), "
        f"{len(lo.refined_speeds)} refinement points; goal 0.5 s"
    )
    gol = load_model(GOLAND)
    vg = np.arange(1.0, 700.0 + 1e-9, 0.5)
    c_tr, w_tr, lt = timed(lambda: compute_loci(gol, vg), repeat=3)
    c_pk, w_pk, lp = timed(lambda: pk_loci(gol, vg), repeat=1)
    print(
        f"Goland, {vg.size} speeds (0.5 ft/s), 8 modes: transient {c_tr:.3f} s, p-k {c_pk:.2f} s CPU "
        f"-> p-k/transient = {c_pk / c_tr:.0f}x (wall {w_pk / w_tr:.0f}x); goal >= 10x"
    )
    print(
        f"  flutter: transient {lt.flutter[0].speed:.2f} ft/s at {lt.flutter[0].frequency_rad_s:.2f} rad/s, "
        f"p-k {lp.flutter[0].speed:.2f} ft/s at {lp.flutter[0].frequency_rad_s:.2f} rad/s; "
        f"p-k points not converged: {lp.n_unconverged}"
    )
    v_pk = np.linspace(50, 2500, 300)
    c_pk, _, _ = timed(lambda: pk_loci(bah, v_pk, n_modes=5), repeat=1)
    c_tr, _, _ = timed(lambda: compute_loci(bah, v_pk, n_modes=5))
    print(
        f"BAH 300 speeds, 5 modes: transient {c_tr:.3f} s, p-k {c_pk:.3f} s, p-k/transient = {c_pk / c_tr:.0f}x"
    )
    try:
        from flutterwatch.predictor.boundary import flutter_boundary
    except ImportError:
        flutter_boundary = None
    if flutter_boundary is not None:
        rhos = np.linspace(0.4, 1.0, 7) * bah.reference.density
        c_b, w_b, _ = timed(
            lambda: flutter_boundary(bah, np.linspace(50, 2500, 3000), rhos), repeat=1
        )
        print(
            f"BAH flutter boundary, 7 densities x 3000 speeds: {c_b:.2f} s CPU, "
            f"{c_b / rhos.size:.3f} s per density ({w_b / rhos.size:.3f} s wall)"
        )
    if quick:
        return
    big = synthetic(100, 40)
    vv = np.linspace(5, 150, 500)
    for method in ("dense", "shift-invert"):
        t, _, lb = timed(lambda: compute_loci(big, vv, method=method), repeat=1)
        print(
            f"synthetic 100 strips x 40 modes, 500 speeds, {method}: {t:.2f} s ({len(lb.refined_speeds)} refinements)"
        )
    print("growth (auto solver, 100 speeds):")
    base = None
    for ns, nm in ((25, 10), (50, 10), (100, 10), (100, 20), (100, 40)):
        m = synthetic(ns, nm)
        t, _, _ = timed(lambda: compute_loci(m, np.linspace(5, 150, 100)), repeat=1)
        base = base or t
        print(
            f"  {ns:4d} strips x {nm:3d} modes ({2 * nm + 2 * ns:4d} states): {t:.3f} s  ({t / base:.1f}x)"
        )


if __name__ == "__main__":
    import sys

    main(quick="--quick" in sys.argv)
