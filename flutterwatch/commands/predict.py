"""``flutterwatch predict``: loci of a model file (transient strip method or p-k), at one density
or, with ``--densities`` / ``--altitudes``, at several as a flutter boundary."""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flutterwatch.commands._common import add_overwrite_argument, check_not_inputs, check_outputs
from flutterwatch.service.errors import ConfigError, FlutterWatchError

KNOT_M_S = 1852.0 / 3600.0  # 1 kt = 1852 m/h
FT_M = 0.3048


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="model file (JSON), see README 'Model file'")
    p.add_argument(
        "--speeds",
        help="START:STOP:STEP (true airspeed) in the model's speed unit; default from the model: "
        "past its first flutter or divergence, found by a scan (docs/predictor.md)",
    )
    p.add_argument(
        "--out", help="loci file to write (JSON); default MODEL.loci.json beside the model file"
    )
    p.add_argument(
        "--method",
        choices=("transient", "pk"),
        default="transient",
        help="transient: Rodden-Stahl transient strip; pk: the p-k method",
    )
    dens = p.add_mutually_exclusive_group()
    dens.add_argument(
        "--density", type=float, help="air density (model units); default reference.density"
    )
    dens.add_argument(
        "--densities",
        help="several densities (model units): A,B,C or START:STOP:STEP; "
        "gives the flutter boundary",
    )
    dens.add_argument(
        "--altitudes",
        help="ISA altitudes: A,B,C or START:STOP:STEP, in m or with a unit "
        "suffix (e.g. 0:40000:10000ft); gives the flutter boundary",
    )
    p.add_argument(
        "--envelope",
        help="flight envelope ALT:EAS,ALT:EAS,... (altitude m, EAS in the model's "
        "speed unit) for the boundary plot; default the model file's flight_envelope",
    )
    p.add_argument("--modes", type=int, help="track only the first N modes (by frequency)")
    p.add_argument(
        "--eigen",
        choices=("auto", "dense", "shift-invert"),
        default="auto",
        help="eigen-solver (transient method); auto picks by size",
    )
    p.add_argument(
        "--plot",
        help="PNG of frequency, damping and 2γs vs k-method g (and, with several "
        "densities, PNG-stem-boundary.png: the flutter boundary)",
    )
    p.add_argument("--plot-modes", type=int, default=6, help="modes drawn in the PNG (default 6)")
    p.add_argument("--summary", help="CSV of the flutter and divergence events (engineers' units)")
    p.add_argument("--rrd", help="rerun recording of the loci")
    add_overwrite_argument(p)
    # --- Monte-Carlo prediction (campaign/, issue 18): options and dispatch only ---
    from flutterwatch.commands import _montecarlo

    _montecarlo.add_arguments(p)
    # --- end Monte-Carlo ---


_bar: list = []  # the run's Progress (service/progress.py), made at its first update


def _progress(done: int, total: int) -> None:
    """Progress of a long prediction: a bar on a terminal, a line every 5 s otherwise."""
    from flutterwatch.service.progress import Progress

    if not _bar:
        _bar.append(Progress("  predict", "solves", after_s=2.0))
    _bar[0].update(done, total)
    if done >= total:
        _bar.pop().close()


def parse_values(text: str, option: str, units: dict[str, float] | None = None) -> np.ndarray:
    """``A,B,C`` or ``START:STOP:STEP`` -> values; with ``units`` an optional suffix (e.g. ``ft``)
    multiplies them by its factor (the first entry of ``units`` is the default)."""
    from flutterwatch.predictor.errors import ConfigError

    s = text.strip()
    factor = 1.0
    if units:
        for name, f in sorted(units.items(), key=lambda kv: -len(kv[0])):
            if s.endswith(name):
                s, factor = s[: -len(name)].strip(), f
                break
    try:
        if ":" in s:
            a, b, h = (float(x) for x in s.split(":"))
            if not (h > 0 and b >= a):
                raise ValueError
            vals = a + h * np.arange(int(np.floor((b - a) / h + 1e-9)) + 1)
        else:
            vals = np.array([float(x) for x in s.split(",")])
    except ValueError:
        raise ConfigError(
            f"{option} must be A,B,C or START:STOP:STEP (STEP > 0), got {text!r}"
        ) from None
    if vals.size < 1 or vals.size > 100 or not np.all(np.isfinite(vals)):
        raise ConfigError(f"{option} gives {vals.size} values; need 1 to 100 finite ones")
    return vals * factor


