"""Predictor benchmark: BAH loci at 3000 speeds; a synthetic large modal model; growth with
strips and modes; transient vs p-k on the same model. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_predict.py
"""

from __future__ import annotations

import math
import platform
import time
from pathlib import Path

import numpy as np

from predictor.loci import compute_loci
from predictor.model import Model, Reference, Strip, Structure, Wagner, load_model
from predictor.pk import pk_loci
from predictor.units import Units

BAH = Path(__file__).resolve().parents[1] / "models" / "bah_wing.json"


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
    best = math.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    cpu = next(
        (ln.split(":")[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")),
        "?",
    )
    print(
        f"machine: {platform.machine()}, {cpu}, {__import__('os').cpu_count()} cores, numpy {np.__version__}"
    )
    bah = load_model(BAH)
    v = np.linspace(50, 2500, 3000)
    t_bah, lo = timed(lambda: compute_loci(bah, v))
    print(
        f"BAH transient, 3000 speeds: {t_bah:.3f} s  ({len(lo.refined_speeds)} refinement points)"
    )
    v_pk = np.linspace(50, 2500, 300)
    t_pk, _ = timed(lambda: pk_loci(bah, v_pk, n_modes=5), repeat=1)
    t_tr, _ = timed(lambda: compute_loci(bah, v_pk, n_modes=5))
    print(
        f"BAH 300 speeds, 5 modes: transient {t_tr:.3f} s, p-k {t_pk:.3f} s, p-k/transient = {t_pk / t_tr:.1f}x"
    )
    big = synthetic(100, 40)
    vv = np.linspace(5, 150, 500)
    for method in ("dense", "shift-invert"):
        t, lb = timed(lambda: compute_loci(big, vv, method=method), repeat=1)
        print(
            f"synthetic 100 strips x 40 modes, 500 speeds, {method}: {t:.2f} s ({len(lb.refined_speeds)} refinements)"
        )
    print("growth (auto solver, 100 speeds):")
    base = None
    for ns, nm in ((25, 10), (50, 10), (100, 10), (100, 20), (100, 40)):
        m = synthetic(ns, nm)
        t, _ = timed(lambda: compute_loci(m, np.linspace(5, 150, 100)), repeat=1)
        base = base or t
        print(
            f"  {ns:4d} strips x {nm:3d} modes ({2 * nm + 2 * ns:4d} states): {t:.3f} s  ({t / base:.1f}x)"
        )


if __name__ == "__main__":
    main()
