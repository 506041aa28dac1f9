"""``flutterwatch predict``: loci of a model file (transient strip method or p-k)."""

from __future__ import annotations

import argparse
import sys
import time

help = "Rodden-Stahl transient strip (or p-k) loci of a model file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="model file (JSON), see README 'Model file'")
    p.add_argument("--speeds", required=True, help="START:STOP:STEP in the model's speed unit")
    p.add_argument("--out", required=True, help="loci file to write (JSON)")
    p.add_argument("--method", choices=("transient", "pk"), default="transient")
    p.add_argument("--density", type=float, help="air density (model units); default reference.density")
    p.add_argument("--modes", type=int, help="track only the first N modes (by frequency)")
    p.add_argument("--eigen", choices=("auto", "dense", "shift-invert"), default="auto",
                   help="eigen-solver (transient method); auto picks by size")
    p.add_argument("--plot", help="PNG of frequency, damping and 2γs vs k-method g")
    p.add_argument("--plot-modes", type=int, default=6, help="modes drawn in the PNG (default 6)")
    p.add_argument("--rrd", help="rerun recording of the loci")
    # --- Monte-Carlo prediction (campaign/, issue 18): options and dispatch only ---
    from service.commands import _montecarlo

    _montecarlo.add_arguments(p)
    # --- end Monte-Carlo ---


def _progress(done: int, total: int) -> None:
    if not sys.stderr.isatty():
        return
    n = 30 * done // total
    sys.stderr.write(f"\r  eigenvalues [{'#' * n}{'.' * (30 - n)}] {done}/{total}")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def summary_table(loci, speed_unit: str) -> str:
    lines = [f"{loci.model_name}: {loci.method} method, {len(loci.speeds)} speeds "
             f"{loci.speeds[0]:g}-{loci.speeds[-1]:g} {speed_unit}, density {loci.density:g}"]
    lines.append("  vibration frequencies [rad/s]: "
                 + ", ".join(f"{w:.3f}" for w in loci.vibration_frequencies_rad_s[: loci.poles.shape[0]]))
    lines.append(f"  {'event':<22}{'mode':>5}{'speed [' + speed_unit + ']':>16}{'frequency [rad/s]':>20}")
    for f in loci.flutter:
        lines.append(f"  {'flutter':<22}{f.mode:>5}{f.speed:>16.2f}{f.frequency_rad_s:>20.3f}")
    for d in loci.divergence:
        note = "" if d.root_crossing_confirmed else "  (root crossing not seen)"
        lines.append(f"  {'divergence':<22}{'-':>5}{d.speed:>16.2f}{0.0:>20.3f}{note}")
    for z in loci.zero_frequency:
        end = f"{z.end_speed:.2f}" if z.end_speed is not None else "end"
        lines.append(f"  {'frequency -> 0':<22}{z.mode:>5}{z.start_speed:>16.2f}   to {end}")
    if not loci.flutter:
        lines.append("  no flutter in the speed range")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    # --- Monte-Carlo prediction (campaign/, issue 18) ---
    if args.monte_carlo is not None:
        from service.commands import _montecarlo

        return _montecarlo.run(args)
    # --- end Monte-Carlo ---
    from predictor.loci import compute_loci, parse_speeds
    from predictor.locifile import write_loci
    from predictor.model import load_model

    model = load_model(args.model)
    speeds = parse_speeds(args.speeds)
    t0 = time.perf_counter()
    if args.method == "pk":
        from predictor.pk import pk_loci

        loci = pk_loci(model, speeds, density=args.density, n_modes=args.modes)
    else:
        loci = compute_loci(model, speeds, density=args.density, method=args.eigen, n_modes=args.modes,
                            progress=_progress)
    elapsed = time.perf_counter() - t0
    unit = model.units.as_dict()["speed"]
    write_loci(args.out, loci, model.units)
    print(summary_table(loci, unit))
    print(f"  wrote {args.out} ({elapsed:.2f} s)")
    if args.plot:
        from predictor.pk import k_method
        from predictor.plot import plot_loci

        n_plot = min(args.plot_modes, loci.poles.shape[0])
        plot_loci(args.plot, loci, unit, vg=k_method(model, density=args.density, n_modes=n_plot), n_modes=n_plot)
        print(f"  wrote {args.plot}")
    if args.rrd:
        from predictor.locifile import read_loci
        from service.sinks.rerun_loci import save_loci_rrd

        save_loci_rrd(args.rrd, read_loci(args.out))
        print(f"  wrote {args.rrd}")
    return 0