def parse_envelope_option(text: str):
    from flutterwatch.predictor.errors import ConfigError, ModelError
    from flutterwatch.predictor.model import parse_envelope

    try:
        pairs = [tuple(float(x) for x in item.split(":")) for item in text.split(",")]
        if any(len(pr) != 2 for pr in pairs):
            raise ValueError
    except ValueError:
        raise ConfigError(f"--envelope must be ALT:EAS,ALT:EAS,... got {text!r}") from None
    try:
        return parse_envelope(
            {"altitude_m": [a for a, _ in pairs], "max_eas": [v for _, v in pairs]}, "--envelope"
        )
    except ModelError as exc:
        raise ConfigError(str(exc)) from None


@dataclass(frozen=True, slots=True)
class Event:
    """One flutter or divergence event in engineers' units (speeds in the model's unit and knots)."""

    kind: str
    mode: int | None
    density: float
    altitude_m: float
    tas: float
    eas: float
    ktas: float
    keas: float
    frequency_hz: float
    frequency_rad_s: float
    reduced_frequency: float  # k = omega b_ref / TAS


def events_of(
    loci, density: float, altitude_m: float, rho_sl: float, speed_m_s: float, b_ref: float
) -> list[Event]:
    f = math.sqrt(density / rho_sl)
    kt = speed_m_s / KNOT_M_S
    out = [
        Event(
            "flutter",
            c.mode,
            density,
            altitude_m,
            c.speed,
            c.speed * f,
            c.speed * kt,
            c.speed * f * kt,
            c.frequency_rad_s / (2 * math.pi),
            c.frequency_rad_s,
            c.frequency_rad_s * b_ref / c.speed if c.speed > 0 else math.nan,
        )
        for c in loci.flutter
    ]
    out += [
        Event(
            "divergence",
            None,
            density,
            altitude_m,
            d.speed,
            d.speed * f,
            d.speed * kt,
            d.speed * f * kt,
            0.0,
            0.0,
            0.0,
        )
        for d in loci.divergence
    ]
    return out


def summary_table(
    loci, speed_unit: str, events: list[Event] | None = None, density_unit: str = ""
) -> str:
    lines = [
        f"{loci.model_name}: {loci.method} method, {len(loci.speeds)} speeds "
        f"{loci.speeds[0]:g}-{loci.speeds[-1]:g} {speed_unit}, density {loci.density:g} {density_unit}".rstrip()
    ]
    lines.append(
        "  vibration frequencies [Hz (rad/s)]: "
        + ", ".join(
            f"{w / (2 * math.pi):.3f} ({w:.3f})"
            for w in loci.vibration_frequencies_rad_s[: loci.poles.shape[0]]
        )
    )
    lines.append(
        f"  {'event':<22}{'mode':>5}{'speed [' + speed_unit + ']':>16}{'f [Hz]':>10}"
        f"{'ω [rad/s]':>12}"
    )
    for f in loci.flutter:
        lines.append(
            f"  {'flutter':<22}{f.mode:>5}{f.speed:>16.2f}"
            f"{f.frequency_rad_s / (2 * math.pi):>10.3f}{f.frequency_rad_s:>12.3f}"
        )
    for d in loci.divergence:
        note = "" if d.root_crossing_confirmed else "  (root crossing not seen)"
        lines.append(f"  {'divergence':<22}{'-':>5}{d.speed:>16.2f}{0.0:>10.3f}{0.0:>12.3f}{note}")
    for z in loci.zero_frequency:
        end = f"{z.end_speed:.2f}" if z.end_speed is not None else "end"
        lines.append(f"  {'frequency -> 0':<22}{z.mode:>5}{z.start_speed:>16.2f}   to {end}")
    if not loci.flutter:
        lines.append("  no flutter in the speed range")
    if loci.n_unconverged:
        lines.append(f"  points not converged: {loci.n_unconverged} (flagged in the loci file)")
    if events:
        lines.append(engineers_table(events, speed_unit, density_unit))
    return "\n".join(lines)


