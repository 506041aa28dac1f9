"""``flutterwatch predict``: loci of a model file (transient strip method or p-k)."""

from __future__ import annotations

import argparse
import math
import sys
import time

from service.commands._common import add_overwrite_argument, check_not_inputs, check_outputs
from service.errors import ConfigError, FlutterWatchError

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
    add_overwrite_argument(p)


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


# peak memory of a sweep over the state size N and the number of speeds: every speed keeps its
# N x N complex eigenvectors until tracking (dense), measured ~2.1 x that on synthetic models of
# N = 120 and 240 (bench/bench_predict.py synthetic); the shifted inverse iteration ~0.5 x
MEMORY_FACTOR = {"dense": 2.2, "shift-invert": 1.0}
MAX_DENSITY = 1e6  # no air is denser than this in any unit set; larger overflows the AICs
MEMORY_SHARE = 0.8  # refuse a prediction that needs more than this share of the free memory


def available_memory_bytes() -> int | None:
    """Free memory for this process [bytes]: MemAvailable, or the cgroup's limit if lower
    (None where neither can be read)."""
    free: list[int] = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    free.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        with open("/sys/fs/cgroup/memory.current") as f:
            used = int(f.read().strip())
        if limit != "max":
            free.append(max(int(limit) - used, 0))
    except (OSError, ValueError):
        pass
    return min(free) if free else None


def check_memory(model, n_speeds: int, eigen: str, method: str) -> None:
    """Refuse, with the figures, a prediction that would not fit in the free memory."""
    from predictor.statespace import Aeroelastic

    if method == "pk":
        return
    ae = Aeroelastic(model)
    n_states = 2 * ae.n_q + ae.alpha.size * ae.n_strips
    try:
        from predictor.eigen import choose_method

        solver = choose_method(n_states, eigen)  # type: ignore[arg-type]
    except (ImportError, FlutterWatchError):
        solver = "dense"
    need = MEMORY_FACTOR.get(solver, MEMORY_FACTOR["dense"]) * 16.0 * n_states**2 * n_speeds
    free = available_memory_bytes()
    if free is not None and need > MEMORY_SHARE * free:
        raise ConfigError(
            f"the model has {n_states} states: {n_speeds} speeds need about {need / 2**30:.2f} GiB "
            f"({solver} eigenvectors at every speed), {free / 2**30:.2f} GiB are free; use "
            f"fewer speeds (a larger STEP) or split the range")


def run(args: argparse.Namespace) -> int:
    from predictor.loci import compute_loci, parse_speeds
    from predictor.locifile import write_loci
    from predictor.model import load_model

    if args.rrd is not None and not args.rrd.endswith(".rrd"):
        raise ConfigError(f"--rrd {args.rrd!r} must end in '.rrd'")
    if args.density is not None and not (math.isfinite(args.density)
                                         and 0 < args.density <= MAX_DENSITY):
        raise ConfigError(f"--density {args.density:g} must be in (0, {MAX_DENSITY:g}] "
                          "(model units)")
    for flag, n in (("--modes", args.modes), ("--plot-modes", args.plot_modes)):
        if n is not None and n < 1:
            raise ConfigError(f"{flag} {n} must be >= 1")
    check_outputs([("--out", args.out), ("--plot", args.plot), ("--rrd", args.rrd)],
                  args.overwrite, make_parents={"--out"})
    check_not_inputs([("--out", args.out), ("--plot", args.plot), ("--rrd", args.rrd)],
                     [args.model])
    model = load_model(args.model)
    speeds = parse_speeds(args.speeds)
    check_memory(model, speeds.size, args.eigen, args.method)
    t0 = time.perf_counter()
    if args.method == "pk":
        from predictor.pk import pk_loci

        loci = pk_loci(model, speeds, density=args.density, n_modes=args.modes)
    else:
        loci = compute_loci(model, speeds, density=args.density, method=args.eigen, n_modes=args.modes,
                            progress=_progress)
    elapsed = time.perf_counter() - t0
    unit = model.units.as_dict()["speed"]
    try:
        write_loci(args.out, loci, model.units)
    except OSError as exc:
        raise ConfigError(f"--out {args.out!r}: cannot write ({exc.strerror})") from None
    print(summary_table(loci, unit))
    print(f"  wrote {args.out} ({elapsed:.2f} s)")
    if args.plot:
        from predictor.pk import k_method
        from predictor.plot import plot_loci

        n_plot = min(args.plot_modes, loci.poles.shape[0])
        vg = k_method(model, density=args.density, n_modes=n_plot)
        try:
            plot_loci(args.plot, loci, unit, vg=vg, n_modes=n_plot)
        except OSError as exc:
            raise ConfigError(f"--plot {args.plot!r}: cannot write ({exc.strerror})") from None
        print(f"  wrote {args.plot}")
    if args.rrd:
        from predictor.locifile import read_loci
        from service.sinks.rerun_loci import save_loci_rrd

        try:
            save_loci_rrd(args.rrd, read_loci(args.out))
        except (OSError, RuntimeError) as exc:  # rerun reports a file it cannot create so
            raise ConfigError(f"--rrd {args.rrd!r}: cannot write ({exc})") from None
        print(f"  wrote {args.rrd}")
    return 0