def engineers_table(events: list[Event], speed_unit: str, density_unit: str) -> str:
    head = (
        f"  {'event':<11}{'mode':>5}{'density [' + density_unit + ']':>22}{'alt [m]':>9}{'alt [ft]':>9}"
        f"{'TAS [' + speed_unit + ']':>13}{'EAS [' + speed_unit + ']':>13}{'KTAS':>8}{'KEAS':>8}"
        f"{'f [Hz]':>8}{'ω [rad/s]':>11}{'k':>8}"
    )
    rows = [head]
    for e in events:
        alt_m = f"{e.altitude_m:9.0f}" if math.isfinite(e.altitude_m) else f"{'-':>9}"
        alt_ft = f"{e.altitude_m / FT_M:9.0f}" if math.isfinite(e.altitude_m) else f"{'-':>9}"
        mode = f"{e.mode:>5}" if e.mode is not None else f"{'-':>5}"
        rows.append(
            f"  {e.kind:<11}{mode}{e.density:>22.6g}{alt_m}{alt_ft}{e.tas:>13.2f}{e.eas:>13.2f}"
            f"{e.ktas:>8.1f}{e.keas:>8.1f}{e.frequency_hz:>8.3f}{e.frequency_rad_s:>11.3f}"
            f"{e.reduced_frequency:>8.4f}"
        )
    return "\n".join(rows)


def write_summary_csv(path: str, events: list[Event], speed_unit: str, density_unit: str) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "event",
                "mode",
                f"density_{density_unit}",
                "altitude_m",
                "altitude_ft",
                f"tas_{speed_unit}",
                f"eas_{speed_unit}",
                "ktas",
                "keas",
                "frequency_hz",
                "frequency_rad_s",
                "reduced_frequency",
            ]
        )
        for e in events:
            fin = math.isfinite(e.altitude_m)
            w.writerow(
                [
                    e.kind,
                    "" if e.mode is None else e.mode,
                    f"{e.density:.8g}",
                    f"{e.altitude_m:.1f}" if fin else "",
                    f"{e.altitude_m / FT_M:.0f}" if fin else "",
                    f"{e.tas:.4f}",
                    f"{e.eas:.4f}",
                    f"{e.ktas:.2f}",
                    f"{e.keas:.2f}",
                    f"{e.frequency_hz:.5f}",
                    f"{e.frequency_rad_s:.5f}",
                    f"{e.reduced_frequency:.5f}",
                ]
            )


def unconverged_warning(loci, speed_unit: str) -> str | None:
    """One warning line naming the modes and speed ranges of non-converged points, or None."""
    if not loci.n_unconverged:
        return None
    parts = []
    for j in range(loci.converged.shape[0]):
        bad = loci.speeds[~loci.converged[j]]
        if bad.size:
            parts.append(
                f"mode {j + 1}: {bad.size} point{'s' if bad.size > 1 else ''} "
                f"{bad[0]:g}-{bad[-1]:g} {speed_unit}"
            )
    return (
        f"warning: {loci.method}: {loci.n_unconverged} point(s) at density {loci.density:g} did not converge "
        f"and are flagged (best iterate kept): " + "; ".join(parts)
    )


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
    from flutterwatch.predictor.statespace import Aeroelastic

    if method == "pk":
        return
    ae = Aeroelastic(model)
    n_states = 2 * ae.n_q + ae.alpha.size * ae.n_strips
    try:
        from flutterwatch.predictor.eigen import choose_method

        solver = choose_method(n_states, eigen)  # type: ignore[arg-type]
    except (ImportError, FlutterWatchError):
        solver = "dense"
    need = MEMORY_FACTOR.get(solver, MEMORY_FACTOR["dense"]) * 16.0 * n_states**2 * n_speeds
    free = available_memory_bytes()
    if free is not None and need > MEMORY_SHARE * free:
        raise ConfigError(
            f"the model has {n_states} states: {n_speeds} speeds need about {need / 2**30:.2f} GiB "
            f"({solver} eigenvectors at every speed), {free / 2**30:.2f} GiB are free; use "
            f"fewer speeds (a larger STEP) or split the range"
        )


def default_out(model_path: str) -> str:
    """``MODEL.loci.json`` beside the model file (``wing.json`` -> ``wing.loci.json``)."""
    path = Path(model_path)
    return str(path.with_name((path.stem if path.suffix == ".json" else path.name) + ".loci.json"))


def resolve_speeds(args: argparse.Namespace, model, densities=None) -> np.ndarray:
    """``--speeds`` parsed, or without it the range the model gives (predictor/speeds.py),
    said on stdout."""
    from flutterwatch.predictor.boundary import envelope_top_speed
    from flutterwatch.predictor.errors import ModelError
    from flutterwatch.predictor.loci import compute_loci, parse_speeds
    from flutterwatch.predictor.speeds import default_speeds

    if args.speeds is not None:
        return parse_speeds(args.speeds)
    rho = model.reference.density if args.density is None else args.density
    envelope = parse_envelope_option(args.envelope) if args.envelope else model.flight_envelope
    env_top = None if envelope is None else envelope_top_speed(model, envelope, rho)
    scale = 1.0 if densities is None else math.sqrt(rho / float(np.min(densities)))
    try:
        rng = default_speeds(
            model,
            lambda v: compute_loci(model, v, density=rho, method=args.eigen, n_modes=args.modes),
            envelope_top=env_top,
            scale=scale,
        )
    except ModelError as exc:
        raise ModelError(f"{exc}; give --speeds START:STOP:STEP") from None
    print(f"  {rng.describe(model.units.as_dict()['speed'])}", flush=True)
    return rng.speeds


def run(args: argparse.Namespace) -> int:
    if args.out is None:
        args.out = default_out(args.model)
    # --- Monte-Carlo prediction (campaign/, issue 18) ---
    if args.monte_carlo is not None:
        from flutterwatch.commands import _montecarlo

        return _montecarlo.run(args)
    # --- end Monte-Carlo ---
    from flutterwatch.predictor.errors import ConfigError

    try:
        return _run(args)
    except OSError as exc:  # an output path that cannot be written: one line, exit 2
        raise ConfigError(
            f"cannot write {exc.filename or 'output'}: {exc.strerror or exc}"
        ) from None


def _run(args: argparse.Namespace) -> int:
    from flutterwatch.predictor.boundary import (
        _altitude,
        densities_from_altitudes,
        flutter_boundary,
        sea_level_density,
    )
    from flutterwatch.predictor.errors import ConfigError
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.locifile import boundary_to_dict, write_loci
    from flutterwatch.predictor.model import load_model

    if args.rrd is not None and not args.rrd.endswith(".rrd"):
        raise ConfigError(f"--rrd {args.rrd!r} must end in '.rrd'")
    if args.density is not None and not (
        math.isfinite(args.density) and 0 < args.density <= MAX_DENSITY
    ):
        raise ConfigError(
            f"--density {args.density:g} must be in (0, {MAX_DENSITY:g}] (model units)"
        )
    for flag, n in (("--modes", args.modes), ("--plot-modes", args.plot_modes)):
        if n is not None and n < 1:
            raise ConfigError(f"{flag} {n} must be >= 1")
    outputs = [
        ("--out", args.out),
        ("--plot", args.plot),
        ("--rrd", args.rrd),
        ("--summary", args.summary),
    ]
    if args.plot and (args.densities or args.altitudes):  # the boundary plot beside it
        png = Path(args.plot)
        outputs.append(
            ("--plot", str(png.with_name(png.stem + "-boundary" + (png.suffix or ".png"))))
        )
    check_outputs(outputs, args.overwrite, make_parents={"--out", "--summary"})
    check_not_inputs(outputs, [args.model])
    model = load_model(args.model)
    envelope = parse_envelope_option(args.envelope) if args.envelope else model.flight_envelope
    unit = model.units.as_dict()["speed"]
    dunit = f"{model.units.mass}/{model.units.length}^3"
    rho_sl = sea_level_density(model)
    densities = None
    if args.densities:
        densities = parse_values(args.densities, "--densities")
        if np.any(densities <= 0):
            raise ConfigError(f"--densities must be > 0, got {args.densities!r}")
    elif args.altitudes:
        densities = densities_from_altitudes(
            model, parse_values(args.altitudes, "--altitudes", {"m": 1.0, "ft": FT_M})
        )
    if args.density is not None and not args.density > 0:
        raise ConfigError(f"--density must be > 0, got {args.density!r}")
    speeds = resolve_speeds(args, model, densities)
    check_memory(model, speeds.size, args.eigen, args.method)
    t0 = time.perf_counter()
    boundary = None
    mach_note = ""
    if densities is not None:
        boundary = flutter_boundary(
            model,
            speeds,
            densities,
            method=args.method,
            n_modes=args.modes,
            eigen=args.eigen,
            progress=_progress,
        )
        top = boundary.nearest_to(model.reference.density)
        loci = boundary.loci[top]
    elif args.method == "pk":
        from flutterwatch.predictor.pk import pk_loci

        loci = pk_loci(model, speeds, density=args.density, n_modes=args.modes, progress=_progress)
    elif model.wagner_by_mach:
        from flutterwatch.predictor.boundary import matched_loci

        rho = model.reference.density if args.density is None else args.density
        loci, mach, m_f = matched_loci(model, speeds, rho, "transient", args.modes, args.eigen)
        mach_note = f"  C(k) table of Mach {mach:g} (flutter Mach {m_f:.3f})"
    else:
        loci = compute_loci(
            model,
            speeds,
            density=args.density,
            method=args.eigen,
            n_modes=args.modes,
            progress=_progress,
        )
    elapsed = time.perf_counter() - t0
    b_ref = model.reference.semichord
    if boundary is None:
        events = events_of(
            loci, loci.density, _altitude(model, loci.density), rho_sl, model.units.speed_m_s, b_ref
        )
        extra = None
    else:
        events = [
            e
            for p, lo in zip(boundary.points, boundary.loci)
            for e in events_of(lo, p.density, p.altitude_m, rho_sl, model.units.speed_m_s, b_ref)
        ]
        env = (
            None
            if envelope is None
            else {"altitude_m": envelope.altitude_m.tolist(), "max_eas": envelope.max_eas.tolist()}
        )
        extra = boundary_to_dict(boundary, model.units, env)
    try:
        from flutterwatch.service.model_source import model_extra

        # the model embedded, for the monitor's model update (service/model_source.py)
        write_loci(args.out, loci, model.units, {**(extra or {}), **model_extra(args.model)})
    except OSError as exc:
        raise ConfigError(f"--out {args.out!r}: cannot write ({exc.strerror})") from None
    print(summary_table(loci, unit, events if boundary is None else None, dunit), flush=True)
    if mach_note:
        print(mach_note)
    if boundary is not None and model.wagner_by_mach and args.method == "transient":
        for pt in boundary.points:
            print(
                f"  density {pt.density:.6g}: C(k) table of Mach {pt.mach:g} (flutter Mach {pt.flutter_mach:.3f})"
            )
    if boundary is not None:
        print(
            f"  flutter boundary, {len(boundary.points)} densities (every flutter and divergence event per density):"
        )
        print(engineers_table(events, unit, dunit), flush=True)
    for lo in boundary.loci if boundary is not None else (loci,):
        warn = unconverged_warning(lo, unit)
        if warn:
            print(warn, file=sys.stderr, flush=True)
    per = f", {elapsed / len(boundary.points):.2f} s per density" if boundary is not None else ""
    print(f"  wrote {args.out} ({elapsed:.2f} s{per})")
    if args.summary:
        write_summary_csv(args.summary, events, unit, dunit)
        print(f"  wrote {args.summary}")
    if args.plot:
        from flutterwatch.predictor.pk import k_method
        from flutterwatch.predictor.plot import plot_boundary, plot_loci

        n_plot = min(args.plot_modes, loci.poles.shape[0])
        try:
            plot_loci(
                args.plot,
                loci,
                unit,
                vg=k_method(model, density=loci.density, n_modes=n_plot),
                n_modes=n_plot,
                density_unit=dunit,
            )
        except OSError as exc:
            raise ConfigError(f"--plot {args.plot!r}: cannot write ({exc.strerror})") from None
        print(f"  wrote {args.plot}")
        if boundary is not None:
            png = Path(args.plot)
            bpng = png.with_name(png.stem + "-boundary" + (png.suffix or ".png"))
            plot_boundary(bpng, boundary, unit, dunit, envelope, speed_m_s=model.units.speed_m_s)
            print(f"  wrote {bpng}")
    if args.rrd:
        from flutterwatch.predictor.locifile import read_loci
        from flutterwatch.service.overlay.loci import save_loci_rrd

        try:
            save_loci_rrd(args.rrd, read_loci(args.out))
        except (OSError, RuntimeError) as exc:  # rerun reports a file it cannot create so
            raise ConfigError(f"--rrd {args.rrd!r}: cannot write ({exc})") from None
        print(f"  wrote {args.rrd}")
    return 0
